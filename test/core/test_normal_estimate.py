"""The normal estimator: the derivation (docs/normal-estimation.md N1-N5) checked numerically,
accuracy against ground truth over random walls and pixel noise, refusal while ill-conditioned,
freezing near the goal."""

import math

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from dhc_ros.core.homography import Plane, euclidean_homography, plane_in_camera, relative_pose
from dhc_ros.core.normal_estimate import (
    EstimatorConfig,
    NormalEstimate,
    NormalEstimator,
    _circ,
    camera_position,
    camera_positions,
    false_normal,
    frame_line,
)
from dhc_ros.core.robust_fit import FitConfig, fit_homography
from dhc_ros.core.scenario import CAMERAS, Scenario, paper_scenario
from dhc_ros.experiments.feature_loop import FeatureCamera

FIT = FitConfig(method='usac_fast', reproj_threshold=5.0, refine=False)
# Accuracy bound asserted over the random walls below (docs/normal-estimation.md, "Accuracy"):
# once the estimator declares itself trustworthy its n is within this of the truth.
BOUND_DEG = 2.0


def _angle_deg(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return math.degrees(math.acos(min(1.0, abs(float(a @ b)) / np.linalg.norm(a) / np.linalg.norm(b))))


def _random_wall(rng):
    """A wall seen by the goal camera at (0, 0, 0): gamma in ]20, 160[ deg, d in [2, 6] m."""
    gamma = math.radians(rng.uniform(20.0, 160.0))
    d = rng.uniform(2.0, 6.0)
    # Goal camera at psi = 0: camera x = -world y, camera z = world x (homography.camera_rotation).
    n_w = np.array([math.sin(gamma), -math.cos(gamma)])  # world (x, y) of n = (cos g, 0, sin g)
    return Plane((float(n_w[0]), float(n_w[1]), 0.0), d), gamma, d


def test_one_frame_line_holds_the_true_normal_and_opencv_s_second_one():
    """(N1): the true w is on each frame's line; (N3): the other root is OpenCV's second normal."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        plane, gamma, d = _random_wall(rng)
        goal = (0.0, 0.0, 0.0)
        cur = (rng.uniform(-3, -0.5), rng.uniform(-2, 2), rng.uniform(-0.4, 0.4))
        if plane.signed_distance((cur[0], cur[1], 0.0)) * plane.signed_distance((0, 0, 0)) <= 0:
            continue
        h = euclidean_homography(goal, cur, plane)
        n, dd = plane_in_camera(plane, goal)
        assert dd == pytest.approx(d)
        p, b, _ = frame_line(h)
        w = np.array([math.cos(2 * gamma), math.sin(2 * gamma)])
        assert p + b @ w == pytest.approx(0.0, abs=1e-12)
        rot, t = relative_pose(goal, cur)
        c = -(rot.T @ t)[[0, 2]]
        # (N4): the camera's position from H and n, in units of d.
        np.testing.assert_allclose(camera_position(h, n), c / d, atol=1e-10)
        _, _, _, normals = cv2.decomposeHomographyMat(h, np.eye(3))
        front = [x.ravel() for x in normals if x.ravel()[2] > 0]
        assert min(_angle_deg(x, n) for x in front) < 1e-6
        assert min(_angle_deg(x, false_normal(n, c, d)) for x in front) < 1e-6


def _drive(cam: FeatureCamera, est: NormalEstimator, path, noise: float, rng):
    """Feed the estimator the fitted H along a path; returns the estimates and poses."""
    out = []
    for pose in path:
        uv, vis = cam.project(pose)
        if np.count_nonzero(vis) < 8:
            break
        fit = fit_homography(cam.goal_uv[vis], uv[vis] + rng.uniform(-noise, noise, (int(vis.sum()), 2)),
                             cam.K, FIT)
        if fit is None:
            continue
        out.append((est.update(fit.H, len(out), odom=pose), pose))
    return out


def _curved_path(start, goal, bend, steps=100):
    s = np.linspace(0.0, 0.9, steps)
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    side = np.array([-(goal - start)[1], (goal - start)[0], 0.0])
    side /= np.linalg.norm(side[:2])
    return [start + (goal - start) * si + side * bend * math.sin(math.pi * si) for si in s]


@pytest.mark.parametrize('noise', [0.1, 1.0, 2.0])
def test_accuracy_over_random_walls_and_noise(noise):
    rng = np.random.default_rng(int(noise * 10) + 7)
    trusted, worst, d_worst, d_end = 0, 0.0, 0.0, 0.0
    for _ in range(12):
        plane, gamma, d = _random_wall(rng)
        # Foot of the goal's perpendicular on the wall: the texture is centred there.
        n_w = np.array(plane.normal_w[:2])
        foot = n_w * d
        sc = Scenario(goal=(0.0, 0.0, 0.0), start=(0.0, 0.0, 0.0), plane_coefficients=(*n_w, -d),
                      wall_center=(foot[0], foot[1], 0.0), wall_size=(30.0, 8.0),
                      camera=CAMERAS['tum_freiburg1'])
        cam = FeatureCamera(sc, (61, 17))
        # Start 3-5 m back from the goal, off the normal line by 20-60 deg, yaw toward the goal.
        back = -n_w * rng.uniform(3.0, 5.0)
        ang = math.radians(rng.uniform(20.0, 60.0)) * rng.choice([-1, 1])
        ca, sa = math.cos(ang), math.sin(ang)
        p0 = np.array([ca * back[0] - sa * back[1], sa * back[0] + ca * back[1]])
        start = (p0[0], p0[1], 0.0)
        est = NormalEstimator()
        steps = _drive(cam, est, _curved_path(start, (0.0, 0.0, 0.0), 0.0), noise, rng)
        n_true, _ = plane_in_camera(sc.plane, sc.goal)
        for e, _pose in steps:
            if e.trustworthy:
                trusted += 1
                worst = max(worst, _angle_deg(e.n, n_true))
                if e.d_trustworthy:
                    d_worst = max(d_worst, abs(e.d / d - 1.0))
        d_end = max(d_end, abs(steps[-1][0].d / d - 1.0))
    assert trusted > 300, trusted  # it does become trustworthy on these paths
    assert worst < BOUND_DEG, worst
    # d: trusted once its relative std is below max_d_rel_std; 3 of those bound its error, and
    # after the whole approach (3-5 m of odometry) it is within 1 %.
    assert d_worst < 3 * EstimatorConfig().max_d_rel_std, d_worst
    assert d_end < 0.01, d_end


def test_refuses_while_the_view_has_not_changed():
    """Many frames from one pose (noise only): two normals fit equally, never trustworthy."""
    sc = paper_scenario()
    cam = FeatureCamera(sc, (33, 25))
    est = NormalEstimator()
    rng = np.random.default_rng(0)
    pose = (-2.0, -1.0, 0.3)
    steps = _drive(cam, est, [pose] * 300, 0.5, rng)
    assert len(steps) == 300
    assert not any(e.trustworthy for e, _ in steps)
    assert 'two normals fit' in steps[-1][0].reason


def test_refuses_along_the_normal_and_for_rotation_in_place():
    """Degenerate motions (N3): moving along the normal, and turning on the spot, resolve nothing."""
    sc = paper_scenario()
    est = NormalEstimator()
    start, goal = np.array(sc.start), np.array(sc.goal)
    for s in np.linspace(0.0, 0.8, 60):  # the paper's start lies on the goal's normal line
        e = est.update(euclidean_homography(sc.goal, start + (goal - start) * s, sc.plane), 0)
    assert not e.trustworthy
    est = NormalEstimator()
    for yaw in np.linspace(-0.3, 0.6, 60):
        e = est.update(euclidean_homography(sc.goal, (-1.0, -2.0, yaw), sc.plane), 0)
    assert not e.trustworthy


def test_freezes_near_the_goal_and_keeps_a_trusted_estimate():
    sc = paper_scenario()
    est = NormalEstimator()
    n_true, _ = sc.goal_normal()
    for pose in _curved_path(sc.start, sc.goal, 1.0):
        e = est.update(euclidean_homography(sc.goal, pose, sc.plane), 0)
    assert e.trustworthy
    frames = e.frames
    for k in range(50):  # near the goal: ||H^T H - I|| tiny whatever the yaw
        pose = (2.0 + 0.01 * math.sin(k), 2.0 - 0.01, 0.2 * math.cos(k))
        h = euclidean_homography(sc.goal, pose, sc.plane)
        _, _, par = frame_line(h)
        assert par < EstimatorConfig().min_parallax
        e = est.update(h + 0.01 * np.eye(3), 0)  # garbage that would move the fit if used
        assert e.frozen and e.frames == frames and e.trustworthy
    assert _angle_deg(e.n, n_true) < 1e-6


def test_bad_odometry_is_refused_without_changing_the_state():
    est = NormalEstimator()
    h = euclidean_homography((2, 2, 0), (0, 0, 0.2), paper_scenario().plane)
    with pytest.raises(ValueError, match='odometry'):
        est.update(h, 0, odom=(0.0, math.nan, 0.0))
    assert est.estimate.frames == 0


# -- the estimator's contract, piece by piece (fast: analytic homographies of the paper's scene) -----

SC = paper_scenario()
N_TRUE, D_TRUE = SC.goal_normal()


def _noisy(h, rng, sigma):
    return h + rng.normal(0.0, sigma, (3, 3)) if sigma else h


def _feed(est, path, rng=None, sigma=0.0, odom=True, odom_sigma=0.0):
    """Feed the analytic H along path (with noise on H and on the odometry); the estimates."""
    rng = rng or np.random.default_rng(0)
    out = []
    for k, pose in enumerate(path):
        h = _noisy(euclidean_homography(SC.goal, pose, SC.plane), rng, sigma)
        o = None
        if odom:
            o = np.asarray(pose, float) + np.r_[rng.normal(0.0, odom_sigma, 2), 0.0] if odom_sigma else pose
        out.append(est.update(h, k, odom=o))
    return out


def _j(frames, theta):
    """J(theta) = sum_k (p_k + b_k . w(theta))^2 over the frames with parallax (docs N2)."""
    lines = [frame_line(h) for h in frames]
    p = np.array([ln[0] for ln in lines if ln[2] >= EstimatorConfig().min_parallax])
    b = np.array([ln[1] for ln in lines if ln[2] >= EstimatorConfig().min_parallax])
    t = np.asarray(theta, float)
    f = p[:, None] + b[:, :1] * np.cos(t).reshape(1, -1) + b[:, 1:] * np.sin(t).reshape(1, -1)
    j = np.sum(f * f, axis=0)
    return float(j[0]) if t.ndim == 0 else j


def _theta(n):
    return 2.0 * math.atan2(n[2], n[0])


def test_config_is_validated_by_name():
    for name in ('max_std_deg', 'min_parallax', 'min_ambiguity_ratio', 'min_n3', 'residual_floor',
                 'min_displacement', 'max_d_rel_std'):
        for bad in (0.0, -1.0, math.nan, math.inf):
            with pytest.raises(ValueError, match=f'^{name} must be finite and > 0'):
                EstimatorConfig(**{name: bad})
    assert EstimatorConfig(min_frames=3).min_frames == 3
    with pytest.raises(ValueError, match=r'^min_frames must be >= 3 \(the fit has 2 unknowns\)'):
        EstimatorConfig(min_frames=2)
    assert EstimatorConfig(window=2).window == 2
    with pytest.raises(ValueError, match='^window must be >= 2'):
        EstimatorConfig(window=1)


def test_circular_distance():
    for a, b, expect in ((0.1, 2 * math.pi - 0.1, 0.2), (0.0, math.pi, math.pi),
                         (3.0, -3.0, 2 * math.pi - 6.0),
                         (1.0, 1.0, 0.0), (7.0, 0.5, 6.5 - 2 * math.pi), (-2.0, 2.5, 2 * math.pi - 4.5)):
        assert _circ(a, b) == pytest.approx(expect, abs=1e-12)
        assert _circ(b, a) == pytest.approx(expect, abs=1e-12)


def test_homographies_are_checked():
    with pytest.raises(ValueError, match=r'^homography must have shape \(3, 3\), got \(2, 2\)$'):
        frame_line(np.eye(2))
    for bad in (np.full((3, 3), math.nan), [[1, 0, 0], [0, 1, 0], [0, 0, None]]):
        with pytest.raises(ValueError, match='^homography must be finite$'):
            frame_line(bad)
        with pytest.raises(ValueError, match='^homography must be finite$'):
            NormalEstimator().update(bad, 0)
    with pytest.raises(ValueError, match='^odometry pose must be three finite numbers'):
        NormalEstimator().update(np.eye(3), 0, odom=(0.0, None, 0.0))


def test_the_false_normal_is_a_unit_vector_facing_the_goal_camera():
    rng = np.random.default_rng(1)
    for _ in range(40):
        g = rng.uniform(0.2, math.pi - 0.2)
        n = (math.cos(g), 0.0, math.sin(g))
        c = rng.uniform(-3.0, 3.0, 2)
        d = rng.uniform(1.0, 5.0)
        f = false_normal(n, c, d)
        assert np.all(np.isfinite(f)) and np.linalg.norm(f) == pytest.approx(1.0) and f[1] == 0.0
        assert f[2] >= 0.0
        v = 2.0 * d * c / (c @ c) - np.array([n[0], n[2]])  # docs (N3): parallel to 2 d c / |c|^2 - n
        assert abs(v[0] * f[2] - v[1] * f[0]) < 1e-9 * np.linalg.norm(v)
    # One whose direction must be turned over to face the camera.
    f = false_normal((0.0, 0.0, 1.0), (0.0, 0.1), 1.0)  # 2 d c / |c|^2 - n = (0, 19): already facing
    assert_allclose(f, [0.0, 0.0, 1.0], atol=1e-12)
    f = false_normal((0.0, 0.0, 1.0), (0.0, 4.0), 1.0)  # (0, -0.5): turned over
    assert_allclose(f, [0.0, 0.0, 1.0], atol=1e-12)


def test_camera_position_needs_an_h_consistent_with_n_and_only_its_direction():
    h = euclidean_homography(SC.goal, (0.0, 1.0, 0.3), SC.plane)
    c = camera_position(h, N_TRUE)
    assert c is not None and np.all(np.isfinite(c))
    assert_allclose(camera_position(h, 3.0 * N_TRUE), c, atol=1e-12)
    assert camera_position(3.0 * h, N_TRUE) is None  # |A v| = 3: no rotation fits
    # A scale error of a few percent (noise on sigma_2) still gives a rotation R2: c moves little.
    off = camera_position(1.03 * h, N_TRUE)
    assert off is not None and np.linalg.norm(off - c) < 0.1 * np.linalg.norm(c)


def test_camera_positions_refuse_blocks_whose_av_is_out_of_half_to_two():
    n = (0.0, 0.0, 1.0)  # v = (-1, 0): |A v| is the scale of A = s I exactly
    scales = [0.3, 0.5, 0.51, 1.0, 1.5, 1.99, 2.0, 2.5]
    c = camera_positions(np.array([s * np.eye(2) for s in scales]), n)
    finite = [bool(np.all(np.isfinite(row))) for row in c]
    assert finite == [False, False, True, True, True, True, False, False]
    # With R2 = I and A = s I: tau = (s - 1) n, c = -tau.
    assert_allclose(c[3], [0.0, 0.0], atol=1e-15)
    assert_allclose(c[4], [0.0, -0.5], atol=1e-12)


def test_a_fresh_estimator_and_its_first_frames():
    est = NormalEstimator()
    assert est.last_ns is None
    assert est.estimate == NormalEstimate(None, math.inf, False, None, math.inf, False, 0, False,
                                          'no homography yet')
    path = _curved_path(SC.start, SC.goal, 1.0, steps=30)
    e1 = est.update(euclidean_homography(SC.goal, path[0], SC.plane), 123, odom=path[0])
    assert est.last_ns == 123
    assert e1 == NormalEstimate(None, math.inf, False, None, math.inf, False, 1, False,
                                '1 frames with parallax (need 10)')
    e2 = est.update(euclidean_homography(SC.goal, path[5], SC.plane), 124, odom=path[5])
    assert e2.n is not None and e2.frames == 2 and not e2.trustworthy  # a fit, not yet trusted
    assert e2.reason == '2 frames with parallax (need 10)'
    assert e2.d is None and e2.d_rel_std == math.inf and e2.d_trustworthy is False
    est.reset()
    assert est.estimate.frames == 0 and est.last_ns is None


def _resolve(est, sigma=0.0, seed=0, steps=60, odom=True):
    return _feed(est, _curved_path(SC.start, SC.goal, 1.0, steps=steps), np.random.default_rng(seed), sigma,
                 odom=odom)


def test_a_trusted_estimate_and_its_fields():
    est = NormalEstimator()
    out = _resolve(est, sigma=1e-4)
    e = out[-1]
    assert e.trustworthy and e.reason == '' and not e.frozen
    assert isinstance(e.n_std_deg, float) and 0.0 < e.n_std_deg < EstimatorConfig().max_std_deg
    assert e.frames == len(out) and isinstance(e.frames, int)
    assert isinstance(e.ambiguity_ratio, float) and e.ambiguity_ratio > EstimatorConfig().min_ambiguity_ratio
    assert _angle_deg(e.n, N_TRUE) < 0.5
    assert e.d_trustworthy is True and e.d == pytest.approx(D_TRUE, rel=1e-3)
    assert isinstance(e.d_rel_std, float) and 0.0 < e.d_rel_std <= EstimatorConfig().max_d_rel_std
    # Every estimate: d only with a trusted n, and trusted only when there is a d.
    for x in out:
        if not x.trustworthy:
            assert x.d is None and x.d_trustworthy is False
        if x.d is None:
            assert x.d_trustworthy is False and x.d_rel_std == math.inf


def _minima(frames):
    """The local minima (theta, J) of J on the circle, refined (independent of the estimator's search)."""
    grid = np.linspace(0.0, 2 * math.pi, 4000, endpoint=False)
    jg = _j(frames, grid)
    out = []
    for i in np.nonzero((jg <= np.roll(jg, 1)) & (jg < np.roll(jg, -1)))[0]:
        t = grid[i] + np.linspace(-1.0, 1.0, 20001) * (2 * math.pi / 4000)
        jt = _j(frames, t)
        out.append((float(t[np.argmin(jt)]) % (2 * math.pi), float(jt.min())))
    return sorted(out, key=lambda m: m[1])


def test_the_angular_std_and_the_ambiguity_ratio_follow_the_fit():
    """docs (N2): var(theta) = 2 s^2 / J'', s^2 = J_min / (k - 1) floored; ratio (J2 - J1) / max(J1, k s^2)"""
    cfg = EstimatorConfig()
    rng = np.random.default_rng(9)
    frames = [_noisy(euclidean_homography(SC.goal, p, SC.plane), rng, 1e-3) for p in _view_then_path()]
    est = NormalEstimator()
    seen = set()
    for k, h in enumerate(frames, 1):
        trusted_before = any(x[0] for x in seen)
        e = est.update(h, k)
        seen.add((e.trustworthy, math.isfinite(e.ambiguity_ratio), e.reason.startswith('two normals')))
        if k not in (2, 3, 6, 11, 14, 17, 30):
            continue
        th = _theta(e.n)
        j1 = _j(frames[:k], th)
        eps = 1e-4
        curv = (_j(frames[:k], th + eps) - 2 * j1 + _j(frames[:k], th - eps)) / eps ** 2
        s2 = max(j1 / (k - 1), cfg.residual_floor ** 2)
        std = math.degrees(0.5 * math.sqrt(2.0 * s2 / curv))
        minima = _minima(frames[:k])
        assert _circ(minima[0][0], th) < 1e-6 or est._locked is not None
        if len(minima) > 1 and est._locked is None:
            ratio = (minima[1][1] - j1) / max(j1, k * s2)
            assert e.ambiguity_ratio == pytest.approx(ratio, rel=1e-3)
        if not trusted_before and e.ambiguity_ratio < cfg.min_ambiguity_ratio:  # still ambiguous
            sep = math.degrees(0.5 * _circ(minima[0][0], minima[1][0]))
            assert e.n_std_deg == pytest.approx(max(std, 0.5 * sep), rel=1e-3)
        else:
            assert e.n_std_deg == pytest.approx(std, rel=1e-3)
    assert {(False, True, True), (True, True, False)} <= seen  # ambiguous, then resolved


def _view_then_path():
    """Eight frames from one view, then a curved approach: ambiguous first, resolved on the way."""
    start = (-2.0, -1.0, 0.3)
    return [start] * 8 + _curved_path(start, SC.goal, 1.0, steps=40)


def _ambiguous_frames():
    """Frames from one view (noise only): the true and the false normal fit almost equally."""
    rng = np.random.default_rng(6)
    h = euclidean_homography(SC.goal, (-2.0, -1.0, 0.3), SC.plane)
    return [_noisy(h, rng, 1e-3) for _ in range(12)]


def test_while_ambiguous_the_std_covers_both_candidates():
    est = NormalEstimator()
    for k, h in enumerate(_ambiguous_frames()):
        e = est.update(h, k)
    assert not e.trustworthy and e.reason.startswith('two normals fit (gamma ')
    g1, g2 = (float(x) for x in e.reason.split('(gamma ')[1].split(' deg')[0].split(' and '))
    assert g1 == pytest.approx(math.degrees(math.atan2(e.n[2], e.n[0])), abs=0.05)
    # The second candidate is the decomposition's other normal for this view (N3).
    rot, t = relative_pose(SC.goal, (-2.0, -1.0, 0.3))
    c = -(rot.T @ t)[[0, 2]]
    f = false_normal(N_TRUE, c, D_TRUE)
    gammas = {round(math.degrees(math.atan2(v[2], v[0])), 0) for v in (N_TRUE, f)}
    assert {round(g1, 0), round(g2, 0)} == gammas
    assert e.n_std_deg >= 0.5 * 0.5 * abs(g1 - g2) - 1e-9  # at least half their separation, in gamma
    assert e.n_std_deg == pytest.approx(max(e.n_std_deg, 0.25 * abs(g1 - g2)))


def test_once_resolved_the_estimate_stays_locked():
    est = NormalEstimator()
    out = _resolve(est)
    assert out[-1].trustworthy
    locked = out[-1].n
    # Then many frames of one view: alone they could not tell the two normals apart (the false one
    # of this view even fits them exactly), but the resolved normal stays, and stays trusted.
    for k, h in enumerate(_ambiguous_frames() * 5):
        e = est.update(h, 100 + k)
        assert e.trustworthy, e.reason
        assert _angle_deg(e.n, locked) < 2.0
    fresh = NormalEstimator()
    for k, h in enumerate(_ambiguous_frames() * 5):
        f = fresh.update(h, k)
    assert not f.trustworthy  # the same frames alone


def test_once_resolved_new_ambiguity_does_not_untrust_it():
    # Ambiguous first (one view), resolved on the way, then many noisy frames of that one view again:
    # the cost ratio of the two candidates falls back below min_ambiguity_ratio, the estimate stays.
    rng = np.random.default_rng(9)
    est = NormalEstimator()
    for k, p in enumerate(_view_then_path()):
        if est.update(_noisy(euclidean_homography(SC.goal, p, SC.plane), rng, 1e-3), k).trustworthy:
            break
    h = euclidean_homography(SC.goal, (-2.0, -1.0, 0.3), SC.plane)
    for j in range(40):
        e = est.update(_noisy(h, rng, 1e-3), 100 + j)
    assert e.ambiguity_ratio < EstimatorConfig().min_ambiguity_ratio
    assert e.trustworthy and e.n_std_deg < 0.5 and _angle_deg(e.n, N_TRUE) < 0.1


def _frame_through(theta1, theta2, scale):
    """An H whose frame line (N1) passes through w(theta1) and w(theta2): a constraint made to order."""
    w1, w2 = (np.array([math.cos(t), math.sin(t)]) for t in (theta1, theta2))
    d = w1 - w2
    b = scale * np.array([-d[1], d[0]]) / np.linalg.norm(d)
    p = -b @ w1
    m = np.array([[p - b[0], -b[1]], [-b[1], p + b[0]]])  # A^T A - I with these p, b
    ev, vec = np.linalg.eigh(np.eye(2) + m)
    a = vec @ np.diag(np.sqrt(ev)) @ vec.T
    h = np.eye(3)
    h[0, 0], h[0, 2], h[2, 0], h[2, 2] = a[0, 0], a[0, 1], a[1, 0], a[1, 1]
    return h


def test_once_resolved_it_follows_the_minimum_nearest_the_resolved_normal():
    est = NormalEstimator()
    frames = [euclidean_homography(SC.goal, p, SC.plane)
              for p in _curved_path(SC.start, SC.goal, 1.0, steps=20)]
    for k, h in enumerate(frames):
        e = est.update(h, k)
    assert e.trustworthy
    locked = _theta(e.n)
    # Constraints that make two minima, the lower one farther from the resolved normal.
    later = [_frame_through(locked + 0.4, locked + 3.14, 0.3)] * 20
    later += [_frame_through(locked + 3.14, locked + 3.44, 0.5)] * 20
    for j, h in enumerate(later):
        e = est.update(h, 100 + j)
    minima = _minima(frames + later)
    assert len(minima) == 2
    nearest = min(minima, key=lambda m: _circ(m[0], locked))
    assert nearest is not minima[0]  # not the lowest
    assert _circ(_theta(e.n), nearest[0]) < 1e-3


def test_frozen_frames_are_used_neither_for_n_nor_for_d():
    path = _curved_path(SC.start, SC.goal, 1.0, steps=60)
    a, b = NormalEstimator(), NormalEstimator()
    for k, pose in enumerate(path):
        h = euclidean_homography(SC.goal, pose, SC.plane)
        a.update(h, k, odom=pose)
        b.update(h, k, odom=pose)
        if k % 3 == 0:
            # A frame near the goal (too little parallax) with odometry far off: it must change nothing.
            near = euclidean_homography(SC.goal, (2.0, 1.99, 0.05), SC.plane)
            assert frame_line(near)[2] < EstimatorConfig().min_parallax
            e = b.update(near, k, odom=(pose[0] + 5.0, pose[1] - 3.0, 0.0))
            assert e.frozen
    ea, eb = a.estimate, b.estimate
    assert ea.trustworthy and eb.trustworthy and ea.d_trustworthy and eb.d_trustworthy
    assert eb.frames == ea.frames
    assert eb.n == ea.n and eb.n_std_deg == ea.n_std_deg
    assert eb.d == ea.d and eb.d_rel_std == ea.d_rel_std


def test_a_frame_at_exactly_min_parallax_is_used():
    h = euclidean_homography(SC.goal, (1.0, 1.5, 0.2), SC.plane)
    par = frame_line(h)[2]
    assert not NormalEstimator(EstimatorConfig(min_parallax=par)).update(h, 0).frozen
    assert NormalEstimator(EstimatorConfig(min_parallax=math.nextafter(par, math.inf))).update(h, 0).frozen


def test_a_standing_robot_does_not_shrink_the_uncertainty_of_d():
    path = _curved_path(SC.start, SC.goal, 1.0, steps=40)
    rng = np.random.default_rng(8)
    noise = rng.normal(0.0, 0.01, (len(path), 2))
    once, repeated = NormalEstimator(), NormalEstimator()
    for k, pose in enumerate(path):
        h = euclidean_homography(SC.goal, pose, SC.plane)
        odom = (pose[0] + noise[k, 0], pose[1] + noise[k, 1], pose[2])
        once.update(h, k, odom=odom)
        for j in range(3):  # standing still for three frames: the same pose, within a millimetre
            repeated.update(h, k, odom=(odom[0] + 1e-4 * j, odom[1], odom[2]))
    e1, e3 = once.estimate, repeated.estimate
    assert e1.d_trustworthy and e3.d_trustworthy
    assert e3.d == pytest.approx(e1.d, rel=1e-12) and e3.d_rel_std == pytest.approx(e1.d_rel_std, rel=1e-9)


def _similarity_d(xy, c):
    """d and its relative std from positions (docs N5): odom ~ d Q c + t, 2 residuals a frame, 4 unknowns."""
    zp = xy[:, 0] + 1j * xy[:, 1]
    zc = c[:, 0] + 1j * c[:, 1]
    zp, zc = zp - zp.mean(), zc - zc.mean()
    sxx = float(np.sum(np.abs(zc) ** 2))
    q = complex(np.sum(zp * np.conj(zc))) / sxx
    res = zp - q * zc
    dof = 2 * len(zp) - 4
    return abs(q), math.sqrt(float(np.sum(np.abs(res) ** 2)) / dof / sxx) / abs(q)


@pytest.mark.parametrize('steps', [12, 40])
def test_d_and_its_uncertainty_are_the_similarity_fit_of_the_kept_frames(steps):
    path = _curved_path(SC.start, SC.goal, 1.5, steps=steps)
    rng = np.random.default_rng(steps)
    est = NormalEstimator(EstimatorConfig(min_frames=5))
    xy, blocks = [], []
    for k, pose in enumerate(path):
        h = euclidean_homography(SC.goal, pose, SC.plane)
        odom = (pose[0] + rng.normal(0, 0.02), pose[1] + rng.normal(0, 0.02), pose[2])
        e = est.update(h, k, odom=odom)
        xy.append(odom[:2])
        blocks.append(h)
    assert e.trustworthy and e.d is not None
    c = np.array([camera_position(h, e.n) for h in blocks])
    d, rel = _similarity_d(np.array(xy), c)
    assert e.d == pytest.approx(d, rel=1e-9)
    assert e.d_rel_std == pytest.approx(rel, rel=1e-6)
    assert e.d == pytest.approx(D_TRUE, rel=0.05)


def test_d_on_a_mirror_free_curved_path_near_and_far_walls():
    # A wall 0.8 m away, and one 40 m away seen over 3 m of travel (positions within 0.1 d).
    for dist, span in ((0.8, 0.5), (40.0, 3.0)):
        plane = Plane((1.0, 0.0, 0.0), dist)  # x = dist
        goal = (0.0, 0.0, 0.0)
        est = NormalEstimator(EstimatorConfig(min_displacement=0.2))
        for k, s in enumerate(np.linspace(0.0, 1.0, 40)):
            pose = (-span * (1 - s), span * 0.6 * math.sin(math.pi * s) * (1 - s), 0.3 * (1 - s))
            e = est.update(euclidean_homography(goal, pose, plane), k, odom=pose)
        assert e.trustworthy, e.reason
        assert e.d == pytest.approx(dist, rel=1e-6), (dist, e.d)


def test_d_waits_for_enough_frames_and_displacement_from_the_first():
    cfg = EstimatorConfig(min_frames=10, min_displacement=0.5)
    path = _curved_path(SC.start, SC.goal, 1.0, steps=60)
    est = NormalEstimator(cfg)
    first = np.array(path[0][:2])
    for k, pose in enumerate(path):
        e = est.update(euclidean_homography(SC.goal, pose, SC.plane), k, odom=pose)
        moved = max(np.linalg.norm(np.array(p[:2]) - first) for p in path[:k + 1])
        if e.trustworthy and moved >= 0.5 and k + 1 >= 10:
            assert e.d is not None
        if moved < 0.5 or k + 1 < 10:
            assert e.d is None
    # Frames that wander within 0.4 m of the first never give d, however many.
    est = NormalEstimator(cfg)
    _resolve(est, odom=False)  # n resolved without odometry
    rng = np.random.default_rng(2)
    for k in range(60):
        ang = rng.uniform(0, 2 * math.pi)
        pose = (-1.0 + 0.2 * math.cos(ang), -0.5 + 0.2 * math.sin(ang), 0.2)  # within 0.4 m of the first
        e = est.update(euclidean_homography(SC.goal, pose, SC.plane), 1000 + k, odom=pose)
    assert e.trustworthy and e.d is None


def test_the_d_fit_keeps_the_last_window_frames():
    # Odometry that is off by a factor 2 at first, right later: with a window of 15 frames the d fit
    # sees only the right part at the end.
    path = _curved_path(SC.start, SC.goal, 1.0, steps=60)
    est = NormalEstimator(EstimatorConfig(window=15))
    for k, pose in enumerate(path):
        scale = 2.0 if k < 30 else 1.0
        e = est.update(euclidean_homography(SC.goal, pose, SC.plane), k,
                       odom=(scale * pose[0] + 20.0 * (k >= 30), scale * pose[1], pose[2]))
    assert e.d == pytest.approx(D_TRUE, rel=1e-6)


def _wall(gamma_deg, d):
    """A wall seen by the goal camera at the origin (psi = 0) with normal angle gamma, at distance d."""
    g = math.radians(gamma_deg)
    return Plane((math.sin(g), -math.cos(g), 0.0), d)


@pytest.mark.parametrize('gamma', [70.0, 110.0])
def test_the_angular_std_follows_the_curvature_of_the_fit_on_other_walls(gamma):
    plane, goal = _wall(gamma, 4.0), (0.0, 0.0, 0.0)
    n, _ = plane_in_camera(plane, goal)
    back = -np.array(plane.normal_w[:2]) * 3.0
    start = (back[0] + 0.8, back[1] - 0.8, 0.2)
    rng = np.random.default_rng(3)
    frames = [_noisy(euclidean_homography(goal, p, plane), rng, 2e-3)
              for p in _curved_path(start, goal, 1.0, 30)]
    est = NormalEstimator()
    for k, h in enumerate(frames, 1):
        e = est.update(h, k)
    assert e.trustworthy and _angle_deg(e.n, n) < 1.0
    th = _theta(e.n)
    j1 = _j(frames, th)
    eps = 1e-4
    curv = (_j(frames, th + eps) - 2 * j1 + _j(frames, th - eps)) / eps ** 2
    std = math.degrees(0.5 * math.sqrt(2.0 * max(j1 / (len(frames) - 1), 1e-8) / curv))
    assert e.n_std_deg == pytest.approx(std, rel=1e-3)


def test_no_d_without_odometry_enough_kept_frames_or_a_moving_view():
    est = NormalEstimator()
    e = _resolve(est, odom=False)[-1]
    assert e.trustworthy and e.d is None and e.d_trustworthy is False and e.d_rel_std == math.inf
    # Then five frames with odometry over 2 m: fewer than min_frames (10) kept frames, no d.
    for k, pose in enumerate(_curved_path((-3.0, -2.0, 0.3), SC.goal, 0.5, steps=5)):
        e = est.update(euclidean_homography(SC.goal, pose, SC.plane), 100 + k, odom=pose)
    assert e.trustworthy and e.d is None and e.d_trustworthy is False
    # Frames with odometry that no rotation fits with the trusted normal (|A v| = 2.5, N4): no
    # camera positions, so no d, however far the odometry went.
    est = NormalEstimator()
    _resolve(est, odom=False, steps=200)
    for k, pose in enumerate(_curved_path((-3.0, -2.0, 0.3), SC.goal, 0.5, steps=12)):
        e = est.update(2.5 * euclidean_homography(SC.goal, pose, SC.plane), 100 + k, odom=pose)
    assert e.trustworthy and e.d is None and e.d_trustworthy is False
    # The odometry moves 1.5 m but the view does not (a slipping wheel): no scale to trust.
    est = NormalEstimator()
    _resolve(est, odom=False)
    h = euclidean_homography(SC.goal, (-1.0, -1.0, 0.3), SC.plane)
    for k in range(15):  # at some frames the view's positions are exactly equal: no spread at all
        e = est.update(h, 200 + k, odom=(0.1 * k, 0.0, 0.0))
        assert e.trustworthy and e.d_trustworthy is False and e.d_rel_std > 1.0, k


def test_d_from_exactly_min_displacement_on():
    est = NormalEstimator(EstimatorConfig(min_frames=5))
    _resolve(est, odom=False)
    # Odometry (and the camera) 1/16 m a frame along x: 0.5 m from the first frame at the ninth.
    out = []
    for k in range(9):
        pose = (-2.0 + 0.0625 * k, -1.0, 0.2)
        out.append(est.update(euclidean_homography(SC.goal, pose, SC.plane), 300 + k, odom=pose))
    assert [e.d is None for e in out] == [True] * 8 + [False]
    assert out[-1].d == pytest.approx(D_TRUE, rel=1e-9)


def test_limits_are_inclusive_where_the_docs_say_below():
    # A reference run, then the same frames with each limit set exactly to the figure it judges.
    rng = np.random.default_rng(9)
    frames = [(_noisy(euclidean_homography(SC.goal, p, SC.plane), rng, 1e-3),
               (p[0] + rng.normal(0, 0.01), p[1] + rng.normal(0, 0.01), p[2])) for p in _view_then_path()]

    def run(**limits):
        est = NormalEstimator(EstimatorConfig(**limits))
        return [est.update(h, k, odom=odom) for k, (h, odom) in enumerate(frames)]

    ref = run()
    k = next(i for i, e in enumerate(ref) if e.trustworthy)
    std, ratio = ref[k].n_std_deg, ref[k].ambiguity_ratio
    assert run(max_std_deg=std)[k].trustworthy  # std == max_std_deg: trusted
    assert not run(max_std_deg=math.nextafter(std, 0.0))[k].trustworthy
    assert run(min_ambiguity_ratio=ratio)[k].trustworthy  # ratio == min_ambiguity_ratio: resolved
    assert not run(min_ambiguity_ratio=math.nextafter(ratio, math.inf))[k].trustworthy
    # While ambiguous, at exactly max_std_deg (half the candidates' separation) it is trusted.
    ka = next(i for i, e in enumerate(ref) if e.reason.startswith('two normals fit') and i > 8)
    amb = ref[ka].n_std_deg
    assert run(max_std_deg=amb)[ka].trustworthy
    assert run(max_std_deg=math.nextafter(amb, 0.0))[ka].reason.startswith('two normals fit')
    n3 = ref[k].n[2]
    assert run(min_n3=n3)[k].trustworthy  # n3 == min_n3: trusted
    assert run(min_n3=math.nextafter(n3, 1.0))[k].reason.startswith('n3 = ')
    kd = next(i for i, e in enumerate(ref) if e.d_trustworthy)
    rel = ref[kd].d_rel_std
    assert run(max_d_rel_std=rel)[kd].d_trustworthy
    assert not run(max_d_rel_std=math.nextafter(rel, 0.0))[kd].d_trustworthy
    # min_frames: trusted from exactly min_frames frames on, and d from min_frames kept frames on.
    n = max(k + 1, 3)
    assert run(min_frames=n)[n - 1].trustworthy
    assert not run(min_frames=n + 1)[n - 1].trustworthy


def test_trusted_with_d_from_exactly_min_frames_frames():
    path = _curved_path(SC.start, SC.goal, 1.0, steps=12)  # about 1 m a frame
    est = NormalEstimator(EstimatorConfig(min_frames=5))
    out = [est.update(euclidean_homography(SC.goal, p, SC.plane), k, odom=p) for k, p in enumerate(path[:5])]
    assert [e.trustworthy for e in out] == [False] * 4 + [True]
    assert out[-1].d_trustworthy and out[-1].d == pytest.approx(D_TRUE, rel=1e-9)


def test_an_edge_on_estimate_is_refused_by_min_n3():
    est = NormalEstimator(EstimatorConfig(min_n3=0.99))  # the paper's wall has n3 = 0.71
    e = _resolve(est)[-1]
    assert not e.trustworthy and e.reason.startswith('n3 = 0.707 < 0.99: the plane would be seen edge-on')
    assert e.d is None


def test_an_overflowing_frame_gives_no_fit_and_no_normal():
    est = NormalEstimator()
    with np.errstate(over='ignore', invalid='ignore'):
        for k in range(3):
            e = est.update(1e200 * euclidean_homography(SC.goal, (0.0, 1.0, 0.2), SC.plane), k)
    assert e == NormalEstimate(None, math.inf, False, None, math.inf, False, 3, False, 'no fit')
