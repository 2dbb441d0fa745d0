import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dhc_ros.behavior.supervisor import CommandSupervisor, Update
from dhc_ros.core.control import ZERO, direct_command
from dhc_ros.core.homography import euclidean_homography
from dhc_ros.core.ramp import min_transition_time
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.params.controller_params import TABLE, ControllerSettings

SC = paper_scenario()
H = euclidean_homography(SC.goal, (0.0, 1.0, 0.2), SC.plane)
PARAMS = dict(TABLE.defaults(), c1=-0.5, c2=-0.5, n=[-math.sqrt(0.5), 0.0, math.sqrt(0.5)], d=math.sqrt(18.0),
              alpha_mode='zero', policy='auto', vx_max=0.5, vy_max=0.5, wz_max=0.5, keep_direction=False,
              min_denominator=0.05, goal_tolerance=0.005, goal_consecutive=3, stop_at_goal=True,
              timeout=0.5, rate=20.0, input_max_condition=1e4, input_max_planar_residual=0.2)
S = 1_000_000_000


def tick(sup, t_ns):
    """A watchdog tick as (command, newly timed out), or None when it publishes nothing."""
    up = sup.on_tick(t_ns)
    return None if up.command is None else (up.command, up.timed_out)


def test_watchdog_on_an_explicit_clock():
    sup = CommandSupervisor(ControllerSettings.from_parameters(PARAMS))
    assert tick(sup, 0) == (ZERO, False)  # nothing valid yet: zero from the start
    up = sup.on_homography(H, 1 * S)
    assert up.resumed and not up.goal_reached and up.command != ZERO and up.dropped is None
    assert tick(sup, int(1.4 * S)) is None  # fresh
    assert tick(sup, int(1.6 * S)) == (ZERO, True)  # stale: newly timed out
    assert tick(sup, int(1.7 * S)) == (ZERO, False)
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
    assert tick(sup, 3 * S + S // 2) is None
    assert tick(sup, 3 * S + S // 2 + 1) == (ZERO, True)
    assert sup.timed_out and sup.counts['timeouts'] == 1


@pytest.mark.parametrize('timeout', [2.0, 0.3, 0.1, 0.7])
def test_watchdog_boundary_follows_the_timeout_parameter(timeout):
    # 0.3 and 0.7 s are not exact in binary: the boundary must still be the nanosecond.
    sup = make(timeout=timeout)
    t0 = 3 * S
    sup.on_homography(H, t0)
    assert tick(sup, t0 + round(timeout * S)) is None
    assert tick(sup, t0 + round(timeout * S) + 1) == (ZERO, True)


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
    assert tick(sup, 1 * S) == (ZERO, True)
    outs = [sup.on_homography(np.eye(3), 2 * S + k * S // 10) for k in range(3)]
    assert [o.goal_reached for o in outs] == [False, False, True]
    assert [o.command == ZERO for o in outs] == [False, False, True]


def test_resumed_only_on_the_first_valid_h_after_a_timeout():
    sup = make()
    bad = np.diag([1.0, 1.0, 0.0])
    flags = [sup.on_homography(H, 0).resumed, sup.on_homography(H, S // 10).resumed]
    tick(sup, 1 * S)
    assert sup.on_homography(bad, 2 * S).resumed is False  # a dropped H does not resume
    flags += [sup.on_homography(H, 2 * S).resumed, sup.on_homography(H, 2 * S + 1).resumed]
    assert flags == [True, False, True, False]


def test_a_dropped_h_does_not_feed_the_watchdog():
    sup = make()
    bad = np.diag([1.0, 1.0, 0.0])
    sup.on_homography(H, 0)
    assert sup.on_homography(bad, S // 2).command is None
    assert tick(sup, S) == (ZERO, True)  # 1 s after the last valid H, though 0.5 s after the bad one
    assert sup.last_cmd == ZERO


def test_counts_and_drop_reasons_group_by_kind():
    sup = make()
    sup.on_homography(H, 0)
    sup.on_homography(np.diag([1.0, 1.0, 1e-6]), 1)  # condition 1e6
    sup.on_homography(np.diag([1.0, 1.0, 1e-5]), 2)  # condition 1e5: same kind, other figures
    tick(sup, S)
    tick(sup, 2 * S)  # still the same timeout
    sup.on_homography(H, 3 * S)
    tick(sup, 4 * S)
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


def test_camera_mount_maps_the_law_to_the_base_before_saturation():
    from dhc_ros.core.camera_mount import CameraMount
    from dhc_ros.core.control import mounted_command

    mount = [0.4, -0.1, 0.3, 0.0, 0.17, 0.25]
    sup = CommandSupervisor(ControllerSettings.from_parameters(dict(PARAMS, camera_mount=mount)))
    cmd = sup.on_homography(H, 0).command
    law = sup.settings.law
    assert cmd == mounted_command(H, law, CameraMount.from_sequence(mount))
    assert cmd != direct_command(H, law)
    # The identity mount (the default) is today's command, bit for bit.
    plain = CommandSupervisor(ControllerSettings.from_parameters(PARAMS))
    assert plain.on_homography(H, 0).command == direct_command(H, law)
# -- acceleration limits, zero hold, enable, e-stop ---------------------------------------------

MS = 1_000_000
PERIOD = 50 * MS  # rate 20 Hz
H_FAR = euclidean_homography(SC.goal, (4.0, 0.0, 0.8), SC.plane)  # the law saturates: 0.5 on each axis


def limited(**overrides):
    """A supervisor with finite limits: 1 m/s^2 and 2 rad/s^2 up, 2 m/s^2 and 4 rad/s^2 down."""
    return make(max_accel=[1.0, 1.0, 2.0], max_decel=[2.0, 2.0, 4.0], **overrides)


def twist(cmd):
    return np.array([cmd.vx, cmd.vy, cmd.wz])


def test_the_far_homography_saturates_every_axis():
    law = direct_command(H_FAR, make().settings.law)
    assert law.saturated and np.allclose(np.abs(twist(law)), 0.5)


def test_the_default_limits_keep_the_law_unlimited():
    sup = make()
    tick(sup, 0)
    # 1e6 m/s^2: a microsecond after a zero, the law's command (a callback takes longer).
    up = sup.on_homography(H_FAR, 1000)
    assert up.command == direct_command(H_FAR, sup.settings.law)


def test_ramp_up_from_rest_steps_by_accel_times_the_elapsed_time():
    sup = limited()
    law = twist(direct_command(H_FAR, sup.settings.law))
    assert tick(sup, 0) == (ZERO, False)
    v1 = twist(sup.on_homography(H_FAR, 30 * MS).command)
    np.testing.assert_allclose(np.abs(v1), [0.03, 0.03, 0.06], atol=1e-12)
    assert np.all(np.sign(v1) == np.sign(law)) and sup.state == 'ramping'
    v2 = twist(sup.on_homography(H_FAR, 63 * MS).command)
    np.testing.assert_allclose(np.abs(v2 - v1), [0.033, 0.033, 0.066], atol=1e-12)


def test_ticks_carry_a_ramp_on_when_homographies_are_slow_then_fall_quiet():
    sup = limited()
    law = twist(direct_command(H_FAR, sup.settings.law))
    sup.on_homography(H_FAR, 0)  # one H; the next ones would come 0.4 s later
    out = [tick(sup, k * PERIOD) for k in range(1, 9)]
    speeds = [np.abs(twist(c)) for c, _ in out[:4]]
    # Rate 20 Hz: 0.05 m/s and 0.1 rad/s per tick; yaw reaches 0.5 rad/s at the 5th command.
    np.testing.assert_allclose([s[0] for s in speeds], [0.1, 0.15, 0.2, 0.25], atol=1e-12)
    assert np.allclose(twist(out[3][0])[2], law[2])
    assert sup.state == 'ramping'
    sup.on_homography(H_FAR, 9 * PERIOD)
    for k in range(10, 19):
        tick(sup, k * PERIOD)
    assert sup.state == 'controlling' and np.allclose(twist(sup.last_cmd), law)
    assert tick(sup, 19 * PERIOD) is None  # at the law's command, input fresh: the ticks publish nothing


def test_a_timeout_ramps_down_within_decel_instead_of_jumping_to_zero():
    # nav2 issue 3481: the first command after a timeout jumped to zero. The base has held
    # 0.5 m/s for the whole timeout, so the ramp starts from there, one period's worth a tick.
    sup = limited()
    t = 0
    for _ in range(40):  # 2 s at 20 Hz: at the law's (saturated) command
        sup.on_homography(H_FAR, t)
        t += PERIOD
    assert sup.state == 'controlling'
    last_h = t - PERIOD
    ticks = []
    t = last_h + 10 * MS
    while t < last_h + 2 * S:
        up = sup.on_tick(t)
        if up.command is not None and t > last_h + sup.settings.timeout * S:
            ticks.append((t, up))
        t += PERIOD
    assert ticks[0][1].timed_out and ticks[0][1].state == 'timed_out'
    vx = [abs(u.command.vx) for _, u in ticks]
    # 2 m/s^2 x 0.05 s = 0.1 m/s a tick: 0.4, 0.3, 0.2, 0.1, 0.0, then zeros.
    np.testing.assert_allclose(vx[:6], [0.4, 0.3, 0.2, 0.1, 0.0, 0.0], atol=1e-12)
    wz = [abs(u.command.wz) for _, u in ticks]
    np.testing.assert_allclose(wz[:4], [0.3, 0.1, 0.0, 0.0], atol=1e-12)


def test_zero_is_held_for_zero_hold_then_nothing():
    sup = make(zero_hold=0.3)
    sup.on_homography(H_FAR, 0)
    outs = {k: sup.on_tick(k * PERIOD) for k in range(11, 30)}  # stale from 0.55 s
    published = [k for k, u in outs.items() if u.command is not None]
    # Zero from 0.55 s (the first stale tick) through 0.85 s, then silence.
    assert published == [11, 12, 13, 14, 15, 16, 17]
    assert all(outs[k].command == ZERO for k in published)
    assert [k for k, u in outs.items() if u.silenced] == [18]
    assert sup.silent and sup.output == 'silent'
    # Servoing again ends the silence.
    assert sup.on_homography(H_FAR, 30 * PERIOD).command is not None and not sup.silent


@pytest.mark.parametrize('hold, n', [(-1.0, 30), (0.0, 1)])
def test_negative_zero_hold_publishes_zero_for_ever_and_zero_only_the_last_ramp_step(hold, n):
    sup = make(zero_hold=hold)
    sup.on_homography(H_FAR, 0)
    outs = [tick(sup, k * PERIOD) for k in range(11, 41)]
    assert sum(o is not None for o in outs) == n
    assert all(o[0] == ZERO for o in outs if o is not None)


def test_at_the_goal_zeros_for_zero_hold_then_goal_reached_alone():
    # goal_reached keeps coming with every valid H after cmd_vel falls silent: the demo's
    # monitor, and any user waiting on it, still sees the goal held.
    sup = make(zero_hold=0.2)
    outs = [sup.on_homography(np.eye(3), k * 33 * MS) for k in range(20)]
    assert [o.goal_reached for o in outs[:3]] == [False, False, True]
    cmds = [o.command for o in outs]
    assert all(c == ZERO for c in cmds[2:9])  # 2 x 33 ms .. 8 x 33 ms: within 0.2 s of the first
    assert all(c is None for c in cmds[9:]) and [o.silenced for o in outs].index(True) == 9
    assert all(o.goal_reached for o in outs[2:]) and sup.state == 'goal_reached'
    # While the goal holds and homographies come, the ticks publish nothing either.
    assert tick(sup, 20 * 33 * MS) is None


def test_disable_ramps_down_holds_then_silent_and_enable_resumes_with_a_ramp():
    sup = limited(zero_hold=0.1)
    t = 0
    for _ in range(40):
        sup.on_homography(H_FAR, t)
        t += PERIOD
    assert sup.set_enabled(False) == (True, 'disabled: ramping to zero within max_decel, zero for '
                                            'zero_hold, then silent')
    assert sup.state == 'disabled'
    # Homographies keep coming: they publish goal_reached only; the ticks ramp and hold.
    up = sup.on_homography(H_FAR, t)
    assert up.command is None and up.goal_reached is False
    speeds = []
    for k in range(1, 12):
        up = sup.on_tick(t + k * PERIOD)
        speeds.append(None if up.command is None else abs(up.command.vx))
    assert speeds[:5] == pytest.approx([0.4, 0.3, 0.2, 0.1, 0.0], abs=1e-12)
    assert speeds[5:7] == [0.0, 0.0] and speeds[7:] == [None] * 4  # 0.1 s of zeros, then nothing
    level, state, message = sup.status()
    assert (level, state) == ('ok', 'disabled') and 'enable(true)' in message and 'silent' in message
    assert sup.set_enabled(True) == (True, 'enabled: servoing on valid homographies')
    t2 = t + 12 * PERIOD
    first = sup.on_homography(H_FAR, t2).command
    np.testing.assert_allclose(np.abs(twist(first)), [0.05, 0.05, 0.1], atol=1e-12)  # one period's worth


def test_start_enabled_false_waits_for_enable():
    sup = make(start_enabled=False)
    assert sup.state == 'disabled'
    assert sup.on_homography(H_FAR, 0).command is None
    assert tick(sup, PERIOD) == (ZERO, False)
    sup.set_enabled(True)
    assert sup.on_homography(H_FAR, 2 * PERIOD).command == direct_command(H_FAR, sup.settings.law)


def test_estop_zero_at_once_then_enable_refused_until_it_clears_and_asked_again():
    sup = limited()
    t = 0
    for _ in range(40):
        sup.on_homography(H_FAR, t)
        t += PERIOD
    assert abs(sup.last_cmd.vx) == 0.5
    up = sup.on_estop(True, t)
    assert up.command == ZERO and sup.state == 'estop'  # no ramp: the one exception to max_decel
    assert sup.status()[0] == 'warn'
    assert sup.on_estop(True, t + 1).command is None  # a repeated true: nothing new
    ok, why = sup.set_enabled(True)
    assert not ok and 'e-stop is active' in why
    assert sup.on_homography(H_FAR, t + 2).command is None
    assert tick(sup, t + PERIOD) == (ZERO, False)  # the zero hold runs from the e-stop
    sup.on_estop(False, t + 2 * PERIOD)
    assert sup.state == 'disabled' and 'e-stop' in sup.status()[2]
    assert sup.on_homography(H_FAR, t + 3 * PERIOD).command is None  # clearing does not restart
    assert sup.set_enabled(True)[0]
    assert sup.on_homography(H_FAR, t + 4 * PERIOD).command != ZERO


def test_estop_while_silent_still_publishes_its_zero():
    sup = make(zero_hold=0.0)
    for k in range(3):
        tick(sup, k * PERIOD)
    assert sup.silent
    assert sup.on_estop(True, 3 * PERIOD).command == ZERO and not sup.silent


def test_status_says_why_the_base_is_still():
    sup = limited(goal_consecutive=1)
    assert sup.status()[:2] == ('warn', 'timed_out')
    sup.on_homography(H_FAR, 0)
    assert sup.status()[:2] == ('ok', 'ramping')
    sup.on_homography(np.eye(3), 1)
    assert sup.status()[1:] == ('goal_reached', 'goal reached; ramping down within max_decel')
    sup.set_enabled(False)
    assert sup.status()[1] == 'disabled'
    sup.on_estop(True, 2)
    assert sup.status()[1:] == ('estop', 'e-stop active: zero at once; call enable(true) after it clears; '
                                'publishing zero (zero_hold)')
    assert make().status()[2] == 'waiting for valid homography; publishing zero (zero_hold)'


def test_limits_apply_to_a_reversal_through_zero():
    # vy from +0.5 to -0.5 with decel 2, accel 1 (m/s^2), 50 ms a tick: 0.4 .. 0.0 then -0.05 ..
    sup = limited(vx_max=0.001, wz_max=0.001)
    left = euclidean_homography(SC.goal, (2.0, 0.0, 0.0), SC.plane)
    right = euclidean_homography(SC.goal, (2.0, 4.0, 0.0), SC.plane)
    law_l, law_r = (direct_command(h, sup.settings.law).vy for h in (left, right))
    assert law_l == 0.5 and law_r == -0.5
    t = 0
    for _ in range(20):
        sup.on_homography(left, t)
        t += PERIOD
    vy = [sup.on_homography(right, t + k * PERIOD).command.vy for k in range(10)]
    np.testing.assert_allclose(vy, [0.4, 0.3, 0.2, 0.1, 0.0, -0.05, -0.1, -0.15, -0.2, -0.25], atol=1e-12)


def test_stopping_distance_after_a_timeout_is_within_the_documented_bound():
    """docs/controller.md: d <= v (timeout + 1 / rate) + v^2 / (2 max_decel), tight to v / rate."""
    for v_max, decel, rate, timeout in ((0.5, 1.0, 20.0, 0.5), (0.5, 0.3, 10.0, 0.3), (0.2, 2.5, 50.0, 1.0)):
        sup = make(vx_max=v_max, max_decel=[decel, decel, decel], rate=rate, timeout=timeout,
                   zero_hold=-1.0)
        period = round(S / rate)
        t, events = 0, []
        for _ in range(10):
            events.append((t, sup.on_homography(H_FAR, t).command))
            t += period
        t_last = t - period
        while t < t_last + int((timeout + 2 * v_max / decel + 1.0) * S):
            up = sup.on_tick(t)
            if up.command is not None:
                events.append((t, up.command))
            t += period
        # The base holds each command until the next one.
        d = sum(abs(c.vx) * (t1 - t0) / S for (t0, c), (t1, _) in zip(events, events[1:], strict=False)
                if t0 >= t_last)
        bound = v_max * (timeout + 1 / rate) + v_max ** 2 / (2 * decel)
        assert bound - v_max / rate <= d <= bound + 1e-9, (v_max, decel, rate, timeout, d, bound)
        assert events[-1][1].vx == 0.0


def _random_h(pose):
    return euclidean_homography(SC.goal, pose, SC.plane)


BAD_H = [np.full((3, 3), math.nan), np.zeros((3, 3)), np.diag([1.0, 1.0, 1e-9])]


def run_events(sup, events, rate):
    """Drive a supervisor as the node does: ticks at `rate` between the events.

    Returns [(t_ns, command, is_estop_zero, state)] of everything published, in order.
    """
    period = round(S / rate)
    out, t, next_tick = [], 0, 0
    for gap_ms, kind, arg in events:
        t_event = t + int(gap_ms * MS)
        while next_tick <= t_event:
            up = sup.on_tick(next_tick)
            if up.command is not None:
                out.append((next_tick, up.command, False, up.state))
            next_tick += period
        t = t_event
        if kind == 'h':
            up = sup.on_homography(_random_h(arg), t)
        elif kind == 'bad':
            up = sup.on_homography(BAD_H[arg], t)
        elif kind == 'enable':
            sup.set_enabled(arg)
            continue
        else:  # estop
            up = sup.on_estop(arg, t)
            if up.command is not None:
                out.append((t, up.command, True, up.state))
            continue
        if up.command is not None:
            out.append((t, up.command, False, up.state))
    return out


poses = st.tuples(st.floats(-1.0, 4.0), st.floats(-1.0, 4.0), st.floats(-0.9, 0.9))
event = st.one_of(
    st.tuples(st.floats(0.0, 60.0), st.just('h'), poses),  # homographies, gaps up to 60 ms
    st.tuples(st.floats(0.0, 60.0), st.just('h'), st.just((2.0, 2.0, 0.0))),  # the goal itself
    st.tuples(st.floats(0.0, 40.0), st.just('bad'), st.integers(0, 2)),  # dropouts
    st.tuples(st.floats(300.0, 2000.0), st.just('h'), poses),  # a gap beyond the timeout first
    st.tuples(st.floats(0.0, 100.0), st.just('enable'), st.booleans()),
    st.tuples(st.floats(0.0, 100.0), st.just('estop'), st.booleans()),
)
limit = st.floats(0.05, 20.0)


@settings(max_examples=150, deadline=None, derandomize=True)
@given(events=st.lists(event, min_size=1, max_size=80), accel=st.tuples(limit, limit, limit),
       decel=st.tuples(limit, limit, limit), rate=st.sampled_from([5.0, 20.0, 33.0, 100.0]),
       timeout=st.sampled_from([0.1, 0.3, 0.5]), zero_hold=st.sampled_from([-1.0, 0.0, 0.2, 1.0]),
       stop_at_goal=st.booleans())
def test_no_two_consecutive_commands_differ_by_more_than_the_limits_allow(
        events, accel, decel, rate, timeout, zero_hold, stop_at_goal):
    sup = make(max_accel=list(accel), max_decel=list(decel), rate=rate, timeout=timeout,
               zero_hold=zero_hold, stop_at_goal=stop_at_goal, goal_consecutive=2)
    out = run_events(sup, events, rate)
    prev_t, prev = None, (0.0, 0.0, 0.0)  # the base is at rest before the first command
    for t, cmd, estop_zero, state in out:
        v = (cmd.vx, cmd.vy, cmd.wz)
        assert all(math.isfinite(x) for x in v)
        if state == 'estop':
            assert v == (0.0, 0.0, 0.0)
        elif state in ('disabled', 'timed_out') or (state == 'goal_reached' and stop_at_goal):
            # Stopped: only ever slowing down, toward zero.
            assert all(abs(x) <= abs(p) and x * p >= 0.0 for x, p in zip(v, prev, strict=True))
        if estop_zero:
            assert v == (0.0, 0.0, 0.0)  # the one exception: zero at once
        else:
            dt = math.inf if prev_t is None else (t - prev_t) / S
            for axis in range(3):
                need = min_transition_time(prev[axis], v[axis], accel[axis], decel[axis])
                assert need <= dt * (1 + 1e-9) + 1e-12, (axis, prev, v, dt, need)
        prev_t, prev = t, v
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


# -- odometry for the normal estimate (controller_node and dhc bag process call on_odometry) --------

def _approach(steps=90):
    """Poses along a curved approach to the goal (the estimate needs the view to change)."""
    start, goal = np.array([-2.0, -3.0, 0.4]), np.array(SC.goal, dtype=float)
    s = np.linspace(0.0, 0.85, steps)
    side = np.array([-(goal - start)[1], (goal - start)[0], 0.0]) / np.linalg.norm((goal - start)[:2])
    return [start + (goal - start) * si + side * 1.5 * math.sin(math.pi * si) for si in s]


@pytest.mark.parametrize('fresh', [True, False])
def test_odometry_reaches_the_estimate_only_while_fresh(fresh):
    n_true = [-math.sqrt(0.5), 0.0, math.sqrt(0.5)]
    sup = make(n_source='estimate', use_odom=True, n=[0.6 * n_true[0], 0.0, 1.4 * n_true[2]], d=1.0)
    dt = S // 30
    for k, pose in enumerate(_approach()):
        t = (k + 1) * dt
        # Stale: one odometry message at the start, older than `timeout` from then on.
        if fresh or k == 0:
            sup.on_odometry(tuple(pose), t)
        sup.on_homography(euclidean_homography(SC.goal, tuple(pose), SC.plane), t)
    est = sup.estimator.estimate
    assert est.trustworthy
    if fresh:
        assert est.d_trustworthy and est.d == pytest.approx(math.sqrt(18.0), rel=0.02)
        assert sup.law_config().d == pytest.approx(math.sqrt(18.0), rel=0.02)
    else:
        assert not est.d_trustworthy and sup.law_config().d == 1.0


def test_odometry_older_than_the_timeout_is_not_given_to_the_estimate(monkeypatch):
    sup = make(n_source='estimate', use_odom=True)
    seen = []
    original = sup.estimator.update

    def update(h, t, odom=None):
        seen.append(odom)
        return original(h, t, odom)

    monkeypatch.setattr(sup.estimator, 'update', update)
    sup.on_odometry((1.0, 2.0, 0.1), 0)
    sup.on_homography(H, 500_000_000)  # exactly `timeout` old: still fresh
    sup.on_homography(H, 500_000_001)
    assert seen == [(1.0, 2.0, 0.1), None]


# -- lifecycle: inactive, the deactivation's ramp, activate, the e-stop latch ----------------------

def moving(sup, t=0, n=40):
    """Servo on H_FAR for n periods from t (saturated: 0.5 on each axis); returns the next time."""
    for _ in range(n):
        sup.on_homography(H_FAR, t)
        t += PERIOD
    return t


@pytest.mark.parametrize('zero_hold, zeros', [(0.3, 7), (-1.0, 21), (5.0, 21), (0.0, 1)])
def test_ramp_down_is_the_watchdog_ramp_then_at_most_one_second_of_zeros(zero_hold, zeros):
    sup = limited(zero_hold=zero_hold)
    t = moving(sup)
    assert abs(sup.last_cmd.vx) == 0.5
    bound = sup.ramp_down_bound()
    assert bound == pytest.approx(0.25 + min(zero_hold if zero_hold >= 0 else 1.0, 1.0) + 0.1)
    out = list(sup.ramp_down(t))
    times = [tt for tt, _ in out]
    v = np.array([twist(c) for _, c in out])
    assert times == [t + k * PERIOD for k in range(len(out))]  # one period apart, from now
    speeds = np.abs(v)
    # x and y: 0.5 m/s at 2 m/s^2 and 20 Hz, 0.1 a period; yaw 0.5 rad/s at 4 rad/s^2, 0.2.
    np.testing.assert_allclose(speeds[:5, 0], [0.4, 0.3, 0.2, 0.1, 0.0], atol=1e-12)
    np.testing.assert_allclose(speeds[:3, 2], [0.3, 0.1, 0.0], atol=1e-12)
    first_zero = 4
    assert np.all(v[first_zero:] == 0.0) and len(out) - first_zero == zeros
    assert (times[-1] - t) * 1e-9 <= bound
    assert sup.silent and sup.state == 'inactive' and sup.output == 'silent'
    assert list(sup.ramp_down(times[-1] + PERIOD)) == []  # already silent: nothing more


def test_inactive_ignores_inputs_refuses_enable_and_activate_starts_as_at_start():
    sup = limited()
    t = moving(sup)
    ramp = sup.ramp_down(t)
    assert not sup.active and sup.state == 'inactive'  # at once, before the first command
    list(ramp)
    before = dict(sup.counts)
    assert sup.on_homography(H_FAR, t + S).command is None and sup.counts == before
    assert sup.on_invalid('bad').dropped is None and sup.counts == before
    assert sup.on_tick(t + S).command is None
    sup.on_odometry((1.0, 0.0, 0.0), t + S)
    for on in (True, False):
        ok, why = sup.set_enabled(on)
        assert not ok and 'inactive (lifecycle)' in why and 'activate' in why
    assert sup.status()[:2] == ('ok', 'inactive')
    sup.activate()
    assert sup.active and sup.state == 'timed_out' and sup.enabled and sup.last_cmd == ZERO
    assert tick(sup, t + 2 * S) == (ZERO, False)  # zero for zero_hold, as at start
    first = sup.on_homography(H_FAR, t + 2 * S + PERIOD).command
    np.testing.assert_allclose(np.abs(twist(first)), [0.05, 0.05, 0.1], atol=1e-12)  # ramps up from zero


def test_activate_is_disabled_unless_start_enabled():
    sup = make(start_enabled=False)
    assert sup.set_enabled(True)[0]
    list(sup.ramp_down(0))
    sup.activate()
    assert sup.state == 'disabled'  # enable(true) before deactivate does not carry over


def test_an_estop_during_the_ramp_down_is_zero_at_once():
    sup = make(max_accel=[1.0, 1.0, 2.0], max_decel=[0.5, 0.5, 1.0], zero_hold=0.2)
    t = moving(sup, n=80)
    ramp = sup.ramp_down(t)
    first = [next(ramp) for _ in range(3)]
    assert abs(first[-1][1].vx) == pytest.approx(0.5 - 3 * 0.025)
    assert sup.on_estop(True, first[-1][0] + PERIOD // 2).command == ZERO
    rest = list(ramp)
    assert all(c == ZERO for _, c in rest) and len(rest) == 4  # the hold runs from the e-stop
    assert sup.silent and sup.state == 'estop'
    assert sup.on_estop(True, rest[-1][0] + S).command is None  # inactive and silent: nothing


def test_the_estop_latch_outlives_deactivate_activate_and_a_new_supervisor():
    sup = limited()
    t = moving(sup)
    sup.on_estop(True, t)
    list(sup.ramp_down(t + PERIOD))
    sup.on_estop(False, t + S)  # cleared while inactive
    sup.activate()
    assert sup.state == 'disabled' and 'e-stop' in sup.status()[2]  # start_enabled is not enough
    assert sup.estop_latch == (False, True)
    fresh = limited()  # configured again after a cleanup
    fresh.restore_estop_latch(sup.estop_latch)
    assert fresh.state == 'disabled' and not fresh.estop
    still = limited()
    still.restore_estop_latch((True, True))
    assert still.state == 'estop' and not still.set_enabled(True)[0]
    assert sup.set_enabled(True)[0] and sup.estop_latch == (False, False)
    clear = limited()
    clear.restore_estop_latch(sup.estop_latch)
    assert clear.state == 'timed_out' and clear.enabled


def test_a_new_supervisor_reports_its_documented_state():
    sup = make()
    assert sup.timed_out is True and sup.enabled is True and sup.estop is False and sup.silent is False
    assert sup.last_cmd == ZERO and sup.law_cmd == ZERO and math.isnan(sup.last_error)
    assert sup.counts == {'received': 0, 'accepted': 0, 'dropped': 0, 'timeouts': 0}
    assert sup.drop_reasons == {}
    assert sup.estimator is None
    off = make(start_enabled=False)
    assert off.enabled is False
    assert off.status() == ('ok', 'disabled',
                            'disabled: call enable(true) to servo; publishing zero (zero_hold)')


def test_one_axis_still_ramping_keeps_the_command_ramping():
    # x ramps slowly (0.1 m/s^2), y and yaw follow at once: the command is the law's only when all three are.
    sup = make(max_accel=[0.1, 1e6, 1e6], max_decel=[0.1, 1e6, 1e6])
    law = direct_command(H_FAR, sup.settings.law)
    first = sup.on_homography(H_FAR, 0).command
    assert first.vy == law.vy and first.wz == law.wz and first.vx != law.vx
    assert sup.state == 'ramping' and sup.output == 'ramping'
    up = sup.on_tick(PERIOD)  # the tick carries the ramp on for the one axis
    assert up.command is not None and abs(up.command.vx) > abs(first.vx)
    assert (up.command.vy, up.command.wz) == (law.vy, law.wz)


# -- what the node reads from each Update and from status(), exactly -------------------------------

def _servo(sup, h=H_FAR, t=0, n=40):
    for _ in range(n):
        sup.on_homography(h, t)
        t += PERIOD
    return t


def test_every_update_says_the_state_after_it():
    sup = make()
    assert sup.on_invalid('bad message').state == 'timed_out'
    assert sup.on_homography(np.full((3, 3), math.nan), 0).state == 'timed_out'
    assert sup.on_homography(H, 1).state == 'controlling'
    assert sup.on_tick(2).state == 'controlling'
    assert sup.on_estop(True, 3).state == 'estop'
    assert sup.on_estop(True, 4).state == 'estop'  # repeated: nothing published, the state still said
    assert sup.on_estop(False, 5).state == 'disabled'
    assert sup.counts['received'] == 3 and sup.counts['dropped'] == 2
    sup.on_invalid('again')
    assert sup.counts['received'] == 4 and sup.counts['dropped'] == 3


def test_the_status_message_of_each_state():
    sup = limited()
    t = _servo(sup, n=1)
    assert sup.status() == ('ok', 'ramping', "ramping toward the law's command within max_accel / max_decel")
    t = _servo(sup, t=t)
    assert sup.state == 'controlling' and sup.output == 'law'
    assert sup.status() == ('ok', 'controlling', 'controlling')
    sup.on_estop(True, t)
    sup.on_estop(False, t + 1)
    assert sup.status() == ('ok', 'disabled', 'disabled since the e-stop (now clear): call enable(true) to '
                                              'resume; publishing zero (zero_hold)')
    for k in range(60):
        sup.on_tick(t + k * PERIOD)
    assert sup.silent and sup.status()[2].endswith('; cmd_vel silent, free for other sources')
    inactive = CommandSupervisor(ControllerSettings.from_parameters(PARAMS), active=False)
    assert inactive.status() == ('ok', 'inactive',
                                 'inactive (lifecycle): homographies ignored until the node is activated; '
                                 'cmd_vel silent, free for other sources')


def test_enable_answers():
    sup = make()
    assert sup.set_enabled(True) == (True, 'already enabled')
    assert sup.set_enabled(False) == (True, 'disabled: ramping to zero within max_decel, zero for zero_hold, '
                                            'then silent')
    assert sup.enabled is False
    assert sup.set_enabled(False) == (True, 'already disabled')
    assert sup.set_enabled(True) == (True, 'enabled: servoing on valid homographies') and sup.enabled is True
    sup.on_estop(True, 0)
    assert sup.set_enabled(True) == (False, 'e-stop is active: clear it (estop false) before enabling')
    for start in (True, False):
        off = CommandSupervisor(ControllerSettings.from_parameters({**PARAMS, 'start_enabled': start}),
                                active=False)
        starts = 'enabled (start_enabled)' if start else 'disabled (start_enabled is false)'
        for on in (True, False):
            assert off.set_enabled(on) == (False, f'inactive (lifecycle): activate the node before '
                                                  f'enable({str(on).lower()}); activation starts {starts}')


def test_a_supervisor_made_inactive_has_nothing_to_hold():
    sup = CommandSupervisor(ControllerSettings.from_parameters(PARAMS), active=False)
    assert sup.active is False and sup.silent is True and sup.output == 'silent'
    assert sup.on_estop(True, 0).command is None  # nothing was published: no zero to send
    assert sup.on_homography(H, 1) == Update(None, state='estop')
    assert sup.on_tick(2) == Update(None, state='estop')
    sup.on_estop(False, 3)
    sup.activate()
    assert sup.silent is False and sup.active is True and sup.state == 'disabled'  # the e-stop outlives it


def test_the_lifecycle_state_after_each_transition():
    sup = limited()
    t = _servo(sup)
    steps = sup.ramp_down(t)
    assert sup.active is False
    out = list(itertools.islice(steps, 200))
    assert 0 < len(out) < 200 and out[-1][1] == ZERO  # it ends: ramp, hold, then silence
    assert [b - a for (a, _), (b, _) in zip(out, out[1:], strict=False)] == [PERIOD] * (len(out) - 1)
    sup.activate()
    assert sup.active is True and sup.silent is False
    # A latch taken over after a cleanup: disabled, and the status says it is the e-stop's doing.
    fresh = make()
    fresh.restore_estop_latch((False, True))
    assert fresh.enabled is False and fresh.status()[2].startswith('disabled since the e-stop (now clear)')


def test_the_watchdog_period_is_the_nanosecond_nearest_one_over_rate():
    sup = make(rate=3.0, zero_hold=0.0)  # 1 / 3 s = 333333333.3 ns
    sup.on_homography(H, 0)
    out = list(itertools.islice(sup.ramp_down(0), 10))
    assert [t for t, _ in out][:2] == [0, 333_333_333]


@pytest.mark.parametrize('hold', [0.7, 0.3])
def test_the_zero_hold_boundary_is_the_nanosecond(hold):
    sup = make(zero_hold=hold, timeout=0.1)
    tick(sup, 0)  # timed out from the start: zero from t = 0
    end = round(hold * S)
    assert tick(sup, end) == (ZERO, False)  # exactly zero_hold after the first zero: still held
    up = sup.on_tick(end + 1)
    assert up.command is None and up.silenced


def test_odometry_freshness_boundary_with_an_inexact_timeout():
    # timeout 0.7 s: 700000000 ns; odometry 700000001 ns old is stale.
    sup = make(n_source='estimate', use_odom=True, timeout=0.7)
    seen = []
    original = sup.estimator.update
    sup.estimator.update = lambda h, t, odom=None: (seen.append(odom), original(h, t, odom))[1]
    sup.on_odometry((1.0, 2.0, 0.1), 0)
    sup.on_homography(H, 700_000_000)
    sup.on_homography(H, 700_000_001)
    assert seen == [(1.0, 2.0, 0.1), None]


def test_the_planar_input_gate_follows_its_parameter():
    off = np.eye(3)
    off[1] = [0.1, 1.0, 0.0]  # middle row 0.1 off [0, 1, 0]
    assert make().on_homography(off, 0).dropped is None  # the default 0.2 lets it through
    strict = make(input_max_planar_residual=0.05)
    assert strict.on_homography(off, 0).dropped.startswith('homography is inconsistent with planar motion')


def test_last_error_and_the_law_command_at_the_goal():
    sup = make(goal_tolerance=0.1, goal_consecutive=1)
    sup.on_homography(H, 0)
    assert sup.last_error == pytest.approx(np.linalg.norm(H - np.eye(3)))
    assert sup.law_cmd == direct_command(H, sup.settings.law)
    sup.on_homography(H_NEAR, 1)
    assert sup.goal.reached and sup.law_cmd == ZERO  # stop_at_goal: the target is zero
    assert sup.last_error == pytest.approx(np.linalg.norm(H_NEAR - np.eye(3)))


def test_ramping_commands_carry_the_laws_solution_and_saturation():
    sup = limited()
    law = direct_command(H_FAR, sup.settings.law)
    cmd = sup.on_homography(H_FAR, 0).command
    assert cmd != law and (cmd.solution, cmd.saturated) == (law.solution, law.saturated) == ('IV', True)


def test_at_the_goal_the_ticks_carry_the_ramp_down_and_say_the_goal_is_reached():
    sup = limited(goal_tolerance=0.1, goal_consecutive=1)
    t = _servo(sup, n=40)
    assert abs(sup.last_cmd.vx) == 0.5
    assert sup.on_homography(H_NEAR, t).goal_reached  # the goal: ramp down from 0.5 m/s
    ups = [sup.on_tick(t + k * PERIOD) for k in range(1, 5)]  # homographies slower than the rate
    assert all(u.command is not None and u.goal_reached is True and not u.silenced for u in ups)
    speeds = [abs(u.command.vx) for u in ups]
    assert speeds == sorted(speeds, reverse=True) and speeds[0] < 0.5
    plain = make()
    plain.on_homography(H, 0)
    quiet = plain.on_tick(PERIOD)
    assert quiet.command is None and quiet.goal_reached is None and not quiet.silenced
    plain.set_enabled(False)
    assert plain.on_tick(2 * PERIOD).goal_reached is False


def test_an_h_at_the_time_of_the_last_zero_still_ramps_from_the_next_tick():
    sup = limited()
    assert tick(sup, 0) == (ZERO, False)
    first = sup.on_homography(H_FAR, 0).command  # no time has passed: no change yet
    assert (first.vx, first.vy, first.wz) == (0.0, 0.0, 0.0) and sup.state == 'ramping'
    up = sup.on_tick(PERIOD)
    np.testing.assert_allclose(np.abs(twist(up.command)), [0.05, 0.05, 0.1], atol=1e-12)


def test_the_estimate_reaches_the_law_as_it_changes_and_a_bad_one_keeps_the_guess():
    sup = make(n_source='estimate', n=[-1.0, 0.0, 0.3], d=1.0, estimate_max_std_deg=5.0)
    assert sup.estimator.config.max_std_deg == 5.0  # the estimator's parameters reach it
    rng = np.random.default_rng(1)
    seen = set()
    for k, s in enumerate(np.linspace(0.0, 0.8, 40)):
        pose = (-4.0 + 6.0 * s, -4.0 + 6.0 * s - 2.0 * math.sin(math.pi * s), 0.6)
        h = euclidean_homography(SC.goal, pose, SC.plane) + rng.normal(0.0, 1e-4, (3, 3))
        up = sup.on_homography(h, k * S // 20)
        assert up.estimate is sup.estimator.estimate
        if up.estimate.trustworthy:
            assert sup.law_config().n == up.estimate.n  # the latest estimate, not a cached older one
            seen.add(up.estimate.n)
    assert len(seen) > 5
    # The policy's solution unusable for the estimated n (a frontal wall has n1 = 0): the guess stays.
    frontal = make(n_source='estimate', policy='III', n=[-1.0, 0.0, 0.3])
    frontal.estimator.estimate = dataclasses.replace(frontal.estimator.estimate, n=(0.0, 0.0, 1.0),
                                                     trustworthy=True)
    assert frontal.law_config() is frontal.settings.law


def test_scale_known():
    assert not make(d=1.0).scale_known()  # up to scale
    assert make(d=4.2).scale_known()
    sup = make(n_source='estimate', d=1.0)
    assert not sup.scale_known()
    est = sup.estimator.estimate
    sup.estimator.estimate = dataclasses.replace(est, trustworthy=True, n=(0.0, 0.0, 1.0), d=3.0,
                                                 d_trustworthy=True)
    assert sup.scale_known()
    sup.estimator.estimate = dataclasses.replace(est, trustworthy=False, d=3.0, d_trustworthy=True)
    assert not sup.scale_known()
    sup.estimator.estimate = dataclasses.replace(est, trustworthy=True, n=(0.0, 0.0, 1.0), d=None,
                                                 d_trustworthy=False)
    assert not sup.scale_known()


def test_a_command_with_one_axis_moving_is_not_zero():
    # Stopping with y slow to decelerate and x, yaw at once: (0, vy, 0) keeps ramping down, no jump.
    sup = make(max_accel=[1e6, 1e6, 1e6], max_decel=[1e6, 0.5, 1e6], zero_hold=0.2)
    t = _servo(sup, n=3)
    sup.set_enabled(False)
    vy = []
    for k in range(1, 30):
        up = sup.on_tick(t + k * PERIOD)
        if up.command is not None:
            assert up.command.vx == 0.0 and up.command.wz == 0.0
            vy.append(abs(up.command.vy))
    np.testing.assert_allclose(vy[:4], [0.475, 0.45, 0.425, 0.4], atol=1e-12)  # 0.5 m/s^2 x 50 ms a tick
    assert vy[19] == 0.0 and all(a >= b for a, b in zip(vy, vy[1:], strict=False))


def test_inactive_inputs_still_say_the_state():
    sup = CommandSupervisor(ControllerSettings.from_parameters(PARAMS), active=False)
    assert sup.on_invalid('bad') == Update(None, state='inactive')
    assert sup.counts['received'] == 0


def test_the_first_command_after_an_estop_steps_by_the_time_since_the_estop_zero():
    sup = limited()
    t = _servo(sup)
    sup.on_estop(True, t)
    sup.on_estop(False, t + 1)
    sup.set_enabled(True)
    first = sup.on_homography(H_FAR, t + 10 * MS).command  # 10 ms after the e-stop's zero
    np.testing.assert_allclose(np.abs(twist(first)), [0.01, 0.01, 0.02], atol=1e-12)


# -- routes: the plane travels with each homography (docs/route.md) --------------------------
def _tag(key, final, pose):
    from dhc_ros.core.homography import plane_in_camera
    from dhc_ros.msgs.homography_msg import RouteTag

    n, d = plane_in_camera(SC.plane, pose)
    return RouteTag(key, final, tuple(float(v) for v in n), float(d))


def test_a_route_tagged_h_drives_the_law_with_its_keys_plane_not_the_parameters():
    key_pose = (0.5, 1.5, 0.1)
    tag = _tag(2, False, key_pose)
    h = euclidean_homography(key_pose, (0.0, 1.0, 0.3), SC.plane)
    sup = CommandSupervisor(ControllerSettings.from_parameters(PARAMS))
    sup.on_homography(h, 0, route=tag)
    keyed = dataclasses.replace(sup.settings.law, n=tag.n, d=tag.d)
    assert sup.law_cmd == direct_command(h, keyed)
    assert sup.law_cmd != direct_command(h, sup.settings.law)  # the parameters' n would differ
    assert sup.route == tag and sup.scale_known()
    sup.on_homography(h, S // 30)  # an untagged H: the parameters again
    assert sup.law_cmd == direct_command(h, sup.settings.law) and sup.route is None


def test_only_the_last_key_of_a_route_can_reach_the_goal():
    sup = CommandSupervisor(ControllerSettings.from_parameters(PARAMS))
    mid, last = _tag(1, False, SC.goal), _tag(2, True, SC.goal)
    for i in range(10):  # at an intermediate key: passed, never reached
        up = sup.on_homography(np.eye(3), i * S // 30, route=mid)
        assert up.goal_reached is False and sup.state != 'goal_reached'
    ups = [sup.on_homography(np.eye(3), (10 + i) * S // 30, route=last) for i in range(3)]
    # The streak starts again with the last key: goal_consecutive (3) of its own homographies.
    assert [u.goal_reached for u in ups] == [False, False, True]


def test_a_key_plane_the_law_cannot_use_drops_the_homography_naming_the_key():
    from dhc_ros.msgs.homography_msg import RouteTag

    sup = CommandSupervisor(ControllerSettings.from_parameters(dict(PARAMS, policy='I')))
    # n1 = 0: solution I divides by n1 cos(alpha) + n3 sin(alpha) = 0 (Eq. 10 with alpha_s = 0).
    tag = RouteTag(4, False, (0.0, 0.0, 1.0), 2.0)
    up = sup.on_homography(H, 0, route=tag)
    assert up.command is None and 'route key 4' in up.dropped and 'policy' in up.dropped
    assert sup.counts['dropped'] == 1 and sup.timed_out  # nothing reached the law
