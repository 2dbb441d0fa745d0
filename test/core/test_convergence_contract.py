"""core/convergence.py's contract: the bound against an independent computation, the radius in H's units,
same_path's scaling, the entry point's arguments and nothing unsafe for huge homographies."""

import math

import numpy as np
import pytest

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.control import ControllerConfig, direct_command, law_twist, mounted_command
from dhc_ros.core.convergence import (
    ConvergenceConfig,
    convergence_command,
    error_radius,
    gain_factor,
    law_command,
    minimum_time_bound,
    mounted_convergence_command,
)
from dhc_ros.core.homography import Plane, euclidean_homography, plane_in_camera, wrap_angle
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.core.vehicle import Limits

SC = paper_scenario()
LIMITS = Limits()


def independent_bound(start, goal, v, w, remaining=0.0):
    """The same bound from the body-frame angle of the start -> goal direction, computed another way."""
    dx, dy = goal[0] - start[0], goal[1] - start[1]
    dist = max(0.0, math.hypot(dx, dy) - remaining)
    theta = wrap_angle(math.atan2(dy, dx) - start[2])  # u in the body frame
    diagonals = [math.pi / 4 + k * math.pi / 2 for k in range(-4, 4)]
    delta0 = min(abs(wrap_angle(theta - a)) for a in diagonals)
    # Closing delta at w at sqrt(2) v cos(delta): distance sqrt(2) v (sin d0 - sin(d0 - w t)) / w.
    top = math.sqrt(2.0) * v
    if top * math.sin(delta0) / w >= dist:
        t = (delta0 - math.asin(math.sin(delta0) - dist * w / top)) / w
    else:
        t = delta0 / w + (dist - top * math.sin(delta0) / w) / top
    yaw = abs(wrap_angle(start[2] - goal[2]))
    return max(t, yaw / w if remaining == 0.0 else 0.0)


@pytest.mark.parametrize('start', [(-4.0, -4.0, math.pi / 4), (0.0, 0.0, 1.2), (0.0, 0.0, -2.5),
                                   (3.0, -1.0, 0.9), (1.9, 2.1, 0.05), (2.0, 0.0, 3.0), (-1.0, 2.5, -0.7)])
@pytest.mark.parametrize('remaining', [0.0, 0.05])
def test_the_bound_is_the_independent_computation_for_any_heading(start, remaining):
    goal = (2.0, 2.0, 0.0)
    got = minimum_time_bound(start, goal, LIMITS, remaining)
    assert got == pytest.approx(independent_bound(start, goal, LIMITS.vx_max, LIMITS.wz_max, remaining),
                                rel=1e-9, abs=1e-12)


def test_the_bound_of_a_turn_on_the_spot_is_the_yaw_error_at_the_yaw_rate_limit():
    w = LIMITS.wz_max
    assert minimum_time_bound((1.0, 1.0, 0.3), (1.0, 1.0, -0.2), LIMITS) == pytest.approx(0.5 / w)
    # The yaw error is wrapped: 4 rad one way is 2 pi - 4 the other.
    turned = minimum_time_bound((1.0, 1.0, 4.0), (1.0, 1.0, 0.0), LIMITS)
    assert turned == pytest.approx((2 * math.pi - 4) / w)
    # To within a radius (l_e) the yaw need not be closed: nothing to do at the goal's position.
    assert minimum_time_bound((1.0, 1.0, 0.3), (1.0, 1.0, -0.2), LIMITS, remaining=0.05) == 0.0
    assert minimum_time_bound((1.0, 1.0, 0.3), (1.0, 1.0, -0.2), LIMITS, remaining=1.0) == 0.0


@pytest.mark.parametrize('n', [(0.3, 0.4, 0.866), (-0.5, 0.2, 0.84), (0.0, 0.6, 0.8)])
@pytest.mark.parametrize('d', [0.7, 2.5])
def test_the_error_radius_is_h_minus_i_for_a_translation_and_ignores_the_scale_of_n_and_d(n, d):
    """A translation t gives H - I = t n^T / d: r is its Frobenius norm, whatever n (n2 too) and d."""
    from dhc_ros.core.homography import camera_rotation

    n = np.array(n) / np.linalg.norm(n)
    goal = (0.0, 0.0, 0.0)
    plane = Plane(tuple(camera_rotation(goal[2]) @ n), float(d))  # that normal, d from the goal camera
    n_c, d_c = plane_in_camera(plane, goal)
    cfg = ControllerConfig(n=tuple(n_c), d=d_c)
    scaled = ControllerConfig(n=tuple(3.0 * n_c), d=3.0 * d_c)  # the same plane, n not unit
    for delta in ([0.01, -0.004, 0.0], [-0.006, 0.008, 0.0], [0.2, 0.1, 0.0]):
        h = euclidean_homography(goal, np.array(goal) + delta, plane)
        cam, _ = law_twist(h, cfg)
        r = error_radius(cam, cfg)
        assert r == pytest.approx(np.linalg.norm(h - np.eye(3)), rel=1e-9), delta
        assert error_radius(law_twist(h, scaled)[0], scaled) == pytest.approx(r, rel=1e-9)


def test_same_path_scales_the_p_command_by_the_schedule_until_the_limits_and_says_when_limited():
    cfg = ControllerConfig()
    conv = ConvergenceConfig(same_path_as_p=True)
    h_small = euclidean_homography(SC.goal, np.array(SC.goal) + [-0.05, -0.04, 0.01], SC.plane)
    p = direct_command(h_small, cfg)
    s = gain_factor(error_radius(law_twist(h_small, cfg)[0], cfg), cfg, conv)
    assert s > 1.5  # outside the vicinity
    got = convergence_command(h_small, cfg, conv)
    m = max(abs(p.vx) / cfg.limits.vx_max, abs(p.vy) / cfg.limits.vy_max, abs(p.wz) / cfg.limits.wz_max)
    k = s if m * s <= 1.0 else 1.0 / m
    np.testing.assert_allclose(got.as_array(), k * p.as_array(), rtol=1e-12)
    assert got.solution == p.solution
    assert got.saturated is (k < s)
    # Far enough that s times the P command would pass a limit: scaled to touch it, saturated.
    h_mid = euclidean_homography(SC.goal, np.array(SC.goal) + [-0.3, -0.25, 0.05], SC.plane)
    p = direct_command(h_mid, cfg)
    got = convergence_command(h_mid, cfg, conv)
    ratio = got.as_array() / p.as_array()
    assert np.allclose(ratio, ratio[0]) and ratio[0] > 1.0  # parallel to P, faster
    assert got.saturated and max(abs(got.vx), abs(got.vy)) == pytest.approx(cfg.limits.vx_max) \
        or abs(got.wz) == pytest.approx(cfg.limits.wz_max)
    # Inside the vicinity: gain_near / |c| = 4 times P's command, not saturated; P's itself with gain_near 0.
    h_near = euclidean_homography(SC.goal, np.array(SC.goal) + [-0.001, 0.0, 0.0], SC.plane)
    near = convergence_command(h_near, cfg, conv)
    np.testing.assert_allclose(near.as_array(), 4.0 * direct_command(h_near, cfg).as_array(), rtol=1e-12)
    assert near.saturated is False
    p_inside = convergence_command(h_near, cfg, ConvergenceConfig(same_path_as_p=True, gain_near=0.0))
    assert p_inside.as_array().tolist() == direct_command(h_near, cfg).as_array().tolist()


def test_the_entry_point_hands_the_schedule_and_alpha_to_the_scheduled_law():
    cfg = ControllerConfig()
    h = euclidean_homography(SC.goal, np.array(SC.goal) + [-0.2, -0.1, 0.05], SC.plane)
    slow = ConvergenceConfig(gain_far=1.0)
    assert law_command('scheduled', h, cfg, None, slow).as_array().tolist() == \
        convergence_command(h, cfg, slow).as_array().tolist()
    assert law_command('scheduled', h, cfg, None, slow).as_array().tolist() != \
        law_command('scheduled', h, cfg).as_array().tolist()
    for alpha in (0.2, -0.3):
        assert law_command('scheduled', h, cfg, alpha_s=alpha).as_array().tolist() == \
            convergence_command(h, cfg, None, alpha).as_array().tolist()
    assert law_command('scheduled', h, cfg, alpha_s=0.2).as_array().tolist() != \
        law_command('scheduled', h, cfg, alpha_s=-0.3).as_array().tolist()
    assert law_command('p', h, cfg, alpha_s=0.2).as_array().tolist() == \
        mounted_command(h, cfg, None, 0.2).as_array().tolist()
    mount = CameraMount(x=0.2, yaw=0.1)
    assert law_command('scheduled', h, cfg, mount, slow, 0.2).as_array().tolist() == \
        mounted_convergence_command(h, cfg, mount, slow, 0.2).as_array().tolist()
    with pytest.raises(ValueError, match="convergence_law must be one of .*got 'fast'"):
        law_command('fast', h, cfg)


@pytest.mark.parametrize('big', [1e300, 1e307, -1e307])
@pytest.mark.parametrize('same_path', [False, True])
def test_a_huge_finite_homography_gives_a_finite_command_within_the_limits(big, same_path):
    """s * the P twist may overflow: the command is then the P twist saturated, never inf or NaN."""
    cfg = ControllerConfig()
    h = np.eye(3)
    h[0, 2] = big
    h[2, 0] = -big
    got = convergence_command(h, cfg, ConvergenceConfig(same_path_as_p=same_path))
    u = got.as_array()
    assert np.isfinite(u).all()
    lim = cfg.limits
    assert abs(u[0]) <= lim.vx_max and abs(u[1]) <= lim.vy_max and abs(u[2]) <= lim.wz_max
    # And it drives the way the P law does (same signs), not a made-up direction.
    p = direct_command(h, cfg).as_array()
    assert np.array_equal(np.sign(u), np.sign(p)), (u, p)


def test_a_homography_that_is_not_numbers_gives_zero():
    cfg = ControllerConfig()
    h = [[1.0, 0.0, None], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    assert convergence_command(h, cfg).as_array().tolist() == [0.0, 0.0, 0.0]
    assert convergence_command('H', cfg).as_array().tolist() == [0.0, 0.0, 0.0]


# A finite H whose P twist is near the float limit (c = -1): the mount's lever arm, or the
# schedule's factor, would take it past it.
HUGE = np.array([[-1.6140002004612117e+308, 0.0, -1.329750897952505e+308], [0.0, 1.0, 0.0],
                 [1.5835074987957153e+308, 0.0, 1.0]])


@pytest.mark.filterwarnings('error::RuntimeWarning')  # nor an overflow warning in the node's log
@pytest.mark.parametrize('keep_direction', [False, True])
@pytest.mark.parametrize('mount', [None, CameraMount(x=0.5, y=0.5, yaw=0.7)])
def test_a_twist_past_the_float_limit_never_reaches_the_command(keep_direction, mount):
    cfg = ControllerConfig(c1=-1.0, c2=-1.0, keep_direction=keep_direction)
    for same_path in (False, True):
        got = mounted_convergence_command(HUGE, cfg, mount, ConvergenceConfig(same_path_as_p=same_path))
        u = got.as_array()
        lim = cfg.limits
        assert np.isfinite(u).all(), (u, mount, same_path)
        assert abs(u[0]) <= lim.vx_max and abs(u[1]) <= lim.vy_max and abs(u[2]) <= lim.wz_max
        # Where the P law gives a command, the scheduled law drives the same way.
        p = mounted_command(HUGE, cfg, mount).as_array()
        if np.any(p) and np.any(u):
            assert np.array_equal(np.sign(u), np.sign(p)), (u, p)
