"""Holonomic kinematics and saturation against closed-form results."""

import math

import numpy as np
import pytest

from dhc_ros.core.vehicle import (
    UNLIMITED_ACCEL,
    BaseDynamics,
    Limits,
    VelocityLoop,
    integrate_twist,
    saturate,
)

HEADINGS = [0.0, 0.7, -2.0, math.pi - 0.1]


def closed_form(pose, twist, t):
    """Pose after a constant body twist: the world velocity R(psi(t)) (vx, vy) integrated."""
    x0, y0, p0 = pose
    vx, vy, wz = twist
    if abs(wz) < 1e-9:
        # Straight line; the arc deviates by about v wz t^2 / 2, far below the tolerance.
        c, s = math.cos(p0), math.sin(p0)
        return np.array([x0 + (c * vx - s * vy) * t, y0 + (s * vx + c * vy) * t, p0])
    p1 = p0 + wz * t
    ds, dc = math.sin(p1) - math.sin(p0), math.cos(p1) - math.cos(p0)
    return np.array([x0 + (vx * ds + vy * dc) / wz, y0 + (-vx * dc + vy * ds) / wz, p1])


def assert_pose_close(a, b, tol=1e-9):
    assert abs(a[0] - b[0]) < tol and abs(a[1] - b[1]) < tol
    assert abs((a[2] - b[2] + math.pi) % (2 * math.pi) - math.pi) < tol


@pytest.mark.parametrize('psi', HEADINGS)
def test_straight_line_forward_and_sideways(psi):
    out = integrate_twist((1.0, -2.0, psi), (0.4, 0.0, 0.0), 2.5)
    assert_pose_close(out, (1.0 + math.cos(psi), -2.0 + math.sin(psi), psi))
    # vy is to the left: 90 degrees counter-clockwise of the heading.
    out = integrate_twist((1.0, -2.0, psi), (0.0, 0.4, 0.0), 2.5)
    assert_pose_close(out, (1.0 - math.sin(psi), -2.0 + math.cos(psi), psi))


@pytest.mark.parametrize('psi', HEADINGS)
def test_pure_rotation_keeps_position_and_wraps(psi):
    out = integrate_twist((3.0, 4.0, psi), (0.0, 0.0, -0.5), 3.0)
    assert out[0] == 3.0 and out[1] == 4.0
    assert_pose_close(out, (3.0, 4.0, psi - 1.5))
    assert -math.pi <= out[2] < math.pi


@pytest.mark.parametrize('twist', [(0.5, 0.0, 0.3), (0.2, -0.3, -0.4), (0.0, 0.5, 1.0), (0.3, 0.1, 1e-12)])
@pytest.mark.parametrize('psi', HEADINGS)
def test_combined_body_motion_matches_closed_form(twist, psi):
    pose = (0.5, 1.5, psi)
    assert_pose_close(integrate_twist(pose, twist, 2.0), closed_form(pose, twist, 2.0), 1e-9)
    # Exact integration: a hundred 20 ms steps land where one 2 s step does.
    p = np.array(pose)
    for _ in range(100):
        p = integrate_twist(p, twist, 0.02)
    assert_pose_close(p, closed_form(pose, twist, 2.0), 1e-9)


def test_a_full_circle_closes():
    # vx = 1 m/s, one turn in 4 s: radius 2/pi, back at the start.
    out = integrate_twist((0.0, 0.0, 0.3), (1.0, 0.0, 2 * math.pi / 4.0), 4.0)
    assert_pose_close(out, (0.0, 0.0, 0.3), 1e-12)
    half = integrate_twist((0.0, 0.0, 0.0), (1.0, 0.0, 2 * math.pi / 4.0), 2.0)
    assert_pose_close(half, (0.0, 4.0 / math.pi, math.pi), 1e-12)


def test_zero_duration_and_bad_input():
    assert_pose_close(integrate_twist((1.0, 2.0, 0.5), (1.0, 1.0, 1.0), 0.0), (1.0, 2.0, 0.5))
    with pytest.raises(ValueError):
        integrate_twist((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), -0.1)


def test_saturation_clips_each_axis():
    lim = Limits(vx_max=0.5, vy_max=0.3, wz_max=0.2)
    np.testing.assert_array_equal(saturate((2.0, -1.0, 0.1), lim), [0.5, -0.3, 0.1])
    np.testing.assert_array_equal(saturate((-0.1, 0.2, -5.0), lim), [-0.1, 0.2, -0.2])
    np.testing.assert_array_equal(saturate((0.4, 0.1, 0.0), lim), [0.4, 0.1, 0.0])


def test_saturation_keeping_direction_scales_translation_together():
    lim = Limits(vx_max=0.5, vy_max=0.5, wz_max=0.2)
    out = saturate((2.0, 1.0, 1.0), lim, keep_direction=True)
    np.testing.assert_allclose(out, [0.5, 0.25, 0.2])
    assert math.isclose(math.atan2(out[1], out[0]), math.atan2(1.0, 2.0))


def test_saturation_refuses_unsafe_values():
    lim = Limits()
    np.testing.assert_array_equal(saturate((float('nan'), 0.1, 0.1), lim), [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(saturate((0.1, float('inf'), 0.1), lim), [0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        saturate((0.1, 0.1), lim)
    for bad in (0.0, -1.0, float('nan')):
        with pytest.raises(ValueError):
            Limits(vx_max=bad)


@pytest.mark.parametrize('kwargs, name', [
    ({'actuation_delay': -0.01}, 'actuation_delay'), ({'actuation_delay': float('nan')}, 'actuation_delay'),
    ({'time_constant': (0.1, 0.1)}, 'time_constant'), ({'time_constant': (0.1, -0.1, 0.0)}, 'time_constant'),
    ({'max_accel': (1.0, float('inf'), 1.0)}, 'max_accel'), ({'max_accel': (-1.0, 1.0, 1.0)}, 'max_accel'),
    ({'velocity_noise': (0.0, 0.0, float('nan'))}, 'velocity_noise'),
])
def test_base_dynamics_refuses_bad_values_by_name(kwargs, name):
    with pytest.raises(ValueError, match=name):
        BaseDynamics(**kwargs)


def test_the_ideal_velocity_loop_returns_the_target_itself():
    loop = VelocityLoop(BaseDynamics(), 0.01)
    rng = np.random.default_rng(0)
    v = np.zeros(3)
    for _ in range(1000):
        u = rng.uniform(-100.0, 100.0, 3)
        v = loop.step(v, u)
        np.testing.assert_array_equal(v, u)
    assert not loop.noisy


def test_velocity_loop_lag_then_limit_per_axis():
    dyn = BaseDynamics(time_constant=(0.1, 0.0, 0.1), max_accel=(UNLIMITED_ACCEL, 1.0, 0.5))
    loop = VelocityLoop(dyn, 0.01)
    v = loop.step(np.zeros(3), np.array([1.0, 1.0, 1.0]))
    # x: lag alone; y: no lag, so the limit (1 m/s^2 * 0.01 s); yaw: the lag's step exceeds the limit.
    np.testing.assert_allclose(v, [1 - math.exp(-0.1), 0.01, 0.005], rtol=1e-12)
