import math

import numpy as np
import pytest

from dhc_ros.core.control import ZERO, direct_command
from dhc_ros.core.homography import euclidean_homography
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.core.supervisor import CommandSupervisor
from dhc_ros.params.controller_node import TABLE, ControllerSettings

SC = paper_scenario()
H = euclidean_homography(SC.goal, (0.0, 1.0, 0.2), SC.plane)
PARAMS = dict(TABLE.defaults(), c1=-0.5, c2=-0.5, n=[-math.sqrt(0.5), 0.0, math.sqrt(0.5)], d=math.sqrt(18.0),
              alpha_mode='zero', policy='auto', vx_max=0.5, vy_max=0.5, wz_max=0.5, keep_direction=False,
              min_denominator=0.05, goal_tolerance=0.005, goal_consecutive=3, stop_at_goal=True,
              timeout=0.5, rate=20.0, input_max_condition=1e4, input_max_planar_residual=0.2)
S = 1_000_000_000


def test_watchdog_on_an_explicit_clock():
    sup = CommandSupervisor(ControllerSettings.from_parameters(PARAMS))
    assert sup.on_tick(0) == (ZERO, False)  # nothing valid yet: zero from the start
    up = sup.on_homography(H, 1 * S)
    assert up.resumed and not up.goal_reached and up.command != ZERO and up.dropped is None
    assert sup.on_tick(int(1.4 * S)) is None  # fresh
    assert sup.on_tick(int(1.6 * S)) == (ZERO, True)  # stale: newly timed out
    assert sup.on_tick(int(1.7 * S)) == (ZERO, False)
    assert sup.counts == {'received': 1, 'accepted': 1, 'dropped': 0, 'timeouts': 1}


def test_drops_are_counted_by_reason_and_never_give_a_command():
    sup = CommandSupervisor(ControllerSettings.from_parameters(PARAMS))
    bad = np.eye(3)
    bad[1, 1] = math.nan
    up = sup.on_homography(bad, 0)
    assert up.command is None and 'NaN' in up.dropped
    up = sup.on_invalid('homography needs 9 values after data_offset 0, got 8')
    assert up.command is None and '9 values' in up.dropped
    assert sup.counts['dropped'] == 2 and sup.counts['accepted'] == 0
    assert sup.timed_out


def test_stop_at_goal_after_consecutive_identity():
    sup = CommandSupervisor(ControllerSettings.from_parameters(PARAMS))
    outs = [sup.on_homography(np.eye(3), k * S // 30) for k in range(3)]
    assert [o.goal_reached for o in outs] == [False, False, True]
    assert outs[-1].command == ZERO


@pytest.mark.parametrize('name, value, word', [('timeout', 0.0, 'timeout'), ('n', [1.0, 0.0], '3 elements'),
                                               ('goal_consecutive', 0, 'goal_consecutive'),
                                               ('c1', 1.0, 'c1')])
def test_settings_name_the_bad_parameter(name, value, word):
    with pytest.raises(ValueError, match=word):
        ControllerSettings.from_parameters({**PARAMS, name: value})


def make(**overrides):
    return CommandSupervisor(ControllerSettings.from_parameters({**PARAMS, **overrides}))


def test_watchdog_boundary_is_exactly_timeout():
    # timeout 0.5 s: an H exactly 0.5 s old is still fresh, one nanosecond more is stale.
    sup = make()
    sup.on_homography(H, 3 * S)
    assert sup.on_tick(3 * S + S // 2) is None
    assert sup.on_tick(3 * S + S // 2 + 1) == (ZERO, True)
    assert sup.timed_out and sup.counts['timeouts'] == 1


@pytest.mark.parametrize('timeout', [2.0, 0.3, 0.1, 0.7])
def test_watchdog_boundary_follows_the_timeout_parameter(timeout):
    # 0.3 and 0.7 s are not exact in binary: the boundary must still be the nanosecond.
    sup = make(timeout=timeout)
    t0 = 3 * S
    sup.on_homography(H, t0)
    assert sup.on_tick(t0 + round(timeout * S)) is None
    assert sup.on_tick(t0 + round(timeout * S) + 1) == (ZERO, True)


# Near the goal: ||H - I|| = 0.058, and the law still asks for vx = 0.049 m/s.
H_NEAR = euclidean_homography(SC.goal, (1.9, 2.0, 0.03), SC.plane)


@pytest.mark.parametrize('stop', [False, True])
def test_stop_at_goal_decides_the_command_at_the_goal(stop):
    sup = make(goal_tolerance=0.1, goal_consecutive=1, stop_at_goal=stop)
    law = direct_command(H_NEAR, sup.settings.law)
    assert abs(law.vx) > 0.04
    up = sup.on_homography(H_NEAR, 0)
    assert up.goal_reached
    assert up.command == (ZERO if stop else law)
    assert sup.last_cmd == up.command


def test_goal_streak_starts_again_after_a_timeout():
    sup = make()  # goal_consecutive = 3
    assert not any(sup.on_homography(np.eye(3), k * S // 10).goal_reached for k in range(2))
    assert sup.on_tick(1 * S) == (ZERO, True)
    outs = [sup.on_homography(np.eye(3), 2 * S + k * S // 10) for k in range(3)]
    assert [o.goal_reached for o in outs] == [False, False, True]
    assert [o.command == ZERO for o in outs] == [False, False, True]


def test_resumed_only_on_the_first_valid_h_after_a_timeout():
    sup = make()
    bad = np.diag([1.0, 1.0, 0.0])
    flags = [sup.on_homography(H, 0).resumed, sup.on_homography(H, S // 10).resumed]
    sup.on_tick(1 * S)
    assert sup.on_homography(bad, 2 * S).resumed is False  # a dropped H does not resume
    flags += [sup.on_homography(H, 2 * S).resumed, sup.on_homography(H, 2 * S + 1).resumed]
    assert flags == [True, False, True, False]


def test_a_dropped_h_does_not_feed_the_watchdog():
    sup = make()
    bad = np.diag([1.0, 1.0, 0.0])
    sup.on_homography(H, 0)
    assert sup.on_homography(bad, S // 2).command is None
    assert sup.on_tick(S) == (ZERO, True)  # 1 s after the last valid H, though 0.5 s after the bad one
    assert sup.last_cmd == ZERO


def test_counts_and_drop_reasons_group_by_kind():
    sup = make()
    sup.on_homography(H, 0)
    sup.on_homography(np.diag([1.0, 1.0, 1e-6]), 1)  # condition 1e6
    sup.on_homography(np.diag([1.0, 1.0, 1e-5]), 2)  # condition 1e5: same kind, other figures
    sup.on_tick(S)
    sup.on_tick(2 * S)  # still the same timeout
    sup.on_homography(H, 3 * S)
    sup.on_tick(4 * S)
    assert sup.counts == {'received': 4, 'accepted': 2, 'dropped': 2, 'timeouts': 2}
    assert sup.drop_reasons == {'homography is singular or ill-conditioned': 2}


def test_configure_restarts_the_goal_streak_and_takes_new_settings():
    sup = make()  # goal_consecutive = 3
    sup.on_homography(np.eye(3), 0)
    sup.on_homography(np.eye(3), 1)
    sup.configure(ControllerSettings.from_parameters({**PARAMS, 'goal_consecutive': 2}))
    outs = [sup.on_homography(np.eye(3), 2 + k) for k in range(2)]
    assert [o.goal_reached for o in outs] == [False, True]


def test_alpha_mode_parameter_reaches_the_law():
    h = euclidean_homography(SC.goal, (1.0, 1.5, 0.3), SC.plane)
    sup = make(alpha_mode='estimated', vx_max=5.0)
    assert sup.on_homography(h, 0).command == direct_command(h, sup.settings.law)
    assert sup.on_homography(h, 0).command != direct_command(h, make(vx_max=5.0).settings.law)


def test_n_source_estimate_drives_with_the_guess_until_the_estimate_is_trustworthy():
    guess = [-1.0, 0.0, 0.3]
    sup = CommandSupervisor(ControllerSettings.from_parameters(
        dict(PARAMS, n_source='estimate', n=guess, d=1.0)))
    n_true, d_true = SC.goal_normal()
    trusted_at = None
    for k, s in enumerate(np.linspace(0.0, 0.8, 60)):
        pose = (-4.0 + 6.0 * s, -4.0 + 6.0 * s - 2.0 * math.sin(math.pi * s), 0.6)
        h = euclidean_homography(SC.goal, pose, SC.plane)
        up = sup.on_homography(h, k * S // 20, odom=pose)
        law = sup.law_config()
        if up.estimate.trustworthy:
            trusted_at = k if trusted_at is None else trusted_at
            np.testing.assert_allclose(law.n, n_true, atol=1e-6)
        else:
            assert law.n == tuple(guess) and law.d == 1.0
        assert up.command == direct_command(h, law)
    assert trusted_at is not None and trusted_at < 30
    assert sup.law_config().d == pytest.approx(d_true, rel=1e-6)
    # Another parameter change keeps the estimate; n_source parameter drops it.
    sup.configure(ControllerSettings.from_parameters(dict(PARAMS, n_source='estimate', n=guess, c1=-0.3)))
    assert sup.estimator.estimate.trustworthy
    sup.configure(ControllerSettings.from_parameters(dict(PARAMS, n=guess)))
    assert sup.estimator is None and sup.law_config().n == tuple(guess)
