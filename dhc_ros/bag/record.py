"""`dhc bag record`: serialized messages from the ROS graph into a rosbag2 bag.

The recorder finds topics and their types in the graph and polls it again every `poll_period`
seconds, so topics that appear later are recorded too. A topic is subscribed once it has a
publisher, with a QoS every publisher can serve (as rosbag2 does): reliable only if all offer
reliable, transient-local only if all offer it (so the latched goal image is received even when
it was published before recording started), and a deep history so that a slow disk does not drop
images. Messages are taken as serialized bytes (raw subscriptions: no conversion) and stamped
with their receive time; the publishers' offered QoS profiles go into the bag's metadata.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from dhc_ros.bag.storage import DEFAULT_EXCLUDED, BagError, BagWriter, ensure_type, is_hidden, normalize_topic
from dhc_ros.msgs.stamps import split_ns
from dhc_ros.nodes.stop_signals import catch_stop_signals, restore_signals

__all__ = ['Recorder', 'qos_from_rclpy', 'record', 'request_qos']

# Messages a subscription buffers while the recorder is busy writing (images: ~1 MB each).
DEPTH = 100


def _qos_time(ns: int):
    from rosbags.interfaces import QosTime

    sec, nsec = split_ns(ns)
    return QosTime(sec, nsec)


def qos_from_rclpy(p: QoSProfile):
    """The rosbags Qos record of an rclpy QoSProfile (an offered profile from the graph).

    The enum values are rmw's on both sides; durations become (sec, nsec), so rclpy's infinite
    duration is rmw's RMW_DURATION_INFINITE {9223372036, 854775807}, as rosbag2 stores it.
    """
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability

    return Qos(QosHistory(int(p.history)), int(p.depth), QosReliability(int(p.reliability)),
               QosDurability(int(p.durability)), _qos_time(p.deadline.nanoseconds),
               _qos_time(p.lifespan.nanoseconds), QosLiveliness(int(p.liveliness)),
               _qos_time(p.liveliness_lease_duration.nanoseconds),
               bool(p.avoid_ros_namespace_conventions))


def request_qos(offers: Sequence[QoSProfile], depth: int = DEPTH) -> QoSProfile:
    """A subscription QoS compatible with every offered profile (rosbag2's adaptation rule)."""
    reliable = bool(offers) and all(o.reliability == ReliabilityPolicy.RELIABLE for o in offers)
    latched = bool(offers) and all(o.durability == DurabilityPolicy.TRANSIENT_LOCAL for o in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _type_hash(infos) -> str | None:
    """The RIHS01 hash the publishers report, None if they report none or disagree."""
    hashes = {str(i.topic_type_hash) for i in infos}
    if len(hashes) != 1:
        return None
    h = hashes.pop()
    return h if h.startswith('RIHS01_') and set(h[7:]) != {'0'} else None


class Recorder(Node):
    """Records topics of the graph into a BagWriter (raw subscriptions, adapted QoS).

    Args:
        writer: the open bag; the recorder adds topics and writes messages, the caller
            closes it.
        topics: topic names to record (relative names are taken as absolute); None records
            every topic except hidden ones and DEFAULT_EXCLUDED.
        poll_period: seconds between looks at the graph for new topics.
        depth: history depth of the subscriptions.
        **kwargs: passed to Node (context=, ...).
    """

    def __init__(self, writer: BagWriter, topics: Sequence[str] | None = None, *,
                 poll_period: float = 0.2, depth: int = DEPTH, node_name: str = 'dhc_bag_recorder',
                 **kwargs):
        super().__init__(node_name, start_parameter_services=False, **kwargs)
        self._writer = writer
        self._wanted = None if topics is None else {normalize_topic(t) for t in topics}
        self._depth = int(depth)
        self._subs: dict[str, object] = {}
        self._requested: dict[str, QoSProfile] = {}
        self._skipped: dict[str, str] = {}  # topic -> reason, reported once
        self._warned_offers: set[str] = set()
        self.errors: list[str] = []
        self._on_timer()
        self._timer = self.create_timer(poll_period, self._on_timer)

    @property
    def recorded_topics(self) -> list[str]:
        """Topics subscribed so far."""
        return sorted(self._subs)

    def publisher_count(self, name: str) -> int:
        """Publishers matched with the subscription of topic `name` (0 if not subscribed yet)."""
        sub = self._subs.get(normalize_topic(name))
        return 0 if sub is None else sub.get_publisher_count()

    @property
    def skipped_topics(self) -> dict[str, str]:
        """Topics that cannot be recorded, with the reason."""
        return dict(self._skipped)

    def _selected(self, name: str) -> bool:
        if self._wanted is not None:
            return name in self._wanted
        return name not in DEFAULT_EXCLUDED and not is_hidden(name)

    def _skip(self, name: str, reason: str) -> None:
        if name not in self._skipped:
            self._skipped[name] = reason
            self.get_logger().error(f'not recording {name}: {reason}')

    def _on_timer(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if not self._selected(name) or name in self._skipped:
                continue
            infos = self.get_publishers_info_by_topic(name)
            if name in self._subs:
                self._check_offers(name, infos)
                continue
            if not infos:
                continue  # no publisher yet: its QoS is unknown, look again later
            if len(types) != 1:
                self._skip(name, f'it has several types ({", ".join(types)})')
                continue
            try:
                self._subscribe(name, types[0], infos)
            except BagError as exc:
                self._skip(name, str(exc))
                if self._wanted is not None:
                    self.errors.append(f'{name}: {exc}')

    def _subscribe(self, name: str, msgtype: str, infos) -> None:
        import importlib

        ensure_type(msgtype)
        pkg, _, cls = msgtype.split('/')
        try:
            msg_class = getattr(importlib.import_module(f'{pkg}.msg'), cls)
        except (ImportError, AttributeError) as exc:
            # A raw subscription still needs the type support of the type.
            raise BagError(f'message type {msgtype!r} is not installed for Python ({exc})') from exc
        offers = [i.qos_profile for i in infos]
        self._writer.add_topic(name, msgtype, [qos_from_rclpy(o) for o in offers], _type_hash(infos))
        qos = request_qos(offers, self._depth)
        self._requested[name] = qos
        self._subs[name] = self.create_subscription(
            msg_class, name, lambda data, topic=name: self._on_message(topic, data), qos, raw=True)
        self.get_logger().info(
            f'recording {name} ({msgtype}, {qos.reliability.name.lower()} '
            f'{qos.durability.name.lower()}, {len(offers)} publisher(s))')

    def _check_offers(self, name: str, infos) -> None:
        """Warn once when a later publisher offers a QoS the subscription cannot match."""
        if name in self._warned_offers:
            return
        req = self._requested[name]
        for i in infos:
            o = i.qos_profile
            reliable, latched = ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL
            if ((req.reliability == reliable and o.reliability != reliable)
                    or (req.durability == latched and o.durability != latched)):
                self._warned_offers.add(name)
                self.get_logger().warn(
                    f'{name}: publisher {i.node_namespace.rstrip("/")}/{i.node_name} offers '
                    f'{o.reliability.name.lower()} {o.durability.name.lower()}, which the recording '
                    f'subscription ({req.reliability.name.lower()} {req.durability.name.lower()}) '
                    'does not match: its messages are not recorded')
                return

    def _on_message(self, topic: str, data: bytes) -> None:
        self._writer.write(topic, self.get_clock().now().nanoseconds, data)


def record(out, topics: Sequence[str] | None = None, storage: str = 'mcap',
           duration: float | None = None, *, stop: threading.Event | None = None,
           poll_period: float = 0.2, log=print) -> dict:
    """Record until SIGINT, SIGTERM, `stop` is set or `duration` seconds pass; returns counts.

    The bag appears at `out` only when it is complete. Runs its own rclpy context, with the
    signal handlers of this function (rclpy's would abort the spin before the bag is closed).

    Raises:
        BagError: out exists, or a requested topic cannot be recorded (unknown type).
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    stop = stop or threading.Event()
    old = catch_stop_signals(stop)
    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        with BagWriter(out, storage) as writer:
            node = Recorder(writer, topics, poll_period=poll_period, context=ctx)
            executor = SingleThreadedExecutor(context=ctx)
            executor.add_node(node)
            log(f'recording to {out} ({storage}); Ctrl-C stops')
            deadline = None if duration is None else time.monotonic() + duration
            while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
                executor.spin_once(timeout_sec=0.05)
                if node.errors:
                    raise BagError('; '.join(node.errors))
            executor.shutdown()
            skipped = node.skipped_topics
            node.destroy_node()
            node = None
            counts = writer.topics
        if topics is not None:
            missing = sorted({normalize_topic(t) for t in topics} - set(counts) - set(skipped))
            for t in missing:
                log(f'warning: {t} had no publisher; it is not in the bag')
        return {'path': str(writer.path), 'topics': counts, 'skipped': skipped}
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        restore_signals(old)
