"""The supervisor with convergence_law (issue 25): the law it runs, and closed loops with each law.

The closed loops here are controller_node's data path (CommandSupervisor) on the kinematic
vehicle with analytic homographies at the camera's 30 Hz, the goal being the supervisor's own
goal_reached: what `dhc demo` measures, without images and DDS.
"""

import math

import numpy as np
import pytest

from dhc_ros.behavior.supervised_loop import run_supervised
from dhc_ros.behavior.supervisor import CommandSupervisor
from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.control import ZERO, mounted_command
from dhc_ros.core.convergence import ConvergenceConfig, law_command, minimum_time_bound
from dhc_ros.core.homography import euclidean_homography, plane_in_camera
from dhc_ros.core.paper import L_E
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.core.vehicle import Limits
from dhc_ros.params.controller_params import TABLE, ControllerSettings
from dhc_ros.params.table import ParameterError

SC = paper_scenario()
N, D = plane_in_camera(SC.plane, SC.goal)
DT = 1.0 / 30.0
S = 1_000_000_000
BOUND = minimum_time_bound(SC.start, SC.goal, Limits())


def settings(**kw) -> ControllerSettings:
    p = dict(TABLE.defaults(), n=[float(v) for v in N], d=float(D), **kw)
    return ControllerSettings.from_parameters(p)


def closed_loop(sup: CommandSupervisor, start=SC.start, t_max=40.0, after_goal=0.0):
    """Drive from start until goal_reached (+ after_goal s): (t_le, t_goal, poses, commands)."""
    run = run_supervised(sup, SC.goal, start, SC.plane, dt=DT, t_max=t_max, after_goal=after_goal)
    return run.t_le, run.t_goal, run.poses, run.commands


def overshoot(poses, start=SC.start):
    e = poses[:, :2] - np.asarray(SC.goal[:2])
    away = np.sign(np.asarray(SC.goal[:2]) - np.asarray(start[:2]))
    return float(np.hypot(*np.maximum(0.0, e * away).max(axis=0)))


def test_the_default_is_the_p_law_and_the_status_names_the_law():
    s = ControllerSettings.from_parameters(TABLE.defaults())
    assert s.convergence_law == 'p' and s.convergence == ConvergenceConfig()
    sup = CommandSupervisor(s)
    assert sup.convergence_law == 'p'
    sup.configure(settings(convergence_law='scheduled'))
    assert sup.convergence_law == 'scheduled'


@pytest.mark.parametrize('law', ['p', 'scheduled'])
@pytest.mark.parametrize('mount', [CameraMount(), CameraMount(x=0.2, z=0.3, pitch=0.12)])
def test_the_supervisor_publishes_the_chosen_laws_command(law, mount):
    conv = ConvergenceConfig(gain_far=4.0, vicinity=0.01, same_path_as_p=True)
    s = settings(convergence_law=law, convergence_gain_far=4.0, convergence_vicinity=0.01,
                 convergence_same_path=True,
                 camera_mount=[mount.x, mount.y, mount.z, mount.roll, mount.pitch, mount.yaw])
    assert s.convergence == conv
    sup = CommandSupervisor(s)
    for k, pose in enumerate([(-4.0, -4.0, math.pi / 4), (0.0, 0.5, 0.2), (1.95, 1.97, 0.01)]):
        h = euclidean_homography(SC.goal, pose, SC.plane)
        up = sup.on_homography(h, k * S // 30)
        want = law_command(law, h, s.law, mount, conv)
        assert up.command == want
        if law == 'p':
            assert up.command == mounted_command(h, s.law, mount)


def test_bad_convergence_parameters_are_refused_naming_the_parameter():
    for name, value in (('convergence_law', 'pid'), ('convergence_gain_far', 0.0),
                        ('convergence_gain_far', 'fast'), ('convergence_vicinity', -1.0),
                        ('convergence_same_path', 1.0)):
        with pytest.raises(ParameterError, match=name):
            settings(**{name: value})


def test_start_warnings_name_a_vicinity_below_the_goal_test_and_a_gain_the_base_cannot_brake_from():
    assert settings(convergence_law='scheduled').convergence_warnings() == []
    assert settings(convergence_vicinity=0.001).convergence_warnings() == []  # p: not read
    w = settings(convergence_law='scheduled', convergence_vicinity=0.004).convergence_warnings()
    assert len(w) == 1 and 'convergence_vicinity' in w[0] and 'goal_tolerance' in w[0]
    w = settings(convergence_law='scheduled', convergence_gain_far=0.4,
                 convergence_gain_near=0.0).convergence_warnings()
    assert len(w) == 1 and 'is the P law' in w[0]
    w = settings(convergence_law='scheduled', convergence_gain_far=0.4).convergence_warnings()
    assert len(w) == 1 and 'gain_far has no effect' in w[0] and 'gain_near everywhere' in w[0]
    assert settings(convergence_law='scheduled', convergence_gain_far=2.0).convergence_warnings() == []
    limited = dict(max_accel=[1.0, 1.0, 2.0], max_decel=[1.0, 1.0, 2.0])
    w = settings(convergence_law='scheduled', **limited).start_warnings()
    assert any('convergence_gain_far 10 > 2 max_decel' in x for x in w)
    ok = settings(convergence_law='scheduled', convergence_gain_far=3.0, **limited)
    assert not any('convergence' in x for x in ok.start_warnings())
    w = settings(convergence_law='scheduled', convergence_gain_far=3.0, convergence_gain_near=5.0,
                 **limited).start_warnings()
    assert any('convergence_gain_near 5 > 2 max_decel' in x for x in w)  # gain_near brakes too


def test_closed_loop_scheduled_reaches_goal_reached_within_1_15_times_the_bound_and_p_does_not():
    p_le, p_goal, p_poses, _ = closed_loop(CommandSupervisor(settings()))
    s_le, s_goal, s_poses, _ = closed_loop(CommandSupervisor(settings(convergence_law='scheduled')))
    assert BOUND == pytest.approx(12.157, abs=1e-3)
    assert p_goal > 1.5 * BOUND  # the P law's asymptotic creep (19.4 s)
    assert BOUND < s_le <= s_goal <= 1.15 * BOUND
    assert s_goal <= 0.75 * p_goal
    assert overshoot(s_poses) <= 0.02 and overshoot(p_poses) <= 0.02
    # Where it stops: set by the goal test, within l_e, as for P.
    for poses in (p_poses, s_poses):
        e = poses[-1] - np.asarray(SC.goal)
        assert np.linalg.norm(e) < L_E


def test_closed_loop_scheduled_stops_at_the_goal_and_holds_zero():
    sup = CommandSupervisor(settings(convergence_law='scheduled'))
    _, t_goal, _, cmds = closed_loop(sup, after_goal=0.5)
    assert t_goal is not None
    k = int(round(t_goal / DT))
    assert np.all(cmds[k:] == 0.0) and sup.state == 'goal_reached' and sup.law_cmd == ZERO


@pytest.mark.parametrize('start', [(0.0, -3.0, 0.6), (3.0, -1.0, 0.9), (-2.0, 0.0, 0.3)])
def test_closed_loop_scheduled_is_never_slower_than_p_from_other_starts(start):
    _, p_goal, _, _ = closed_loop(CommandSupervisor(settings()), start)
    _, s_goal, s_poses, _ = closed_loop(CommandSupervisor(settings(convergence_law='scheduled')), start)
    assert s_goal is not None and p_goal is not None
    assert minimum_time_bound(start, SC.goal, Limits()) < s_goal < p_goal
    assert overshoot(s_poses, start) <= 0.02


def test_closed_loop_scheduled_with_a_wrong_normal_and_estimated_alpha_converges():
    n_hat = [0.8 * N[0], 0.0, 1.2 * N[2]]  # IV-B's error range
    s = ControllerSettings.from_parameters(dict(TABLE.defaults(), n=n_hat, d=float(D),
                                                convergence_law='scheduled', alpha_mode='estimated'))
    s_le, s_goal, _, _ = closed_loop(CommandSupervisor(s))
    assert s_le is not None and s_goal is not None and s_goal < 1.3 * BOUND
