"""The scheduled direct law (core/convergence.py, docs/convergence.md): signs, limits, speed, stability."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.control import (
    ZERO,
    ControllerConfig,
    direct_command,
    homography_error,
    law_twist,
    mounted_command,
)
from dhc_ros.core.convergence import (
    ConvergenceConfig,
    convergence_command,
    error_radius,
    gain_factor,
    mounted_convergence_command,
)
from dhc_ros.core.homography import euclidean_homography, plane_in_camera, wrap_angle
from dhc_ros.core.law_sim import run_analytic
from dhc_ros.core.paper import L_E
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.core.vehicle import Limits

SC = paper_scenario()
N_TRUE, D_TRUE = plane_in_camera(SC.plane, SC.goal)
GAMMA = math.atan2(N_TRUE[2], N_TRUE[0])
DT = 1.0 / 30.0  # the simulated camera's rate: the controller's goal test counts frames at it
GOAL_TOLERANCE, GOAL_CONSECUTIVE = 0.005, 5  # params/controller_params.py defaults
CONV = ConvergenceConfig()
P_INSIDE = ConvergenceConfig(gain_near=0.0)  # the P law itself inside the vicinity


def law(conv=CONV):
    return lambda h, cfg: convergence_command(h, cfg, conv)


def lower_bound_time(start, goal, v_max, w_max):
    """Minimum time from start to goal with |vx|, |vy| <= v_max, |wz| <= w_max (docs/convergence.md).

    The speed along the start->goal direction u is at most v_max (|cos th| + |sin th|) with th the
    angle of u in the body frame, = sqrt(2) v_max cos(delta), delta the distance from the heading
    to the nearest heading with u on a body diagonal; delta shrinks at most at w_max.
    """
    dx, dy = goal[0] - start[0], goal[1] - start[1]
    dist = math.hypot(dx, dy)
    phi = math.atan2(dy, dx)
    quarter = math.pi / 2
    off = (start[2] - phi + math.pi / 4) % quarter  # heading offset from the nearest diagonal heading
    delta0 = min(off, quarter - off)
    v = math.sqrt(2.0) * v_max
    near = math.sin(delta0) / w_max * v  # distance covered at most while delta closes
    if near >= dist:
        return None  # not needed here: the paper's start is far
    return delta0 / w_max + (dist - near) / v


def goal_reached_time(res, goal=SC.goal):
    """First time the controller's goal test holds: ||H - I||_F < tolerance for `consecutive` frames."""
    streak = 0
    for k, pose in enumerate(res.poses):
        small = homography_error(euclidean_homography(goal, pose, SC.plane)) < GOAL_TOLERANCE
        streak = streak + 1 if small else 0
        if streak >= GOAL_CONSECUTIVE:
            return k * DT, pose
    return math.inf, res.poses[-1]


def entry_time(res, goal=SC.goal, radius=L_E):
    for k, pose in enumerate(res.poses):
        e = np.asarray(pose) - goal
        e[2] = wrap_angle(float(e[2]))
        if np.linalg.norm(e) < radius:
            return k * DT
    return math.inf


def overshoot_xy(res, start=SC.start, goal=SC.goal):
    """How far the path goes beyond the goal on x and y (the start lies below on both)."""
    e = res.poses[:, :2] - np.asarray(goal[:2])
    sign = np.sign(np.asarray(start[:2]) - goal[:2])
    beyond = np.maximum(0.0, -sign * e).max(axis=0)
    return float(np.hypot(*beyond))


def paper_cfg(**kw):
    return ControllerConfig(n=tuple(N_TRUE), d=D_TRUE, **kw)


def random_start(rng, n_hat, margin=0.3):
    """A start in front of the wall inside condition (17) for the true n and for n_hat."""
    g_hat = math.atan2(n_hat[2], n_hat[0])
    while True:
        x, y = rng.uniform(-6.0, 6.0, 2)
        if x + y <= 7.0 and math.hypot(x - SC.goal[0], y - SC.goal[1]) >= 0.5:
            break
    lo, hi = max(GAMMA, g_hat) - math.pi + margin, min(GAMMA, g_hat) - margin
    return (float(x), float(y), float(rng.uniform(lo, hi)))


# --- configuration ------------------------------------------------------------------------------

@pytest.mark.parametrize('field, value', [
    ('gain_far', 0.0), ('gain_far', -1.0), ('gain_far', math.nan), ('gain_far', math.inf), ('gain_far', True),
    ('gain_far', '10'), ('vicinity', 0.0), ('vicinity', -0.01), ('vicinity', math.nan), ('vicinity', None),
    ('gain_near', -0.5), ('gain_near', math.nan), ('gain_near', math.inf), ('gain_near', True),
    ('gain_near', None),
])
def test_config_validation_names_the_parameter(field, value):
    with pytest.raises(ValueError, match=field):
        ConvergenceConfig(**{field: value})


def test_a_refusal_states_the_bound_of_its_parameter():
    # gain_near may be 0 (the P law inside the vicinity); gain_far and vicinity must be positive.
    with pytest.raises(ValueError, match=r'^gain_near must be finite and >= 0, got -0\.5$'):
        ConvergenceConfig(gain_near=-0.5)
    assert ConvergenceConfig(gain_near=0.0).problem() is None
    for field in ('gain_far', 'vicinity'):
        with pytest.raises(ValueError, match=rf'^{field} must be finite and > 0, got 0\.0$'):
            ConvergenceConfig(**{field: 0.0})


def test_defaults_are_valid_and_frozen():
    conv = ConvergenceConfig()
    assert conv.problem() is None
    assert conv.gain_far == 10.0 and conv.vicinity == 0.008 and conv.same_path_as_p is False
    assert conv.gain_near == 2.0  # 4 x the P law's default gains inside the vicinity
    with pytest.raises(AttributeError):
        conv.gain_far = 1.0


# --- the schedule ------------------------------------------------------------------------------

def test_with_gain_near_0_the_gain_factor_is_one_inside_continuous_bounded_and_monotone():
    cfg = ControllerConfig()
    s_max = P_INSIDE.gain_far / 0.5
    assert gain_factor(0.0, cfg, P_INSIDE) == 1.0
    assert gain_factor(P_INSIDE.vicinity, cfg, P_INSIDE) == 1.0
    assert gain_factor(math.nan, cfg, P_INSIDE) == 1.0
    assert gain_factor(P_INSIDE.vicinity * (1 + 1e-9), cfg, P_INSIDE) == pytest.approx(1.0, abs=1e-6)
    rs = np.geomspace(P_INSIDE.vicinity, 1e6, 400)
    s = np.array([gain_factor(r, cfg, P_INSIDE) for r in rs])
    assert np.all(np.diff(s) >= 0) and np.all(s >= 1.0) and np.all(s <= s_max)
    assert gain_factor(math.inf, cfg, P_INSIDE) == pytest.approx(s_max)
    # The command of the faster loop grows with slope gain_far beyond the vicinity.
    r1, r2 = 2 * P_INSIDE.vicinity, 3 * P_INSIDE.vicinity
    slope = (gain_factor(r2, cfg, P_INSIDE) * r2 - gain_factor(r1, cfg, P_INSIDE) * r1) / (r2 - r1) * 0.5
    assert slope == pytest.approx(P_INSIDE.gain_far)


@pytest.mark.parametrize('gain_near', [0.0, 0.3, 0.5, 2.0, 5.0, 10.0, 30.0])
def test_gain_near_sets_the_gain_inside_and_the_schedule_stays_continuous_and_monotone(gain_near):
    cfg = ControllerConfig()  # |c1| = |c2| = 0.5
    conv = ConvergenceConfig(gain_near=gain_near)
    s_near = max(1.0, gain_near / 0.5)
    s_max = max(s_near, conv.gain_far / 0.5)
    for r in (0.0, 1e-4, conv.vicinity / 2, conv.vicinity, math.nan):
        # The loop with the larger |c| has the gain max(|c|, gain_near) there.
        assert gain_factor(r, cfg, conv) == s_near
    assert gain_factor(conv.vicinity * (1 + 1e-9), cfg, conv) == pytest.approx(s_near, rel=1e-6)
    rs = np.geomspace(conv.vicinity, 1e6, 400)
    s = np.array([gain_factor(r, cfg, conv) for r in rs])
    assert np.all(np.diff(s) >= 0) and np.all(s >= s_near) and np.all(s <= s_max)
    # Never below the P law's own gain, never above the larger of the two gains.
    assert s_near >= 1.0 and gain_factor(math.inf, cfg, conv) == pytest.approx(s_max)
    if gain_near <= conv.gain_far:  # beyond the vicinity the command still grows with slope gain_far
        r1, r2 = 2 * conv.vicinity, 3 * conv.vicinity
        slope = (gain_factor(r2, cfg, conv) * r2 - gain_factor(r1, cfg, conv) * r1) / (r2 - r1) * 0.5
        assert slope == pytest.approx(conv.gain_far)


def test_gain_near_scales_the_p_command_at_the_goal_and_converges_sooner():
    cfg = paper_cfg()
    pose = (SC.goal[0] + 0.004, SC.goal[1] - 0.003, 0.001)
    h = euclidean_homography(SC.goal, pose, SC.plane)
    raw, _ = law_twist(h, cfg)
    assert error_radius(raw, cfg) <= CONV.vicinity
    near = convergence_command(h, cfg, ConvergenceConfig(gain_near=2.0))
    assert near.as_array() == pytest.approx(4.0 * direct_command(h, cfg).as_array(), rel=1e-12)
    # To 5 mm (inside the vicinity, where the two differ): the P rate there is what creeps.
    t_default = run_analytic(SC.goal, SC.start, SC.plane, cfg, tolerance=0.005,
                             law=lambda hh, c: convergence_command(hh, c, P_INSIDE)).time
    t_near = run_analytic(SC.goal, SC.start, SC.plane, cfg, tolerance=0.005,
                          law=lambda hh, c: convergence_command(hh, c, ConvergenceConfig(gain_near=2.0))).time
    assert t_near < t_default - 1.0


def _goal_jacobian(cmd, cfg, eps=1e-6):
    """d(world velocity)/d(pose) of the closed loop at the goal, by central differences."""
    goal = np.asarray(SC.goal, dtype=float)

    def field(pose):
        u = cmd(euclidean_homography(SC.goal, pose, SC.plane), cfg).as_array()
        c, s = math.cos(pose[2]), math.sin(pose[2])
        return np.array([c * u[0] - s * u[1], s * u[0] + c * u[1], u[2]])
    return np.column_stack([(field(goal + eps * e) - field(goal - eps * e)) / (2 * eps) for e in np.eye(3)])


@pytest.mark.parametrize('gain_near', [0.0, 2.0, 5.0])
def test_at_the_goal_the_linearization_is_the_p_laws_times_gain_near_and_stable_for_normal_errors(gain_near):
    """Item 2 of the stability argument: J = s_near J_P at the goal, so Theorem 1's signs and (17) hold."""
    rng = np.random.default_rng(11)
    conv = ConvergenceConfig(gain_near=gain_near)
    s_near = max(1.0, gain_near / 0.5)
    for _ in range(20):
        f = rng.uniform(0.6, 1.4, 2)  # the paper's IV-A errors of n
        n_hat = np.array([N_TRUE[0] * f[0], 0.0, N_TRUE[2] * f[1]])
        cfg = ControllerConfig(n=tuple(n_hat / np.linalg.norm(n_hat)), d=D_TRUE)
        j_p = _goal_jacobian(direct_command, cfg)
        j = _goal_jacobian(lambda h, c: convergence_command(h, c, conv), cfg)
        np.testing.assert_allclose(j, s_near * j_p, rtol=1e-5, atol=1e-7)
        ev = np.linalg.eigvals(j)
        assert np.all(ev.real < 0)  # asymptotically stable, rates s_near times the P law's
        np.testing.assert_allclose(np.sort(ev.real), np.sort(s_near * np.linalg.eigvals(j_p).real), rtol=1e-5)
        # The sampled loop (30 Hz, the command held over a frame) does not overshoot while every
        # rate is below 1 / period: gain_near <= 30 1/s there.
        assert np.all(np.abs(ev) * DT < 1.0)


def test_a_far_gain_below_the_p_gains_leaves_the_p_law():
    cfg = ControllerConfig(c1=-20.0, c2=-20.0)
    assert gain_factor(1.0, cfg, ConvergenceConfig(gain_far=5.0)) == 1.0
    h = euclidean_homography(SC.goal, SC.start, SC.plane)
    assert convergence_command(h, cfg, ConvergenceConfig(gain_far=5.0)) == direct_command(h, cfg)


def test_error_radius_is_the_goal_tests_norm_for_a_pure_translation_and_near_it_otherwise():
    cfg = paper_cfg()
    rng = np.random.default_rng(2)
    for _ in range(200):
        dx, dy = rng.normal(0, 0.05, 2)
        for yaw in (0.0, rng.normal(0, 0.01)):
            h = euclidean_homography(SC.goal, (SC.goal[0] + dx, SC.goal[1] + dy, yaw), SC.plane)
            raw, _ = law_twist(h, cfg)
            r, ref = error_radius(raw, cfg), homography_error(h)
            if yaw == 0.0:  # e = t exactly: r = |t| |n| / d = ||t n^T / d||_F = ||H - I||_F
                assert r == pytest.approx(ref, rel=1e-9)
            else:  # ||H - I||_F^2 = r^2 + 2 alpha (t1 n3 - t3 n1) / d to second order, and the cross
                # term is at most r^2 / sqrt(2): r / ||H - I||_F in [1 / sqrt(1.707), 1 / sqrt(0.293)]
                assert 0.76 * ref <= r <= 1.85 * ref
    for yaw in (-0.05, -0.01, 0.01, 0.05):  # pure rotation: r ~ sqrt(2) |alpha| ~ ||R - I||_F
        h = euclidean_homography(SC.goal, (SC.goal[0], SC.goal[1], yaw), SC.plane)
        raw, _ = law_twist(h, cfg)
        assert error_radius(raw, cfg) == pytest.approx(homography_error(h), rel=0.05)


def test_error_radius_ignores_the_scale_of_n_and_d():
    h = euclidean_homography(SC.goal, (1.0, 1.5, 0.2), SC.plane)
    cfg = paper_cfg()
    raw, _ = law_twist(h, cfg)
    for n, d in ((tuple(3.0 * N_TRUE), D_TRUE), (tuple(N_TRUE), 1.0)):
        scaled = ControllerConfig(n=n, d=d)
        raw_s, _ = law_twist(h, scaled)
        assert error_radius(raw_s, scaled) == pytest.approx(error_radius(raw, cfg), rel=1e-12)


def test_with_gain_near_0_inside_the_vicinity_it_is_the_p_law_bit_for_bit():
    rng = np.random.default_rng(4)
    cfg = paper_cfg()
    conv = ConvergenceConfig(gain_near=0.0)
    inside = 0
    for _ in range(300):
        pose = (SC.goal[0] + rng.normal(0, 0.01), SC.goal[1] + rng.normal(0, 0.01), rng.normal(0, 0.002))
        h = euclidean_homography(SC.goal, pose, SC.plane)
        raw, _ = law_twist(h, cfg)
        if error_radius(raw, cfg) <= conv.vicinity:
            inside += 1
            assert convergence_command(h, cfg, conv) == direct_command(h, cfg)
    assert inside > 100


# --- Theorem 1's signs, the saturation, unusable input ----------------------------------------

finite_h = st.lists(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e12, max_value=1e12),
                    min_size=9, max_size=9).map(lambda v: np.array(v).reshape(3, 3))
near_identity_h = st.lists(st.floats(-0.3, 0.3), min_size=9, max_size=9).map(
    lambda v: np.eye(3) + np.array(v).reshape(3, 3))
limits = st.builds(Limits, st.floats(0.01, 5.0), st.floats(0.01, 5.0), st.floats(0.01, 5.0))


@settings(max_examples=400, deadline=None)
@given(h=st.one_of(finite_h, near_identity_h), policy=st.sampled_from(['auto', 'fused', 'IV', 'I']),
       alpha_mode=st.sampled_from(['zero', 'estimated']), keep=st.booleans(), lim=limits,
       c1=st.floats(-20.0, -0.01), c2=st.floats(-20.0, -0.01), gain_far=st.floats(0.01, 100.0),
       vicinity=st.floats(1e-6, 1.0), gain_near=st.floats(0.0, 100.0))
def test_signs_of_the_p_law_saturation_respected_and_never_slower_than_p(h, policy, alpha_mode, keep, lim,
                                                                         c1, c2, gain_far, vicinity,
                                                                         gain_near):
    cfg = ControllerConfig(c1=c1, c2=c2, policy=policy, alpha_mode=alpha_mode, keep_direction=keep,
                           limits=lim)
    conv = ConvergenceConfig(gain_far=gain_far, vicinity=vicinity, gain_near=gain_near)
    u = convergence_command(h, cfg, conv)
    assert np.all(np.isfinite(u.as_array()))
    assert np.all(np.abs(u.as_array()) <= lim.as_array() * (1 + 1e-12))
    law_out = law_twist(h, cfg)
    if law_out is None:
        assert u == ZERO
        return
    raw, solution = law_out
    assert u.solution == solution
    p = direct_command(h, cfg)
    for ui, ri, pi in zip(u.as_array(), raw, p.as_array(), strict=True):
        # The P twist times a positive factor, then saturated: the sign of every axis is the P law's
        # (c1, c2 < 0: Theorem 1), and no axis is slower than the saturated P command's.
        assert ui == 0.0 or math.copysign(1.0, ui) == math.copysign(1.0, ri)
        assert abs(ui) >= abs(pi) * (1 - 1e-12)


@pytest.mark.parametrize('bad', [
    np.full((3, 3), np.nan), np.diag([np.inf, 1.0, 1.0]), np.zeros((2, 2)), np.eye(4), None, 'H',
    [[1.0, 0.0, 0.0]], np.array([[1.0, 0.0, -np.inf], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
])
def test_unusable_homographies_give_zero(bad):
    assert convergence_command(bad, ControllerConfig()) == ZERO


def test_a_nan_alpha_s_gives_zero_and_a_huge_finite_h_a_saturated_command():
    h = euclidean_homography(SC.goal, SC.start, SC.plane)
    assert convergence_command(h, ControllerConfig(), alpha_s=math.nan) == ZERO
    u = convergence_command(np.eye(3) * 1e300, ControllerConfig())
    assert u.saturated and np.all(np.abs(u.as_array()) == Limits().as_array())


def test_the_goal_gives_no_motion():
    u = convergence_command(np.eye(3), ControllerConfig())
    assert u.as_array().tolist() == [0.0, 0.0, 0.0] and not u.saturated


# --- a camera on a mount ---------------------------------------------------------------------

# Ahead, left, above, yawed 0.1 rad; no roll or pitch (the law sees the level camera anyway).
MOUNT = CameraMount(0.2, 0.05, 0.3, 0.0, 0.0, 0.1)


def test_mounted_law_scales_the_level_cameras_twist_then_maps_and_saturates_it():
    rng = np.random.default_rng(13)
    cam_goal = MOUNT.camera_pose(SC.goal)
    n, d = plane_in_camera(SC.plane, cam_goal)
    cfg = ControllerConfig(n=tuple(n), d=d)
    for _ in range(100):
        base = random_start(rng, cfg.n)
        h = euclidean_homography(cam_goal, MOUNT.camera_pose(base), SC.plane)
        raw, _ = law_twist(h, cfg)
        s = gain_factor(error_radius(raw, cfg), cfg, CONV)
        lim = cfg.limits.as_array()
        want = np.clip(MOUNT.camera_twist_to_base(np.array(raw) * s), -lim, lim)
        u = mounted_convergence_command(h, cfg, MOUNT, CONV)
        assert np.allclose(u.as_array(), want, rtol=1e-12, atol=1e-15)
        p = mounted_command(h, cfg, MOUNT).as_array()
        assert np.all(np.abs(u.as_array()) >= np.abs(p) * (1 - 1e-12))
        assert np.all((u.as_array() == 0) | (np.sign(u.as_array()) == np.sign(p)) | (p == 0))
    h = euclidean_homography(SC.goal, SC.start, SC.plane)
    for identity in (None, CameraMount()):
        assert mounted_convergence_command(h, cfg, identity) == convergence_command(h, cfg)


def test_mounted_law_converges_faster_than_the_mounted_p_law():
    cam_goal = MOUNT.camera_pose(SC.goal)
    n, d = plane_in_camera(SC.plane, cam_goal)
    cfg = ControllerConfig(n=tuple(n), d=d)
    res_p = run_analytic(SC.goal, SC.start, SC.plane, cfg, dt=DT, t_max=40.0, mount=MOUNT)
    res = run_analytic(SC.goal, SC.start, SC.plane, cfg, dt=DT, t_max=40.0, mount=MOUNT,
                       law=lambda h, c: mounted_convergence_command(h, c, MOUNT))
    assert res_p.reached and res.reached and res.time < 0.8 * res_p.time


# --- speed on the paper's scenario (measured, noise free) ---------------------------------------

def test_faster_than_p_on_the_papers_start_and_within_15_percent_of_the_minimum_time():
    cfg = paper_cfg()
    bound = lower_bound_time(SC.start, SC.goal, cfg.limits.vx_max, cfg.limits.wz_max)
    assert bound == pytest.approx(12.157, abs=1e-3)
    runs = {}
    for name, f in (('P', None), ('scheduled', law())):
        res = run_analytic(SC.goal, SC.start, SC.plane, cfg, dt=DT, t_max=30.0, tolerance=1e-9, law=f)
        t_gr, pose_gr = goal_reached_time(res)
        runs[name] = (entry_time(res), t_gr, pose_gr, res)
    t_le_p, t_gr_p, pose_p, _ = runs['P']
    t_le, t_gr, pose, res = runs['scheduled']
    assert t_le < 0.75 * t_le_p and t_gr < 0.75 * t_gr_p  # P: 17.6 s and 19.4 s
    assert bound < t_le <= 1.15 * bound and bound < t_gr <= 1.15 * bound
    # Where the controller stops (goal test, stop_at_goal) the error is the tolerance's, as P's.
    err = lambda p: float(np.linalg.norm(np.asarray(p[:2]) - SC.goal[:2]))  # noqa: E731
    assert err(pose) <= err(pose_p) + 1e-3
    assert overshoot_xy(res) <= 0.02
    assert np.all(np.abs(res.commands) <= cfg.limits.as_array() + 1e-12)


def test_lower_bound_holds_for_any_law_we_have():
    """No law beats the bound: P at high gains, keep_direction, the scheduled law at high gain."""
    bound = lower_bound_time(SC.start, SC.goal, 0.5, 0.5)
    fast = law(ConvergenceConfig(gain_far=30.0, vicinity=1e-4))
    times = []
    high = {'c1': -30.0, 'c2': -30.0}
    for cfg, f in ((paper_cfg(**high), None), (paper_cfg(**high, keep_direction=True), None),
                   (paper_cfg(keep_direction=True), fast)):
        res = run_analytic(SC.goal, SC.start, SC.plane, cfg, dt=DT, t_max=20.0, tolerance=1e-3, law=f)
        assert res.reached
        times.append(res.time)
    # Within 1e-3 of the goal: the bound less the 1e-3 that need not be covered at sqrt(2) 0.5 m/s.
    assert min(times) >= bound - 1e-3 / math.sqrt(0.5)
    assert min(times) <= 1.03 * bound  # and keep_direction at high gain nearly reaches it (12.43 s)


# --- stability ---------------------------------------------------------------------------------

def r_of(pose, cfg):
    raw, _ = law_twist(euclidean_homography(SC.goal, pose, SC.plane), cfg)
    return error_radius(raw, cfg)


def test_r_decreases_along_the_unsaturated_field_inside_17():
    """dr/dt < 0 for the law without saturation: s(r) times P's field, P's own Lyapunov function r."""
    rng = np.random.default_rng(11)
    free = Limits(1e9, 1e9, 1e9)
    checked = 0
    for _ in range(600):
        f1, f3 = rng.uniform(0.6, 1.4, 2)
        cfg = ControllerConfig(n=(N_TRUE[0] * f1, 0.0, N_TRUE[2] * f3), d=D_TRUE, limits=free)
        start = random_start(rng, cfg.n, margin=0.1)
        scale = 10 ** rng.uniform(-2.5, 0)  # far and near the goal
        yaw = start[2] * (scale if checked % 2 else 1.0)
        pose = np.array([SC.goal[0] + (start[0] - SC.goal[0]) * scale,
                         SC.goal[1] + (start[1] - SC.goal[1]) * scale, yaw])
        u = convergence_command(euclidean_homography(SC.goal, pose, SC.plane), cfg, CONV)
        assert not u.saturated
        c, s = math.cos(pose[2]), math.sin(pose[2])
        f = np.array([c * u.vx - s * u.vy, s * u.vx + c * u.vy, u.wz])
        eps = 1e-6 / max(1.0, float(np.linalg.norm(f)))
        rdot = (r_of(pose + eps * f, cfg) - r_of(pose - eps * f, cfg)) / (2 * eps)
        assert rdot < 0.0, (pose, cfg.n)
        checked += 1
    assert checked == 600


def test_without_saturation_the_path_is_the_p_laws_traversed_faster():
    """ẋ = s(x) f_P(x): the same direction of motion at every state, s >= 1 (docs: time rescaling)."""
    rng = np.random.default_rng(8)
    cfg = ControllerConfig(n=tuple(N_TRUE), d=D_TRUE, limits=Limits(1e9, 1e9, 1e9))
    for _ in range(200):
        pose = random_start(rng, cfg.n)
        h = euclidean_homography(SC.goal, pose, SC.plane)
        p, u = direct_command(h, cfg).as_array(), convergence_command(h, cfg).as_array()
        s = float(np.dot(u, p) / np.dot(p, p))
        assert s >= 1.0 and np.allclose(u, s * p, rtol=1e-12, atol=0.0)


@pytest.mark.parametrize('keep', [False, True])
def test_exact_n_the_yaw_error_never_grows_and_every_start_inside_17_converges(keep):
    """Exact n: |alpha| is non-increasing (w has the sign of alpha inside (17)), then the translation."""
    rng = np.random.default_rng(21)
    cfg = paper_cfg(keep_direction=keep)
    for _ in range(12):
        start = random_start(rng, cfg.n, margin=0.05)
        res = run_analytic(SC.goal, start, SC.plane, cfg, dt=DT, t_max=60.0, tolerance=1e-3, law=law())
        assert res.reached, start
        yaw = np.abs([wrap_angle(float(p[2] - SC.goal[2])) for p in res.poses])
        assert np.all(np.diff(yaw) <= 1e-12), start


def test_converges_for_normal_errors_inside_17_with_a_lyapunov_like_decrease():
    """Random starts and errors of n (factors [0.6, 1.4], the paper's IV-A) inside (17) for n and n_hat.

    Every run converges, as the P law's do, and r (the law's estimate of ||H - I||_F) never rises
    above 1 % of its start value (it can rise a little while the yaw and the translation both
    saturate during the first turn) and ends below the goal test's tolerance.
    """
    rng = np.random.default_rng(3)
    for _ in range(25):
        f1, f3 = rng.uniform(0.6, 1.4, 2)
        cfg = ControllerConfig(n=(N_TRUE[0] * f1, 0.0, N_TRUE[2] * f3), d=D_TRUE)
        start = random_start(rng, cfg.n)
        res_p = run_analytic(SC.goal, start, SC.plane, cfg, dt=DT, t_max=90.0, tolerance=1e-3)
        res = run_analytic(SC.goal, start, SC.plane, cfg, dt=DT, t_max=90.0, tolerance=1e-3, law=law())
        assert res_p.reached and res.reached, (start, f1, f3)
        assert res.time <= res_p.time
        r = np.array([r_of(p, cfg) for p in res.poses])
        assert np.all(r <= 1.01 * r[0]) and r[-1] < GOAL_TOLERANCE
        # Past the first turn it decreases monotonically, as along P's field.
        after = int(np.argmax(np.abs(res.commands[:, 2]) < cfg.limits.wz_max * 0.999))
        assert np.all(np.diff(r[after:]) <= 1e-12 * r[0]), (start, f1, f3)


def strong_error_cases(count, seed=5):
    """Errors of n with factors in [-1, 3] (the boundary experiment's strong error) and starts inside (17)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        f1, f3 = rng.uniform(-1.0, 3.0, 2)
        if N_TRUE[2] * f3 <= 0.05:
            continue  # ControllerConfig refuses n3 <= 0 (the goal camera could not see the plane)
        n_hat = (N_TRUE[0] * f1, 0.0, N_TRUE[2] * f3)
        out.append((ControllerConfig(n=n_hat, d=D_TRUE), random_start(rng, n_hat, margin=0.02)))
    return out


def test_same_path_as_p_is_parallel_to_the_p_command_and_never_slower():
    conv = ConvergenceConfig(same_path_as_p=True)
    rng = np.random.default_rng(9)
    for keep in (False, True):
        cfg = paper_cfg(keep_direction=keep)
        for _ in range(300):
            pose = random_start(rng, cfg.n)
            scale = 10 ** rng.uniform(-2.5, 0)
            pose = (SC.goal[0] + (pose[0] - SC.goal[0]) * scale, SC.goal[1] + (pose[1] - SC.goal[1]) * scale,
                    pose[2] * scale)
            h = euclidean_homography(SC.goal, pose, SC.plane)
            p, u = direct_command(h, cfg).as_array(), convergence_command(h, cfg, conv).as_array()
            k = float(np.dot(u, p) / np.dot(p, p))
            assert k >= 1.0 - 1e-12 and np.allclose(u, k * p, rtol=1e-9, atol=1e-15)
            assert np.all(np.abs(u) <= cfg.limits.as_array() * (1 + 1e-12))


def test_same_path_as_p_follows_the_p_path_faster():
    cfg = paper_cfg()
    fine = DT / 10  # the two laws sample the same continuous path at different points; fine steps
    res_p = run_analytic(SC.goal, SC.start, SC.plane, cfg, dt=fine, t_max=30.0, tolerance=L_E)
    res = run_analytic(SC.goal, SC.start, SC.plane, cfg, dt=fine, t_max=30.0, tolerance=L_E,
                       law=law(ConvergenceConfig(same_path_as_p=True)))
    assert res_p.reached and res.reached and res.time < 0.8 * res_p.time
    path = res_p.poses[:, :2]
    for q in res.poses[::10, :2]:
        assert np.min(np.hypot(*(path - q).T)) < 0.01


def test_same_path_as_p_converges_exactly_where_p_does_with_strong_errors_of_n():
    """Strong errors (factors [-1, 3]) inside (17): the saturated P law itself can fail there (and it
    does more often at higher gains); following its path, the law has its outcome in every case."""
    conv = ConvergenceConfig(same_path_as_p=True)
    outcomes = []
    for cfg, start in strong_error_cases(16):
        res_p = run_analytic(SC.goal, start, SC.plane, cfg, dt=DT, t_max=90.0, tolerance=L_E)
        res = run_analytic(SC.goal, start, SC.plane, cfg, dt=DT, t_max=90.0, tolerance=L_E, law=law(conv))
        assert res.reached == res_p.reached, (start, cfg.n)
        assert np.all(np.isfinite(res.poses))
        if res.reached:
            assert res.time <= res_p.time
        outcomes.append(res_p.reached)
    assert sum(outcomes) >= 12  # most converge: the cases are not all hopeless


# -- the one entry point of every driver, and the bound -----------------------------------------

def test_law_command_is_the_p_law_or_the_scheduled_law_bit_for_bit():
    from dhc_ros.core.convergence import CONVERGENCE_LAWS, law_command
    assert CONVERGENCE_LAWS == ('p', 'scheduled')
    cfg = paper_cfg()
    mount = CameraMount(x=0.2, z=0.3, pitch=0.1, yaw=0.05)
    for pose in ((-4.0, -4.0, math.pi / 4), (1.9, 1.95, 0.01), (0.0, 1.0, -0.3)):
        h = euclidean_homography(SC.goal, pose, SC.plane)
        for m in (None, mount):
            assert law_command('p', h, cfg, m) == mounted_command(h, cfg, m)
            assert law_command('scheduled', h, cfg, m, CONV) == mounted_convergence_command(h, cfg, m, CONV)
        assert law_command('p', h, cfg, None, None, 0.1) == direct_command(h, cfg, 0.1)
    with pytest.raises(ValueError, match='convergence_law'):
        law_command('pid', np.eye(3), cfg)


@pytest.mark.parametrize('start', [SC.start, (0.0, -3.0, 0.6), (3.0, -1.0, 0.9), (-2.0, 0.0, 0.3)])
def test_minimum_time_bound_is_the_derivations_and_no_law_beats_it(start):
    from dhc_ros.core.convergence import minimum_time_bound
    lim = Limits()
    bound = minimum_time_bound(start, SC.goal, lim)
    expected = lower_bound_time(start, SC.goal, lim.vx_max, lim.wz_max)
    yaw = abs(wrap_angle(start[2] - SC.goal[2])) / lim.wz_max
    assert bound == pytest.approx(max(expected, yaw), rel=1e-12)
    to_le = minimum_time_bound(start, SC.goal, lim, L_E)
    assert to_le < bound
    # The fastest laws we have, noise free, to within l_e: none beats the bound to l_e.
    for cfg, lw in ((paper_cfg(c1=-10.0, c2=-10.0, keep_direction=True), None),
                    (paper_cfg(), law(ConvergenceConfig(gain_far=30.0)))):
        res = run_analytic(SC.goal, start, SC.plane, cfg, dt=DT, t_max=60.0, law=lw)
        assert res.reached and res.time >= to_le - DT


def test_minimum_time_bound_near_the_goal_and_with_unequal_limits():
    from dhc_ros.core.convergence import minimum_time_bound
    lim = Limits()
    # 0.1 m straight ahead on a body diagonal: sqrt(2) 0.5 m/s at once.
    assert minimum_time_bound((0.0, 0.0, 0.0), (0.1, 0.1, 0.0), lim) == pytest.approx(
        math.hypot(0.1, 0.1) / (math.sqrt(2) * 0.5))
    # Along the body x axis (delta0 = pi/4) and short: the turn is not over when it arrives.
    t = minimum_time_bound((0.0, 0.0, 0.0), (0.1, 0.0, 0.0), lim)
    assert 0.1 / (math.sqrt(2) * 0.5) < t < 0.1 / 0.5
    assert minimum_time_bound((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), lim) == pytest.approx(2.0)  # yaw alone
    with pytest.raises(ValueError, match='vx_max == vy_max'):
        minimum_time_bound(SC.start, SC.goal, Limits(0.5, 0.3, 0.5))


def test_the_stability_argument_in_docs_controller_names_tests_that_exist():
    from pathlib import Path
    text = (Path(__file__).resolve().parents[2] / 'docs' / 'controller.md').read_text()
    section = text.split('### Why it converges for the n errors condition (17) allows')[1].split('\n## ')[0]
    import re
    named = set(re.findall(r'`(test_\w+)`', section))
    assert len(named) >= 8
    assert named <= set(globals()), named - set(globals())
