import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.control import (
    SOLUTIONS,
    ZERO,
    Command,
    ControllerConfig,
    GoalDetector,
    _denominators,
    check_homography,
    direct_command,
    law_twist,
    mounted_command,
    select_solution,
    solutions,
)
from dhc_ros.core.homography import (
    Plane,
    euclidean_homography,
    planar_motion_residual,
    plane_in_camera,
    wrap_angle,
)
from dhc_ros.core.law_sim import run_analytic
from dhc_ros.core.paper import L_E
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.core.vehicle import Limits, saturate, saturate_twist

SC = paper_scenario()
N_TRUE, D_TRUE = plane_in_camera(SC.plane, SC.goal)
# Time limit for every closed-loop test: from 12.7 m away at 0.5 m/s saturation the vehicle needs
# about 25 s (17.5 s from the paper's start pose); 90 s leaves room for the slowest start poses.
T_MAX = 90.0

normals = st.tuples(st.floats(-1, 1), st.floats(0.05, 1)).map(lambda v: (v[0], 0.0, v[1]))
delta_h = st.lists(st.floats(-2, 2), min_size=9, max_size=9).map(lambda v: np.array(v).reshape(3, 3))


def reduced_jacobian_rows(n, d, alpha):
    """Eq. (9) in (dt1/dt, dt3/dt, dalpha/dt) for the rows h11, h13, h31, h33."""
    n1, n3 = n[0], n[2]
    sa, ca = math.sin(alpha), math.cos(alpha)
    return {
        (0, 0): np.array([n1 / d, 0.0, -sa]),
        (0, 2): np.array([n3 / d, 0.0, ca]),
        (2, 0): np.array([0.0, n1 / d, -ca]),
        (2, 2): np.array([0.0, n3 / d, -sa]),
    }


USES = {'I': [(0, 0), (0, 2), (2, 2)], 'II': [(0, 0), (0, 2), (2, 0)],
        'III': [(0, 0), (2, 0), (2, 2)], 'IV': [(0, 2), (2, 0), (2, 2)]}  # Eq. (10) headings


@settings(max_examples=300, deadline=None)
@given(n=normals, d=st.floats(0.2, 10), alpha=st.floats(-1.5, 1.5), dh=delta_h)
def test_each_solution_inverts_the_reduced_jacobian(n, d, alpha, dh):
    h = np.eye(3) + dh
    sols = solutions(h, n, d, alpha)
    rows = reduced_jacobian_rows(n, d, alpha)
    dens = _denominators(n, alpha)
    for name in SOLUTIONS:
        if min(abs(v) for v in dens[name]) < 1e-2:
            continue  # too close to singular to compare in floating point
        x = np.array(sols[name])
        for ij in USES[name]:
            assert rows[ij] @ x == pytest.approx(dh[ij], abs=1e-6 * (1 + np.abs(x).max()))


@settings(max_examples=200, deadline=None)
@given(n=normals, d=st.floats(0.2, 10), a=st.floats(-1.5, 1.5), dh=delta_h)
def test_solutions_equal_the_printed_eq10(n, d, a, dh):
    """The regrouped expressions are the paper's (its v_x = dt3/dt, its v_y = -dt1/dt)."""
    n1, n3 = n[0], n[2]
    h11, h13, h31, h33 = dh[0, 0], dh[0, 2], dh[2, 0], dh[2, 2]
    s, c = math.sin(a), math.cos(a)
    da, db = n1 * c + n3 * s, n3 * c - n1 * s
    if min(abs(da), abs(db), abs(n1), abs(n3)) < 1e-2:
        return
    paper = {
        'I': ((d * (h13 * n1 * s + h33 * n1 * c) - d * n3 * (h11 * s - h33 * s)) / (n3 * da),
              -d * (h11 * c + h13 * s) / da, (-h11 * n3 + h13 * n1) / da),
        'II': ((d * (h31 * n3 * s - h11 * n3 * c) + d * n1 * (h13 * c + h31 * c)) / (n1 * da),
               -d * (h11 * c + h13 * s) / da, (-h11 * n3 + h13 * n1) / da),
        'III': (d * (h33 * c - h31 * s) / db,
                (d * (h31 * n3 * s - h11 * n3 * c) + d * n1 * (h11 * s - h33 * s)) / (n1 * db),
                (-h31 * n3 + h33 * n1) / db),
        'IV': (d * (h33 * c - h31 * s) / db,
               (d * (h13 * n1 * s + h33 * n1 * c) - d * n3 * (h13 * c + h31 * c)) / (n3 * db),
               (-h31 * n3 + h33 * n1) / db),
    }
    sols = solutions(np.eye(3) + dh, n, d, a)
    for name, (vx_p, vy_p, w_p) in paper.items():
        t1, t3, w = sols[name]
        assert_allclose([t3, -t1, w], [vx_p, vy_p, w_p], rtol=1e-9, atol=1e-9)


@settings(max_examples=300, deadline=None)
@given(n=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)), alpha=st.floats(-3.2, 3.2),
       policy=st.sampled_from(['auto', 'fused', *SOLUTIONS]), floor=st.floats(0.01, 0.5))
def test_selection_never_divides_by_a_near_zero_denominator(n, alpha, policy, floor):
    norm = math.sqrt(sum(v * v for v in n))
    if norm < 1e-6:
        return
    dens = _denominators(n, alpha)
    for name in select_solution(n, alpha, policy, floor):
        assert min(abs(v) for v in dens[name]) >= floor * norm


def test_auto_prefers_the_theorem1_family_and_falls_back():
    n = (-math.sqrt(0.5), 0.0, math.sqrt(0.5))
    assert select_solution(n, 0.0, 'auto', 0.05) == ('IV',)  # the paper's Eq. (11) choice
    assert select_solution((-0.9, 0.0, 0.3), 0.0, 'auto', 0.05) == ('III',)
    # alpha_s where III/IV's denominator n3 cos - n1 sin vanishes: only I/II remain.
    a = math.atan2(n[2], n[0])  # gamma; sin(gamma - a) = 0
    assert select_solution(n, a, 'auto', 0.05)[0] in ('I', 'II')
    assert set(select_solution(n, 0.0, 'fused', 0.05)) == set(SOLUTIONS)


def start_poses(count, seed=1):
    """Start poses in front of the wall that satisfy the visibility condition (17)."""
    rng = np.random.default_rng(seed)
    gamma = math.atan2(N_TRUE[2], N_TRUE[0])
    poses = []
    while len(poses) < count:
        x, y = rng.uniform(-6.0, 6.0, 2)
        if x + y > 7.0 or math.hypot(x - SC.goal[0], y - SC.goal[1]) < 0.5:
            continue  # keep >= 2 m from the wall
        alpha = rng.uniform(gamma - math.pi + 0.35, gamma - 0.35)  # 0 < gamma - alpha < pi
        poses.append((x, y, alpha))
    return poses


def test_paper_scenario_converges():
    res = run_analytic(SC.goal, SC.start, SC.plane, ControllerConfig(), t_max=T_MAX)
    assert res.reached, res.final_error
    assert np.linalg.norm(res.final_error) < L_E
    assert res.time < 30.0
    # Saturation is active on the way: the limits are honoured.
    assert np.all(np.abs(res.commands) <= Limits().as_array() + 1e-12)
    assert np.any(np.isclose(np.abs(res.commands[:, 0]), Limits().vx_max))


@pytest.mark.parametrize('start', start_poses(20))
def test_converges_from_visible_start_poses(start):
    res = run_analytic(SC.goal, start, SC.plane, ControllerConfig(), t_max=T_MAX)
    assert res.reached, (start, res.final_error)


def test_converges_with_normal_error_06_14():
    rng = np.random.default_rng(7)
    for start in [SC.start, *start_poses(8, seed=3)]:
        f1, f3 = rng.uniform(0.6, 1.4, 2)
        cfg = ControllerConfig(n=(N_TRUE[0] * f1, 0.0, N_TRUE[2] * f3), d=D_TRUE)
        res = run_analytic(SC.goal, start, SC.plane, cfg, t_max=T_MAX)
        assert res.reached, (start, f1, f3, res.final_error)


def test_converges_up_to_scale_with_d_one():
    res = run_analytic(SC.goal, SC.start, SC.plane, ControllerConfig(d=1.0), t_max=T_MAX)
    assert res.reached, res.final_error


def verbatim_eq8_law(c1):
    """Eq. (10) mapped to the vehicle with the paper's Eq. (8) signs (v_x = dt3, v_y = -dt1)."""
    def law(h, cfg):
        t1, t3, w = solutions(h, cfg.n, cfg.d, 0.0)['IV']
        return Command(c1 * t3, -c1 * t1, cfg.c2 * w, 'IV', False)
    return law


def test_sign_trap_paper_eq8_needs_positive_c1():
    """PAPER-NOTES' sign trap, shown: with the paper's Eq. (8), c1 < 0 diverges, c1 > 0 converges."""
    start = (0.0, 0.5, 0.2)
    bad = run_analytic(SC.goal, start, SC.plane, ControllerConfig(), t_max=20.0, law=verbatim_eq8_law(-0.5))
    assert not bad.reached
    assert np.linalg.norm(bad.final_error[:2]) > 2.0 * math.hypot(start[0] - 2.0, start[1] - 2.0)
    good = run_analytic(SC.goal, start, SC.plane, ControllerConfig(), t_max=T_MAX, law=verbatim_eq8_law(0.5))
    assert good.reached


@settings(max_examples=300, deadline=None)
@given(h=st.lists(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e12, max_value=1e12),
                  min_size=9, max_size=9).map(lambda v: np.array(v).reshape(3, 3)),
       policy=st.sampled_from(['auto', 'fused', 'IV']), alpha_mode=st.sampled_from(['zero', 'estimated']),
       keep=st.booleans())
def test_any_finite_h_gives_a_finite_saturated_command(h, policy, alpha_mode, keep):
    cfg = ControllerConfig(policy=policy, alpha_mode=alpha_mode, keep_direction=keep)
    u = direct_command(h, cfg).as_array()
    assert np.all(np.isfinite(u))
    assert np.all(np.abs(u) <= cfg.limits.as_array() + 1e-12)


@pytest.mark.parametrize('bad', [np.nan, np.inf, -np.inf])
def test_non_finite_h_gives_zero(bad):
    h = np.eye(3)
    h[2, 2] = bad
    assert direct_command(h, ControllerConfig()) == ZERO
    assert check_homography(h) is not None


def test_keep_direction_scales_translation_together():
    h = euclidean_homography(SC.goal, SC.start, SC.plane)
    raw = direct_command(h, ControllerConfig(limits=Limits(1e3, 1e3, 1e3)))
    kept = direct_command(h, ControllerConfig(keep_direction=True))
    assert kept.saturated
    assert math.atan2(kept.vy, kept.vx) == pytest.approx(math.atan2(raw.vy, raw.vx))
    assert max(abs(kept.vx), abs(kept.vy)) == pytest.approx(0.5)


@pytest.mark.parametrize('field, value, word', [
    ('c1', 0.5, 'c1'), ('c2', 0.0, 'c2'), ('d', 0.0, 'd must'), ('d', math.nan, 'd must be finite'),
    ('n', (0.0, 0.0, 0.0), 'n must not be the zero'), ('n', (0.0, 1.0, 0.0), 'n\\[2\\]'),
    ('n', (1.0, 0.0, -1.0), 'n\\[2\\]'), ('n', (math.nan, 0.0, 1.0), 'finite'),
    ('policy', 'V', 'policy'), ('alpha_mode', 'gps', 'alpha_mode'),
    ('n', (0.0, 0.0, 1.0), None),
])
def test_config_validation_names_the_parameter(field, value, word):
    if word is None:
        ControllerConfig(**{field: value})  # frontal wall: valid
        return
    with pytest.raises(ValueError, match=word):
        ControllerConfig(**{field: value})


def test_named_policy_refused_when_its_denominator_vanishes():
    # Frontal wall n = e3: n1 = 0, so II and III divide by zero.
    with pytest.raises(ValueError, match="policy 'III'"):
        ControllerConfig(n=(0.0, 0.0, 1.0), policy='III')


def test_check_homography_reasons():
    assert check_homography(np.eye(3)) is None
    assert 'shape' in check_homography(np.eye(2))
    assert 'singular' in check_homography(np.diag([1.0, 1.0, 0.0]))
    off = np.eye(3)
    off[1] = [0.5, 1.0, 0.3]
    assert 'planar' in check_homography(off)


def test_goal_detector_needs_consecutive_updates():
    det = GoalDetector(tolerance=0.02, consecutive=3)
    near = np.eye(3) + 0.001
    assert not det.update(near) and not det.update(near)
    assert det.update(near)
    assert not det.update(np.eye(3) * 1.5)  # one far update breaks the streak
    assert not det.update(near)
    with pytest.raises(ValueError):
        GoalDetector(tolerance=0.0)


def test_yaw_wraps():
    assert wrap_angle(3 * math.pi) == pytest.approx(-math.pi)


@pytest.mark.parametrize('pose', [(1.0, 1.5, 0.3), (-2.0, 0.0, -0.4), (0.5, -1.0, 0.9)])
@pytest.mark.parametrize('plane', [SC.plane, Plane.from_coefficients(1.0, 0.4, -8.0)])
def test_estimated_alpha_equals_the_true_yaw(pose, plane):
    h = euclidean_homography(SC.goal, pose, plane)
    n, d = plane_in_camera(plane, SC.goal)
    wide = Limits(1e3, 1e3, 1e3)  # no saturation: compare the law itself
    cfg = ControllerConfig(n=tuple(n), d=d, limits=wide)
    est = direct_command(h, ControllerConfig(n=tuple(n), d=d, limits=wide, alpha_mode='estimated'))
    true = direct_command(h, cfg, alpha_s=pose[2] - SC.goal[2])
    assert_allclose(est.as_array(), true.as_array(), rtol=1e-9, atol=1e-12)
    assert np.linalg.norm(est.as_array() - direct_command(h, cfg).as_array()) > 0.05


def test_goal_detector_tolerance_is_strict_and_reset_forgets():
    det = GoalDetector(tolerance=0.1, consecutive=2)
    at = np.eye(3)
    at[0, 2] = 0.1  # ||H - I|| exactly the tolerance: not below it
    assert not det.update(at) and not det.update(at)
    near = np.eye(3)
    near[0, 2] = 0.05
    det.update(near)
    det.reset()
    assert not det.update(near) and det.update(near) and det.reached


# -- each gain, each policy, saturation, the mount, the input gate: what users rely on ---------------

WIDE = Limits(1e3, 1e3, 1e3)  # no saturation: the law itself
H_OFF = euclidean_homography(SC.goal, (0.5, 1.0, 0.3), SC.plane)  # translated and turned


def test_each_gain_acts_on_its_own_axis_with_its_own_value():
    t1, t3, w = solutions(H_OFF, N_TRUE, D_TRUE, 0.0)['IV']
    assert min(abs(t1), abs(t3), abs(w)) > 0.1
    cmd = direct_command(H_OFF, ControllerConfig(c1=-0.3, c2=-0.8, n=tuple(N_TRUE), d=D_TRUE, limits=WIDE))
    # Corrected Eq. (8) with C = diag(c1, c1, c2): vx = -c1 dt3, vy = c1 dt1, wz = c2 dalpha.
    assert (cmd.vx, cmd.vy, cmd.wz) == pytest.approx((0.3 * t3, -0.3 * t1, -0.8 * w), rel=1e-12)
    # c1 moves the translation only, c2 the yaw rate only.
    c1_twice = direct_command(H_OFF, ControllerConfig(c1=-0.6, c2=-0.8, n=tuple(N_TRUE), d=D_TRUE,
                                                      limits=WIDE))
    c2_half = direct_command(H_OFF, ControllerConfig(c1=-0.3, c2=-0.4, n=tuple(N_TRUE), d=D_TRUE,
                                                     limits=WIDE))
    assert (c1_twice.vx, c1_twice.vy, c1_twice.wz) == pytest.approx((2 * cmd.vx, 2 * cmd.vy, cmd.wz),
                                                                    rel=1e-12)
    assert (c2_half.vx, c2_half.vy, c2_half.wz) == pytest.approx((cmd.vx, cmd.vy, cmd.wz / 2), rel=1e-12)


def test_zero_gains_are_refused():
    for name in ('c1', 'c2'):
        for value in (0.0, -0.0, 1e-9):
            with pytest.raises(ValueError, match=f'^{name} must be < 0'):
                ControllerConfig(**{name: value})
        ControllerConfig(**{name: -1e-9})  # any negative gain is valid


def _poses(count, seed):
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-4, 3), rng.uniform(-4, 3), rng.uniform(-0.6, 0.6)) for _ in range(count)]


@pytest.mark.parametrize('limits', [Limits(), Limits(0.05, 0.2, 0.01), Limits(2.0, 0.01, 3.0), WIDE])
def test_saturation_never_enlarges_a_command_and_keeps_its_direction(limits):
    poses = _poses(30, 11) + [(1.95, 2.02, 0.01), (2.0, 1.99, -0.02)]  # and two near the goal
    for pose in poses:
        h = euclidean_homography(SC.goal, pose, SC.plane)
        for keep in (False, True):
            cfg = ControllerConfig(limits=limits, keep_direction=keep)
            (rvx, rvy, rwz), _ = law_twist(h, cfg)
            cmd = direct_command(h, cfg)
            for raw, out, lim in ((rvx, cmd.vx, limits.vx_max), (rvy, cmd.vy, limits.vy_max),
                                  (rwz, cmd.wz, limits.wz_max)):
                assert abs(out) <= min(abs(raw), lim) + 1e-15  # never larger, never beyond the limit
                assert out * raw >= 0.0  # never reversed
                if abs(raw) <= lim and not keep:
                    assert out == raw  # within its limit: untouched
            if keep:
                # One factor in ]0, 1] for vx and vy: the translation keeps its direction exactly.
                s = max(abs(rvx) / limits.vx_max, abs(rvy) / limits.vy_max, 1.0)
                assert (cmd.vx, cmd.vy) == pytest.approx((rvx / s, rvy / s), rel=1e-12, abs=0.0)
                if s == 1.0:
                    assert (cmd.vx, cmd.vy) == (rvx, rvy)  # a small command is never scaled up
            assert cmd.saturated == ((cmd.vx, cmd.vy, cmd.wz) != (rvx, rvy, rwz))


def test_a_small_command_is_not_scaled_up_to_the_limit():
    near = euclidean_homography(SC.goal, (1.9, 2.05, 0.02), SC.plane)
    for keep in (False, True):
        cfg = ControllerConfig(keep_direction=keep)
        raw, _ = law_twist(near, cfg)
        assert max(abs(v) for v in raw) < 0.2
        assert direct_command(near, cfg).as_array().tolist() == list(raw)
    lim = Limits(0.5, 0.5, 0.5)
    assert saturate_twist(0.1, -0.05, 0.2, lim, keep_direction=True) == (0.1, -0.05, 0.2)
    assert saturate_twist(2.0, 0.1, -3.0, lim) == (0.5, 0.1, -0.5)  # default: each axis on its own
    assert saturate_twist(2.0, 1.0, -3.0, lim, True) == pytest.approx((0.5, 0.25, -0.5))


def test_config_takes_any_sequence_for_n_and_names_bad_values_first():
    cfg = ControllerConfig(n=np.array([-1.0, 0.0, 1.0]))
    assert cfg.n == (-1.0, 0.0, 1.0) and all(type(v) is float for v in cfg.n)
    assert ControllerConfig(n=[-1, 0, 1]).n == (-1.0, 0.0, 1.0)
    for bad in (None, ('a', 'b', 'c'), 3.0):
        with pytest.raises(ValueError, match='^n must be three finite numbers'):
            ControllerConfig(n=bad)
    with pytest.raises(ValueError, match='^n must not be the zero vector$'):
        ControllerConfig(n=(0.0, 0.0, 0.0))
    for value in (0.0, 1.0, 1.5, -0.1, math.inf):
        with pytest.raises(ValueError, match='^min_denominator must'):
            ControllerConfig(min_denominator=value)
    assert ControllerConfig(n=(0.0, 0.0, 1.0), min_denominator=0.999).min_denominator == 0.999


def test_usable_solutions_depend_on_the_direction_of_n_only():
    # n need not be unit: the denominators are compared with min_denominator |n|.
    for scale in (0.1, 1.0, 10.0):
        n = (0.1 * scale, 0.0, 1.0 * scale)
        ControllerConfig(n=n, policy='III', min_denominator=0.09)  # n1 / |n| = 0.0995: usable
        with pytest.raises(ValueError, match="policy 'III'"):
            ControllerConfig(n=n, policy='III', min_denominator=0.1)
        assert select_solution(n, 0.0, 'III', 0.09) == ('III',)
        assert select_solution(n, 0.0, 'III', 0.1) == ()
    # A denominator exactly at min_denominator |n| is still usable ("below" is refused).
    n = (0.6, 0.0, 0.8)
    assert math.sqrt(sum(v * v for v in n)) == 1.0
    ControllerConfig(n=n, policy='III', min_denominator=0.6)
    assert select_solution(n, 0.0, 'III', 0.6) == ('III',)
    # Validation looks at alpha_s = 0: on a frontal wall I divides by n1 cos 0 + n3 sin 0 = 0.
    with pytest.raises(ValueError, match="policy 'I'"):
        ControllerConfig(n=(0.0, 0.0, 1.0), policy='I')


def test_selection_follows_alpha_s():
    n = tuple(N_TRUE)  # gamma = 3 pi / 4
    # alpha_s = pi / 4: cos(gamma - alpha_s) = 0, so I and II are not used.
    assert select_solution(n, math.pi / 4, 'fused', 0.05) == ('III', 'IV')
    assert select_solution(n, math.pi / 4, 'I', 0.05) == ()
    assert select_solution(n, math.pi / 4, 'IV', 0.05) == ('IV',)
    # alpha_s = gamma: sin(gamma - alpha_s) = 0, III and IV are not; auto falls back to the
    # I/II solution that divides by the larger of |n1|, |n3|.
    assert select_solution((-0.9, 0.0, 0.3), math.atan2(0.3, -0.9), 'auto', 0.05) == ('II',)
    assert select_solution((-0.3, 0.0, 0.9), math.atan2(0.9, -0.3), 'auto', 0.05) == ('I',)
    assert select_solution((-0.3, 0.0, 0.9), 0.0, 'auto', 0.05) == ('IV',)


def test_a_solution_that_divides_by_zero_is_none_and_the_others_are_finite():
    h = H_OFF
    frontal = solutions(h, (0.0, 0.0, 1.0), 3.0, 0.0)  # n1 = 0: II and III divide by it; I by n1 cos + n3 sin
    assert frontal['I'] is None and frontal['II'] is None and frontal['III'] is None
    assert all(math.isfinite(v) for v in frontal['IV'])
    side = solutions(h, (1.0, 0.0, 0.0), 3.0, 0.0)  # n3 = 0: I and IV divide by it, III and IV by n3 cos
    assert side == {'I': None, 'II': side['II'], 'III': None, 'IV': None}
    assert all(math.isfinite(v) for v in side['II'])
    # At alpha_s != 0 the shared denominators no longer vanish: still None, never a division by zero.
    turned = solutions(h, (0.0, 0.0, 1.0), 3.0, 0.3)
    assert turned['II'] is None and turned['III'] is None
    assert all(math.isfinite(v) for v in turned['I'] + turned['IV'])
    turned = solutions(h, (1.0, 0.0, 0.0), 3.0, 0.3)
    assert turned['I'] is None and turned['IV'] is None
    assert all(math.isfinite(v) for v in turned['II'] + turned['III'])
    both = solutions(h, (1.0, 0.0, 1.0), 3.0, 0.0)  # n1 = n3 = 1: every solution exists
    assert all(s is not None and all(math.isfinite(v) for v in s) for s in both.values())


def _expected(h, cfg, names, alpha_s=0.0):
    sols = solutions(h, cfg.n, cfg.d, alpha_s)
    t1, t3, w = (sum(sols[s][i] for s in names) / len(names) for i in range(3))
    return -cfg.c1 * t3, cfg.c1 * t1, cfg.c2 * w


@pytest.mark.parametrize('policy, names', [('I', ['I']), ('II', ['II']), ('III', ['III']), ('IV', ['IV']),
                                           ('auto', ['IV']), ('fused', ['I', 'II', 'III', 'IV'])])
def test_each_policy_drives_with_its_solutions(policy, names):
    cfg = ControllerConfig(policy=policy, limits=WIDE)
    cmd = direct_command(H_OFF, cfg)
    assert cmd.solution == '+'.join(names)
    assert (cmd.vx, cmd.vy, cmd.wz) == pytest.approx(_expected(H_OFF, cfg, names), rel=1e-12)
    assert law_twist(H_OFF, cfg) == ((cmd.vx, cmd.vy, cmd.wz), cmd.solution)


def test_fused_averages_the_usable_solutions_only():
    cfg = ControllerConfig(policy='fused', limits=WIDE)
    cmd = direct_command(H_OFF, cfg, alpha_s=math.pi / 4)  # I and II unusable there
    assert cmd.solution == 'III+IV'
    assert (cmd.vx, cmd.vy, cmd.wz) == pytest.approx(_expected(H_OFF, cfg, ['III', 'IV'], math.pi / 4),
                                                     rel=1e-12)


def test_alpha_mode_zero_uses_alpha_s_zero():
    cfg = ControllerConfig(limits=WIDE)
    assert direct_command(H_OFF, cfg) == direct_command(H_OFF, cfg, alpha_s=0.0)
    assert direct_command(H_OFF, cfg) != direct_command(H_OFF, cfg, alpha_s=0.3)


def _overflowing(axis):
    """An H (finite) whose law twist overflows on one axis only (policy IV, the paper's n)."""
    h = np.eye(3)
    if axis == 'vy':
        h[0, 2] = 1e308  # dt1 = d h13 / n3 overflows; dt3 and dalpha stay finite
    else:
        h[2, 2] = 1e308  # dt3 = d h33 / n3 overflows; dalpha = n1 h33 / n3 = -1e308 is finite ...
        h[0, 2] = -1e308  # ... and h13 = cos(0) dalpha cancels it in dt1
    return h


@pytest.mark.parametrize('axis', ['vx', 'vy'])
def test_a_law_that_overflows_on_one_axis_gives_zero(axis):
    cfg = ControllerConfig(policy='IV')
    with np.errstate(over='ignore', invalid='ignore'):
        assert law_twist(_overflowing(axis), cfg) is None
        assert direct_command(_overflowing(axis), cfg) == ZERO
        assert mounted_command(_overflowing(axis), cfg, CameraMount(yaw=0.2)) == ZERO


def test_mounted_command_is_the_base_twist_of_the_law_saturated_afterwards():
    cfg = ControllerConfig(limits=Limits(0.5, 0.3, 0.4))
    for alpha_s in (None, 0.3):
        plain = direct_command(H_OFF, cfg, alpha_s)
        # No mount and the identity mount: direct_command, bit for bit (also alpha_s reaches the law).
        assert mounted_command(H_OFF, cfg, None, alpha_s) == plain
        assert mounted_command(H_OFF, cfg, CameraMount(), alpha_s) == plain
        for mount in (CameraMount(x=0.4, y=-0.2, yaw=0.3), CameraMount(yaw=-0.5), CameraMount(y=1.0)):
            law, name = law_twist(H_OFF, cfg, alpha_s)
            base = mount.camera_twist_to_base(law)
            expect = saturate_twist(*base.tolist(), cfg.limits)
            cmd = mounted_command(H_OFF, cfg, mount, alpha_s)
            assert (cmd.vx, cmd.vy, cmd.wz) == pytest.approx(expect, rel=1e-12, abs=1e-15)
            assert cmd.solution == name == plain.solution
            assert cmd.saturated == (expect != tuple(base.tolist()))
    turned = CameraMount(yaw=0.3)
    assert mounted_command(H_OFF, cfg, turned, 0.3) != mounted_command(H_OFF, cfg, turned)
    assert mounted_command(np.full((3, 3), np.nan), cfg, CameraMount(yaw=0.3)) == ZERO


@pytest.mark.parametrize('mount', [CameraMount(x=1.7e308), CameraMount(y=1.7e308)])
def test_a_mount_that_maps_the_law_to_a_non_finite_twist_gives_zero(mount):
    cfg = ControllerConfig(c2=-100.0)  # a yaw rate of several rad/s before saturation
    law, _ = law_twist(H_OFF, cfg)
    assert abs(law[2]) > 2.0
    with np.errstate(over='ignore'):
        assert not np.all(np.isfinite(mount.camera_twist_to_base(law)))
        assert mounted_command(H_OFF, cfg, mount) == ZERO


def test_the_input_gate_reasons_and_figures():
    assert check_homography(np.full((3, 3), np.nan)) == 'homography contains NaN or Inf'
    assert check_homography([[1, 0, 0], [0, 1, 0], [0, 0, None]]) == 'homography contains NaN or Inf'
    assert check_homography([[1, 0, 0], [0, 1, 0], [0, 0, 1]]) is None  # any array-like of numbers
    ill = check_homography(np.diag([100.0, 1.0, 1e-3]))  # condition 1e5
    assert ill == 'homography is singular or ill-conditioned (condition 1e+05 > 10000)'
    assert check_homography(np.diag([100.0, 1.0, 1e-3]), max_condition=1e6) is None
    # The default limit is 1e4, inclusive.
    assert check_homography(np.diag([1.0, 1.0, 1e-4])) is None
    assert check_homography(np.diag([1.0, 1.0, 1.0 / 10000.5])) is not None
    # A singular H is named so, with no numpy warning on the way.
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        assert check_homography(np.diag([1.0, 1.0, 0.0])) == \
            'homography is singular or ill-conditioned (condition inf > 10000)'
        assert check_homography(np.zeros((3, 3))) is not None


def test_the_planar_gate_reads_the_middle_row_of_the_normalized_h():
    # The scale of H does not matter: its middle row is compared after division by sigma_2.
    for scale in (1.0, 3.0, 0.2):
        assert check_homography(scale * H_OFF) is None
    row = np.eye(3)
    row[1] = [0.3, 1.0, 0.0]  # middle ROW off [0, 1, 0]: not planar motion
    assert check_homography(row).startswith('homography is inconsistent with planar motion')
    col = np.eye(3)
    col[0, 1], col[2, 1] = 0.3, -0.3  # middle COLUMN off, middle row exact: planar
    assert check_homography(col) is None
    last = np.eye(3)
    last[2] = [0.3, 0.0, 1.0]  # the last row is the law's business, not the gate's
    assert check_homography(last) is None
    # The limit is inclusive: an H exactly at it passes.
    r = planar_motion_residual(row / np.linalg.svd(row, compute_uv=False)[1])
    assert check_homography(row, max_planar_residual=r) is None
    assert check_homography(row, max_planar_residual=r * (1 - 1e-9)) is not None


def test_goal_detector_defaults_and_the_streak_restarts_from_zero():
    det = GoalDetector()  # ||H - I|| < 0.02 for 5 consecutive updates
    near, far = np.eye(3), np.eye(3)
    near[0, 2], far[0, 2] = 0.0199, 0.0201
    assert [det.update(near) for _ in range(5)] == [False] * 4 + [True]
    assert not det.update(far) and not det.reached
    det = GoalDetector(tolerance=0.1, consecutive=2)
    assert [det.update(np.eye(3)) for _ in range(2)] == [False, True]
    assert not det.update(np.eye(3) * 2.0)  # a far update: the streak starts again from zero
    assert not det.update(np.eye(3)) and det.update(np.eye(3))
    det = GoalDetector(tolerance=0.1, consecutive=1)  # one update is enough
    assert det.update(np.eye(3)) and det.reached
    for kwargs, word in ((dict(tolerance=0.0), '^goal tolerance must be finite and > 0'),
                         (dict(tolerance=math.nan), '^goal tolerance'),
                         (dict(consecutive=0), '^goal consecutive count must be >= 1')):
        with pytest.raises(ValueError, match=word):
            GoalDetector(**kwargs)


def test_limits_and_the_array_form_of_the_saturation():
    for name in ('vx_max', 'vy_max', 'wz_max'):
        for bad in (0.0, -0.5, math.inf, math.nan):
            with pytest.raises(ValueError, match=f'^{name} must be finite and > 0'):
                Limits(**{name: bad})
    lim = Limits(0.5, 0.3, 0.2)
    assert np.array_equal(saturate([1, -1, 0], lim), [0.5, -0.3, 0.0])  # any sequence of numbers
    assert np.array_equal(saturate((None, 0.1, 0.1), lim), np.zeros(3))  # unreadable: nothing unsafe
    assert np.array_equal(saturate((0.1, 0.1, math.inf), lim), np.zeros(3))
    with pytest.raises(ValueError, match=r'^a command is \(vx, vy, wz\), got shape \(2,\)$'):
        saturate((0.1, 0.1), lim)
