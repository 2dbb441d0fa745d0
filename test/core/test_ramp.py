"""Per-axis acceleration limits: one step, and the least time a change needs."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dhc_ros.core.ramp import AccelLimits, min_transition_time, ramp_axis, ramp_toward


@pytest.mark.parametrize('prev, want, expect', [
    (0.0, 0.5, 0.1),  # from rest: accel (1 m/s^2 for 0.1 s)
    (0.3, 0.5, 0.4),  # speeding up
    (0.5, 0.0, 0.3),  # slowing down: decel (2 m/s^2)
    (-0.5, 0.0, -0.3),  # the same backwards
    (0.35, 0.3, 0.3),  # reaches the target within the step
    (0.1, -0.5, -0.05),  # reversal: 0.05 s to stop at 2 m/s^2, then 0.05 s at 1 m/s^2
    (0.5, -0.5, 0.3),  # reversal that cannot reach zero in the step
    (0.0, 0.0, 0.0),
])
def test_one_step_follows_navs_accel_decel_convention(prev, want, expect):
    assert ramp_axis(prev, want, 1.0, 2.0, 0.1) == pytest.approx(expect, abs=1e-12)


def test_no_time_no_change_and_exact_zero_at_the_end_of_a_ramp():
    assert ramp_axis(0.4, 0.0, 1.0, 1.0, 0.0) == 0.4
    assert ramp_axis(0.4, 0.0, 1.0, 1.0, -1.0) == 0.4
    v, n = 0.5, 0
    while v != 0.0:
        v = ramp_axis(v, 0.0, 1.0, 1.0, 0.05)
        n += 1
    assert v == 0.0 and n == 10  # exactly zero, not a rounding residue, after 0.5 / 0.05 steps


def test_each_axis_has_its_own_limits():
    lim = AccelLimits((1.0, 2.0, 3.0), (4.0, 5.0, 6.0))
    assert ramp_toward((0.0, 0.0, 1.0), (1.0, -1.0, 0.0), lim, 0.1) == pytest.approx((0.1, -0.2, 0.4))


@pytest.mark.parametrize('accel, decel, word', [((1.0, 1.0), (1.0, 1.0, 1.0), 'max_accel'),
                                               ((1.0, 1.0, 1.0), (1.0, 0.0, 1.0), 'max_decel'),
                                               ((1.0, math.inf, 1.0), (1.0, 1.0, 1.0), 'max_accel')])
def test_bad_limits_name_the_parameter(accel, decel, word):
    with pytest.raises(ValueError, match=word):
        AccelLimits(accel, decel)


speeds = st.floats(-2.0, 2.0)
limits = st.floats(0.01, 100.0)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(prev=speeds, want=speeds, accel=limits, decel=limits, dt=st.floats(0.0, 0.5))
def test_a_step_needs_no_more_than_its_time_and_goes_as_far_as_it_can(prev, want, accel, decel, dt):
    new = ramp_axis(prev, want, accel, decel, dt)
    assert math.isfinite(new)
    assert min_transition_time(prev, new, accel, decel) <= dt * (1 + 1e-9) + 1e-12
    # It moves toward want and never past it ...
    assert min(prev, want) - 1e-12 <= new <= max(prev, want) + 1e-12
    # ... and if it stopped short, it used the whole step.
    if abs(new - want) > 1e-12:
        assert min_transition_time(prev, new, accel, decel) == pytest.approx(dt, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize('prev, want, dt, expect', [
    (1.0, -0.5, 0.5, 0.0),  # reversal from 1 m/s: 0.5 s at 2 m/s^2 just reaches zero
    (-0.5, 1.0, 0.5, 0.25),  # reversal: 0.25 s to stop, then 0.25 s at 1 m/s^2
    (0.5, -0.3, 0.1, 0.3),  # reversal still short of zero: not the target's mirror image
    (1.0, 0.5, 0.5, 0.5),  # slowing on the same side
])
def test_reversals_from_and_to_one_go_through_zero_within_the_limits(prev, want, dt, expect):
    assert ramp_axis(prev, want, 1.0, 2.0, dt) == pytest.approx(expect, abs=1e-12)
    assert min_transition_time(prev, ramp_axis(prev, want, 1.0, 2.0, dt), 1.0, 2.0) <= dt + 1e-12


@pytest.mark.parametrize('prev, new, expect', [
    (1.0, -0.5, 1.0),  # 0.5 s to stop at 2 m/s^2, 0.5 s to reach 0.5 at 1 m/s^2
    (-0.5, 1.0, 1.25),  # 0.25 s + 1 s
    (0.0, -1.0, 1.0),  # from rest: accel
    (1.0, 0.0, 0.5),  # to rest: decel
    (-1.0, -0.25, 0.375),
    (0.25, 0.25, 0.0),
])
def test_min_transition_time_reverses_through_zero(prev, new, expect):
    assert min_transition_time(prev, new, 1.0, 2.0) == pytest.approx(expect, abs=1e-12)


def test_only_a_rounding_residue_is_snapped_to_the_target():
    # Slow limits (1 mm/s^2): a step of 1 s moves by 1e-3; the target 5e-7 further is not reached.
    assert ramp_axis(0.0, 1e-3 + 5e-7, 1e-3, 1e-3, 1.0) == pytest.approx(1e-3, abs=1e-15)
    assert ramp_axis(0.0, 1e-3 + 5e-7, 1e-3, 1e-3, 1.0) != 1e-3 + 5e-7
    # Fast limits (100 m/s^2, 1 ms): a residue of a few 1e-11 is far below 1e-9 x 0.1 m/s.
    assert ramp_axis(0.1 + 3e-11, 0.0, 100.0, 100.0, 0.001) == 0.0


def test_a_twist_has_three_axes_and_other_lengths_are_refused():
    lim = AccelLimits((1.0, 1.0, 1.0), (1.0, 1.0, 1.0))
    with pytest.raises(ValueError):
        ramp_toward((0.0, 0.0), (1.0, 1.0, 1.0), lim, 0.1)
    with pytest.raises(ValueError):
        ramp_toward((0.0, 0.0, 0.0, 0.0), (1.0, 1.0, 1.0), lim, 0.1)
