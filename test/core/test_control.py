import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from dhc_ros.core.control import (
    SOLUTIONS,
    ZERO,
    Command,
    ControllerConfig,
    GoalDetector,
    _denominators,
    check_homography,
    direct_command,
    select_solution,
    solutions,
)
from dhc_ros.core.homography import Plane, euclidean_homography, plane_in_camera, wrap_angle
from dhc_ros.core.law_sim import run_analytic
from dhc_ros.core.paper import L_E
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.core.vehicle import Limits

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
