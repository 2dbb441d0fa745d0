"""`dhc bag play`: publish a bag's serialized messages with their recorded timing.

Each topic gets an rclpy publisher of its recorded type (imported from 'pkg/msg/Type') with the
QoS its original publishers offered (rosbag2's rule: the recorded reliability and durability when
all publishers agreed, else rclpy's defaults), so that sensor-data images stay best effort and
the goal image stays transient-local: subscribers that start late still get it. Messages are
published as the recorded bytes, not converted.

Timing: message i goes out at t0 + (stamp_i - start) / rate on the monotonic clock, t0 being
when the first message has been read from the bag; if the player falls behind it publishes at
once, without skipping. With a start offset, the last
message before the offset of every transient-local topic is published first, as a latched
publisher would have delivered it to a subscriber joining at that point.
"""

from __future__ import annotations

import importlib
import threading
import time
from collections.abc import Sequence

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from dhc_ros.bag.storage import BagError, BagReader, TopicRecord, normalize_topic
from dhc_ros.nodes.fastdds_large_samples import large_sample_warning
from dhc_ros.nodes.stop_signals import catch_stop_signals, restore_signals

__all__ = ['Player', 'message_class', 'play', 'playback_qos']


def message_class(msgtype: str):
    """The Python message class of 'pkg/msg/Type'.

    Raises:
        BagError: naming the type, if it is malformed or its package is not installed.
    """
    parts = msgtype.split('/')
    if len(parts) != 3 or parts[1] != 'msg' or not all(parts):
        raise BagError(f'unknown message type {msgtype!r}: expected the form pkg/msg/Type')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.msg'), parts[2])
    except (ImportError, AttributeError):
        raise BagError(f'unknown message type {msgtype!r}: the Python package {parts[0]} has no '
                       f'msg.{parts[2]} (is {parts[0]} installed?)') from None


def playback_qos(topic: TopicRecord) -> QoSProfile:
    """The QoS to publish a recorded topic with.

    Reliability and durability are the recorded offers' when all agree (rclpy's defaults,
    reliable and volatile, otherwise or when none is recorded). The graph reports no history
    depth of remote publishers, so the depth is 10, and 1 for transient-local topics: a late
    subscriber gets the latest latched message, as from the original publisher of depth 1.
    """
    offers = topic.qos
    rel = {q.reliability.name for q in offers}
    dur = {q.durability.name for q in offers}
    reliability = ReliabilityPolicy.RELIABLE
    durability = DurabilityPolicy.VOLATILE
    if len(rel) == 1 and (r := rel.pop()) in ('RELIABLE', 'BEST_EFFORT'):
        reliability = ReliabilityPolicy[r]
    if len(dur) == 1 and (d := dur.pop()) in ('VOLATILE', 'TRANSIENT_LOCAL'):
        durability = DurabilityPolicy[d]
    depth = max(q.depth for q in offers) if offers else 0
    if depth <= 0:
        depth = 1 if durability == DurabilityPolicy.TRANSIENT_LOCAL else 10
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


class Player(Node):
    """Publishers for the topics of an open bag.

    Args:
        bag: the open bag.
        topics: the topics to play (relative names are taken as absolute); None plays all.
        **kwargs: passed to Node (context=, ...).

    Raises:
        BagError: a topic is not in the bag, or its type is not installed.
    """

    def __init__(self, bag: BagReader, topics: Sequence[str] | None = None, *,
                 node_name: str = 'dhc_bag_player', **kwargs):
        names = sorted(bag.topics) if topics is None else sorted({normalize_topic(t) for t in topics})
        if missing := [t for t in names if t not in bag.topics]:
            raise BagError(f'{bag.path}: no topic {", ".join(missing)} in the bag '
                           f'(it has {", ".join(sorted(bag.topics)) or "no topics"})')
        classes = {t: message_class(bag.topics[t].msgtype) for t in names}
        super().__init__(node_name, start_parameter_services=False, **kwargs)
        self.bag = bag
        self.qos = {t: playback_qos(bag.topics[t]) for t in names}
        self.publishers_by_topic = {t: self.create_publisher(classes[t], t, self.qos[t]) for t in names}
        self.counts = dict.fromkeys(names, 0)

    def transport_warnings(self) -> list[str]:
        """Warnings for best-effort topics whose messages do not fit Fast DDS's default segment.

        Judged by each topic's first message (fastdds.large_sample_warning): colour images, typically.
        """
        out = []
        for t, qos in self.qos.items():
            if qos.reliability != ReliabilityPolicy.BEST_EFFORT:
                continue
            messages = self.bag.messages([t])  # a generator: closed after its first message
            first = next(messages, None)
            messages.close()
            if first is not None and (why := large_sample_warning(f'messages on {t}', len(first[3]))):
                out.append(why)
        return out

    def wait_for_subscribers(self, timeout: float, stop: threading.Event) -> list[str]:
        """Wait until every topic has a matched subscriber; returns those still without one."""
        deadline = time.monotonic() + timeout
        while True:
            lonely = [t for t, p in self.publishers_by_topic.items() if p.get_subscription_count() == 0]
            if not lonely or time.monotonic() >= deadline or stop.is_set():
                return lonely
            stop.wait(0.05)

    def play_once(self, rate: float = 1.0, start: float = 0.0, stop: threading.Event | None = None) -> int:
        """Publish the bag from `start` seconds after its beginning; returns the message count.

        Raises:
            BagError: the bag's data cannot be read.
        """
        stop = stop or threading.Event()
        bag = self.bag
        if bag.start_ns is None:
            return 0
        begin = bag.start_ns + int(round(start * 1e9))
        topics = list(self.publishers_by_topic)
        n = 0
        if start > 0:
            latched = [t for t in topics if self.qos[t].durability == DurabilityPolicy.TRANSIENT_LOCAL]
            last = {}
            for topic, _type, _t, data in (bag.messages(latched, stop_ns=begin) if latched else ()):
                last[topic] = data
            for topic, data in last.items():
                self.publishers_by_topic[topic].publish(data)
                self.counts[topic] += 1
                n += 1
        t0 = None
        for topic, _type, t, data in bag.messages(topics, start_ns=begin):
            if t0 is None:
                # The clock starts with the first message in hand: opening the bag and reading its
                # first chunk (slow on a loaded machine) would otherwise eat into the first gaps,
                # and the messages due meanwhile would go out at once.
                t0 = time.monotonic()
            wait = t0 + (t - begin) * 1e-9 / rate - time.monotonic()
            if wait > 0 and stop.wait(wait):
                break
            if stop.is_set():
                break
            self.publishers_by_topic[topic].publish(data)
            self.counts[topic] += 1
            n += 1
        return n

    def wait_for_acks(self, timeout: float = 2.0) -> None:
        """Give reliable subscribers time to receive the last messages before shutting down."""
        from rclpy.duration import Duration

        deadline = time.monotonic() + timeout
        for t, pub in self.publishers_by_topic.items():
            if self.qos[t].reliability == ReliabilityPolicy.RELIABLE:
                left = max(0.0, deadline - time.monotonic())
                pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))


def play(path, rate: float = 1.0, loop: bool = False, topics: Sequence[str] | None = None,
         start: float = 0.0, delay: float = 0.0, wait_for_subscribers: float = 0.0, *,
         stop: threading.Event | None = None, log=print) -> dict:
    """Play a bag until it ends (or forever with loop) or SIGINT/SIGTERM/`stop`; returns counts.

    Args:
        path: the bag.
        rate: playback speed factor (> 0).
        loop: start again at the end.
        topics: topics to play; None for all.
        start: seconds after the bag's first message to start at (>= 0).
        delay: seconds to wait after creating the publishers (discovery).
        wait_for_subscribers: wait up to this long for every topic to have a subscriber.

    Raises:
        BagError: bad arguments, an unreadable bag, a missing topic or an unknown type.
    """
    import math

    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    if not (math.isfinite(rate) and rate > 0):
        raise BagError(f'--rate must be > 0, got {rate}')
    if not (math.isfinite(start) and start >= 0):
        raise BagError(f'--start must be >= 0 s, got {start}')
    for name, v in (('--delay', delay), ('--wait-for-subscribers', wait_for_subscribers)):
        if not (math.isfinite(v) and v >= 0):
            raise BagError(f'{name} must be >= 0 s, got {v}')
    stop = stop or threading.Event()
    with BagReader(path) as bag:
        if bag.start_ns is not None and start > bag.duration_s:
            raise BagError(f'--start {start} s is past the end of the bag ({bag.duration_s:.3f} s)')
        old = catch_stop_signals(stop)
        ctx = Context()
        rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
        player = None
        try:
            player = Player(bag, topics, context=ctx)
            for why in player.transport_warnings():
                log(f'warning: {why}')
            if wait_for_subscribers > 0:
                lonely = player.wait_for_subscribers(wait_for_subscribers, stop)
                if lonely:
                    log(f'warning: no subscriber on {", ".join(lonely)} after {wait_for_subscribers} s')
            if delay > 0:
                stop.wait(delay)
            log(f'playing {path} ({bag.message_count} messages, {bag.duration_s:.3f} s) at rate {rate}')
            loops = 0
            while not stop.is_set():
                n = player.play_once(rate, start, stop)
                loops += 1
                if not loop or n == 0:
                    break
            player.wait_for_acks()
            return {'topics': dict(player.counts), 'loops': loops}
        finally:
            if player is not None:
                player.destroy_node()
            rclpy.try_shutdown(context=ctx)
            restore_signals(old)
