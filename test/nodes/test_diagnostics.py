"""diagnostics: one status per node on /diagnostics, about once a second and at once on a level change."""

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy_harness import Harness

from dhc_ros.nodes.diagnostics import DIAGNOSTICS_TOPIC, DiagnosticsPublisher


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_publishes_once_a_period_and_at_once_on_a_level_change():
    h = Harness()
    try:
        node = h.add(rclpy.create_node('diag_test', namespace='/robot1', context=h.context))
        got = []
        listener = h.node('listener')
        listener.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, got.append, 50)
        clock = FakeClock()
        diag = DiagnosticsPublisher(node, period=1.0, clock=clock)
        assert h.spin_until(lambda: diag._pub.get_subscription_count() > 0, 5.0)
        ok, warn = DiagnosticStatus.OK, DiagnosticStatus.WARN
        sent = [diag.update(ok, 'tracking', 'camera', {'frames': i}) for i in range(30)]  # 30 frames
        assert sent == [True] + [False] * 29
        clock.t += 0.5
        assert diag.update(warn, 'lost', 'camera', {}) and not diag.update(warn, 'lost', 'camera', {})
        clock.t += 1.0
        assert diag.update(warn, 'lost', 'camera', {'frames': 31})
        assert h.spin_until(lambda: len(got) == 3, 5.0)
        (st,) = got[0].status
        assert st.name == '/robot1/diag_test' and st.hardware_id == 'camera' and st.level == ok
        assert [kv.key for kv in st.values] == ['frames'] and st.values[0].value == '0'
        assert [a.status[0].level for a in got] == [ok, warn, warn]
    finally:
        h.close()
