"""The bag of a closed-loop run (`dhc demo`): the run's topics in full, camera images thinned.

A fleet's bag holds the same topics under every robot's namespace (/robot1/cmd_vel, ...).

Built on the same Recorder and BagWriter as `dhc bag record`. The nodes publish the goal
image and goal pose once (latched); everything else is recorded only once the run is armed,
after DDS discovery has matched every topic and the run was started over.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image

from dhc_ros.bag.record import Recorder, qos_from_rclpy
from dhc_ros.bag.storage import BagWriter

__all__ = ['IMAGE_TOPIC', 'LATCHED_TOPICS', 'RUN_TOPICS', 'RunRecorder']

# Everything of a run but the camera stream, which goes into the bag at a reduced rate.
RUN_TOPICS = ('/cmd_vel', '/homography', '/tracker/status', '/controller/status', '/goal_reached',
              '/odom', '/goal_pose', '/camera/camera_info', '/camera/goal_image')
IMAGE_TOPIC = '/camera/image_raw'
# Published once (transient local) at start: recorded whenever they arrive.
LATCHED_TOPICS = ('/goal_pose', '/camera/goal_image')


class RunRecorder:
    """An MCAP bag of a run: RUN_TOPICS in full and camera images at `image_rate` Hz.

    With namespaces ('/robot1', '/robot2'), those topics of each ('' is the root: /cmd_vel).

    Built on dhc_ros.bag (the same writer and recorder as `dhc bag record`); its node joins
    `executor` (the closed loop's, which also spins its monitor). The bag appears under its
    final name only when close() completes.
    Until arm() it keeps only the latched topics (LATCHED_TOPICS, published once): DDS
    discovery can take seconds, so the run is started over (ClosedLoop.restart) once ready()
    says every topic is matched, and the bag holds the run from there.
    """

    def __init__(self, context, executor, path: str | os.PathLike, image_rate: float = 2.0,
                 namespaces: Sequence[str] = ('',), extra_topics: Sequence[str] = ()):
        """extra_topics: more topics of each namespace, recorded in full (e.g. /route/status)."""
        self.path = Path(path)
        self._writer = BagWriter(self.path, 'mcap')
        self.armed = False
        self._topics = [ns + t for ns in namespaces for t in (*RUN_TOPICS, *extra_topics)]
        self._latched = {ns + t for ns in namespaces for t in LATCHED_TOPICS}
        self._recorder = Recorder(_ArmedWriter(self._writer, self), self._topics, context=context,
                                  node_name='dhc_demo_recorder')
        self._period_ns = int(1e9 / image_rate)
        self._next_ns: dict[str, int] = {}
        self._image_subs = {}
        for ns in namespaces:
            topic = ns + IMAGE_TOPIC
            self._writer.add_topic(topic, 'sensor_msgs/msg/Image', [qos_from_rclpy(qos_profile_sensor_data)])
            self._next_ns[topic] = 0
            self._image_subs[topic] = self._recorder.create_subscription(
                Image, topic, lambda data, t=topic: self._on_image(t, data), qos_profile_sensor_data,
                raw=True)
        self._executor = executor
        self._executor.add_node(self._recorder)

    def missing(self) -> list[str]:
        """Topics not yet subscribed and matched with a publisher."""
        out = [t for t in self._topics if self._recorder.publisher_count(t) == 0]
        out += [t for t, sub in self._image_subs.items() if sub.get_publisher_count() == 0]
        return out

    def ready(self) -> bool:
        """Whether every topic of the run is subscribed and matched."""
        return not self.missing()

    def arm(self) -> None:
        """Record everything from now on."""
        self.armed = True

    def _on_image(self, topic: str, data: bytes) -> None:
        now = self._recorder.get_clock().now().nanoseconds
        if self.armed and now >= self._next_ns[topic]:
            self._next_ns[topic] = now + self._period_ns
            self._writer.write(topic, now, data)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return self._writer.topics

    def close(self) -> Path:
        """Finish the bag (idempotent)."""
        if not self._writer.closed:
            self._executor.remove_node(self._recorder)
            self._recorder.destroy_node()
            self._writer.close()
        return self.path


class _ArmedWriter:
    """The BagWriter as RunRecorder's Recorder sees it: drops messages until the run is armed."""

    def __init__(self, writer, owner: RunRecorder):
        self._writer = writer
        self._owner = owner

    def add_topic(self, *args, **kwargs):
        return self._writer.add_topic(*args, **kwargs)

    def write(self, topic: str, t_ns: int, data: bytes) -> None:
        if self._owner.armed or topic in self._owner._latched:
            self._writer.write(topic, t_ns, data)
