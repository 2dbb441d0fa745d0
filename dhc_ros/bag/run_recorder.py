"""The bag of a closed-loop run (`dhc demo`): the run's topics in full, camera images thinned.

Built on the same Recorder and BagWriter as `dhc bag record`. The nodes publish the goal
image and goal pose once (latched); everything else is recorded only once the run is armed,
after DDS discovery has matched every topic and the run was started over.
"""

from __future__ import annotations

import os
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

    Built on dhc_ros.bag (the same writer and recorder as `dhc bag record`); its node joins
    `executor` (the closed loop's, which also spins its monitor). The bag appears under its
    final name only when close() completes.
    Until arm() it keeps only the latched topics (LATCHED_TOPICS, published once): DDS
    discovery can take seconds, so the run is started over (ClosedLoop.restart) once ready()
    says every topic is matched, and the bag holds the run from there.
    """

    def __init__(self, context, executor, path: str | os.PathLike, image_rate: float = 2.0):
        self.path = Path(path)
        self._writer = BagWriter(self.path, 'mcap')
        self.armed = False
        self._recorder = Recorder(_ArmedWriter(self._writer, self), RUN_TOPICS, context=context,
                                  node_name='dhc_demo_recorder')
        self._writer.add_topic(IMAGE_TOPIC, 'sensor_msgs/msg/Image',
                               [qos_from_rclpy(qos_profile_sensor_data)])
        self._period_ns = int(1e9 / image_rate)
        self._next_ns = 0
        self._image_sub = self._recorder.create_subscription(
            Image, IMAGE_TOPIC, self._on_image, qos_profile_sensor_data, raw=True)
        self._executor = executor
        self._executor.add_node(self._recorder)

    def missing(self) -> list[str]:
        """Topics not yet subscribed and matched with a publisher."""
        out = [t for t in RUN_TOPICS if self._recorder.publisher_count(t) == 0]
        if self._image_sub.get_publisher_count() == 0:
            out.append(IMAGE_TOPIC)
        return out

    def ready(self) -> bool:
        """Whether every topic of the run is subscribed and matched."""
        return not self.missing()

    def arm(self) -> None:
        """Record everything from now on."""
        self.armed = True

    def _on_image(self, data: bytes) -> None:
        now = self._recorder.get_clock().now().nanoseconds
        if self.armed and now >= self._next_ns:
            self._next_ns = now + self._period_ns
            self._writer.write(IMAGE_TOPIC, now, data)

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
        if self._owner.armed or topic in LATCHED_TOPICS:
            self._writer.write(topic, t_ns, data)
