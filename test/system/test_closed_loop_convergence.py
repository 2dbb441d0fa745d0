"""The closed loop with convergence_law scheduled: the three nodes arrive sooner, and say which law runs."""

import pytest
from rclpy.parameter import Parameter
from rclpy_harness import Harness

from dhc_ros.core.convergence import minimum_time_bound
from dhc_ros.core.paper import L_E
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.core.vehicle import Limits
from dhc_ros.nodes.controller_node import ControllerNode
from dhc_ros.nodes.sim_node import SimNode
from dhc_ros.nodes.tracker_node import TrackerNode
from dhc_ros.params.presets import REALISTIC_BASE
from dhc_ros.system.closed_loop import ClosedLoop, LoopOptions
from dhc_ros.system.run_monitor import RunMonitor

pytestmark = pytest.mark.slow
SC = paper_scenario()
BOUND = minimum_time_bound(SC.start, SC.goal, Limits())
T_MAX = 60.0


def test_three_nodes_with_the_scheduled_law_converge_and_report_it():
    h = Harness()
    try:
        h.add(SimNode(context=h.context))
        h.add(TrackerNode(context=h.context))
        h.add(ControllerNode(context=h.context, parameter_overrides=[
            Parameter('convergence_law', value='scheduled')]))
        mon = h.add(RunMonitor(context=h.context))
        assert h.spin_until(lambda: mon.distance() < L_E and mon.rec.goal_reached, T_MAX), mon.error()
        assert mon.rec.controller.get('convergence_law') == 'scheduled'
    finally:
        h.close()


def test_installed_nodes_with_the_scheduled_law_on_a_base_with_dynamics(tmp_path):
    """`dhc demo --realistic-base --convergence-law scheduled`: the demo's gains, no ringing."""
    from dhc_ros.cli.demo import REALISTIC_GAIN_FAR, REALISTIC_GAIN_NEAR, arrival_figures

    opts = LoopOptions(t_max=T_MAX, sim=dict(REALISTIC_BASE),
                       controller={'convergence_law': 'scheduled',
                                   'convergence_gain_far': REALISTIC_GAIN_FAR,
                                   'convergence_gain_near': REALISTIC_GAIN_NEAR})
    with ClosedLoop(opts, log_dir=tmp_path) as loop:
        assert loop.run_to_goal(), loop.summary(False)
        s = loop.summary(True)
        a = arrival_figures(loop.monitor.rec.poses, loop.t_start, SC.goal, SC.start)
    assert 'convergence_law=scheduled' in (tmp_path / 'controller_node.log').read_text()
    assert BOUND < s['time_s'] and a['overshoot_m'] < 0.05
