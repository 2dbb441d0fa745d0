"""behavior/supervised_loop: controller_node's supervisor on the kinematic vehicle, to goal_reached."""

import numpy as np
import pytest

from dhc_ros.behavior.supervised_loop import run_supervised
from dhc_ros.behavior.supervisor import CommandSupervisor
from dhc_ros.core.control import ControllerConfig, homography_error
from dhc_ros.core.homography import euclidean_homography, plane_in_camera
from dhc_ros.core.law_sim import run_analytic
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.params.controller_params import TABLE, ControllerSettings

SC = paper_scenario()
N, D = plane_in_camera(SC.plane, SC.goal)


def supervisor(**kw) -> CommandSupervisor:
    p = dict(TABLE.defaults(), n=[float(v) for v in N], d=float(D), **kw)
    return CommandSupervisor(ControllerSettings.from_parameters(p))


def test_the_goal_test_fires_inside_l_e_where_h_is_within_the_tolerance():
    run = run_supervised(supervisor(), SC.goal, SC.start, SC.plane)
    assert run.t_le is not None and run.t_goal is not None and run.t_le < run.t_goal
    # The last pose is where goal_reached turned true: its H is within goal_tolerance.
    assert homography_error(euclidean_homography(SC.goal, run.poses[-1], SC.plane)) < 0.005
    assert len(run.poses) == len(run.commands) + 1
    # The law alone arrives within l_e at the same step: the supervisor adds nothing on the way.
    law = run_analytic(SC.goal, SC.start, SC.plane, ControllerConfig(n=tuple(N), d=D))
    assert run.t_le == pytest.approx(law.time, abs=1e-9)


def test_after_the_goal_stop_at_goal_holds_the_base_still():
    run = run_supervised(supervisor(), SC.goal, SC.start, SC.plane, after_goal=0.5)
    k = int(round(run.t_goal * 30))
    assert np.all(run.commands[k:] == 0.0) and len(run.commands) > k + 10
    assert np.allclose(run.poses[k + 1:], run.poses[k + 1])


def test_a_supervisor_that_is_not_enabled_never_moves_and_never_reaches():
    run = run_supervised(supervisor(start_enabled=False), SC.goal, SC.start, SC.plane, t_max=2.0)
    assert run.t_goal is None and run.t_le is None
    assert np.all(run.commands == 0.0) and np.allclose(run.poses, SC.start)
