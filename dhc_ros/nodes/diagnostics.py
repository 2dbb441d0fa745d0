"""/diagnostics, as diagnostic_aggregator, rqt_robot_monitor and Foxglove read it.

Each node hands its current status to a DiagnosticsPublisher as often as it has one; the
publisher sends it on `/diagnostics` (absolute: diagnostic_aggregator listens there whatever the
node's namespace) about once a second, and at once when the level changes, with the status
named by the node's fully qualified name, as diagnostic_updater names it.
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

__all__ = ['DIAGNOSTICS_TOPIC', 'DiagnosticsPublisher']

DIAGNOSTICS_TOPIC = '/diagnostics'


class DiagnosticsPublisher:
    """A node's one status on /diagnostics: at most every `period` s, and on every level change."""

    def __init__(self, node, period: float = 1.0, clock=time.monotonic):
        self._node = node
        self._pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self._period, self._clock = period, clock
        self._last_level: int | None = None
        self._last_time: float | None = None
        self.published = 0

    def due(self, level: int) -> bool:
        """Whether a status of this level would be published now (build the fields only then)."""
        now = self._clock()
        return (level != self._last_level or self._last_time is None
                or now - self._last_time >= self._period)

    def update(self, level: int, message: str, hardware_id: str, fields: dict, stamp=None) -> bool:
        """Publish the status if it is due; True if it was."""
        if not self.due(level):
            return False
        st = DiagnosticStatus(name=self._node.get_fully_qualified_name(), hardware_id=hardware_id,
                              level=level, message=message)
        st.values = [KeyValue(key=str(k), value=str(v)) for k, v in fields.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = stamp if stamp is not None else self._node.get_clock().now().to_msg()
        self._pub.publish(arr)
        self._last_level, self._last_time = level, self._clock()
        self.published += 1
        return True
