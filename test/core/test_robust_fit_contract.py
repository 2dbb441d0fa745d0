"""robust_fit's contract, piece by piece: parameters, degenerate point sets, the sign and the level camera
of H, the quality figures the tracker's gates judge, and projecting points.

(test_robust_fit.py checks the fit's accuracy on noisy data and outliers.)
"""

import math
import warnings

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.homography import (
    euclidean_homography,
    euclidean_to_pixel,
    planar_motion_residual,
    relative_pose,
)
from dhc_ros.core.robust_fit import (
    FitConfig,
    _collinear,
    _transfer_error,
    check_points,
    fit_homography,
    project_points,
)
from dhc_ros.core.scenario import Scenario

cv2.setNumThreads(1)
SC = Scenario()
K = SC.camera.K


def _exact(g, n=40, seed=0):
    rng = np.random.default_rng(seed)
    src = rng.uniform([20, 20], [620, 460], (n, 2))
    return src, cv2.perspectiveTransform(src[None], g)[0]


def _g(pose=(1.0, 1.5, 0.2)):
    h = euclidean_homography(SC.goal, pose, SC.plane)
    return euclidean_to_pixel(h, K), h


def test_parameters_are_checked_by_name():
    for kwargs, word in ((dict(method='lmeds'), '^method must be one of'),
                         (dict(reproj_threshold=0.0), '^reproj_threshold must be finite and > 0 px'),
                         (dict(reproj_threshold=math.inf), '^reproj_threshold'),
                         (dict(max_iters=0), r'^max_iters must be in \[1, 1000000\]'),
                         (dict(max_iters=1_000_001), '^max_iters'),
                         (dict(confidence=0.0), r'^confidence must be in \]0, 1\['),
                         (dict(confidence=1.0), '^confidence')):
        with pytest.raises(ValueError, match=word):
            FitConfig(**kwargs)
    for ok in (dict(reproj_threshold=0.5), dict(max_iters=1), dict(max_iters=1_000_000),
               dict(confidence=0.01)):
        assert FitConfig(**ok).problem() is None


def test_points_and_k_are_checked_by_name():
    with pytest.raises(ValueError, match='^corners must be finite$'):
        check_points([[1.0, None], [2.0, 3.0]], 'corners')
    src, dst = _exact(_g()[0], 10)
    with pytest.raises(ValueError, match=r'^pts_goal must have shape \(N, 2\)'):
        fit_homography(src[:, :1], dst, K)
    with pytest.raises(ValueError, match=r'^pts_cur must have shape \(N, 2\)'):
        fit_homography(src, dst[:, :1], K)
    with pytest.raises(ValueError, match='^pts_cur must be finite$'):
        fit_homography(src, np.full_like(dst, np.nan), K)
    for bad in (np.eye(2), [[500, 0, 320], [0, 500, 240], [0, 0, None]]):
        with pytest.raises(ValueError, match=r'^K must be a finite \(3, 3\) matrix'):
            fit_homography(src, dst, bad)


def test_four_exact_correspondences_are_enough():
    g, h = _g()
    src, dst = _exact(g, 4, seed=3)
    for refine in (False, True):
        fit = fit_homography(src, dst, K, FitConfig(refine=refine))
        assert fit is not None and fit.n_inliers == 4
        assert_allclose(fit.H, h, atol=1e-6)


def test_collinear_and_coincident_point_sets():
    rng = np.random.default_rng(1)
    spread = rng.uniform(0, 600, (12, 2))
    x = np.linspace(10.0, 600.0, 12)
    line = np.column_stack([x, 0.5 * x + 100.0])  # a line that misses the origin
    assert _collinear(line)
    assert _collinear(np.tile([[300.0, 200.0]], (8, 1)))  # one point, many times
    assert not _collinear(spread)
    assert _collinear(spread, line) and _collinear(line, spread)  # either set
    assert not _collinear(spread, spread + 5.0)
    band = line + np.column_stack([np.zeros(12), rng.uniform(-0.5, 0.5, 12)])  # 1 px thick, 600 px long
    assert not _collinear(band)
    small = rng.uniform(0.0, 0.3, (12, 2)) + 300.0  # a 0.3 px patch is still two-dimensional
    assert not _collinear(small)
    thin = line + np.column_stack([np.zeros(12), rng.uniform(-1e-9, 1e-9, 12)])  # rounding thin
    assert _collinear(thin)
    other = rng.uniform(0, 600, (12, 2))  # two unrelated spread sets: neither is on a line
    assert not _collinear(spread, other) and not _collinear(other, spread)
    # The fit refuses a collinear set on either side.
    assert fit_homography(line, line * 1.1 + 3.0, K) is None


def _thin(ratio, angle=0.4):
    """12 points along a 600 px segment (at `angle`), s2 / s1 of their scatter = sqrt(ratio)."""
    t = np.linspace(-300.0, 300.0, 12)
    off = np.where(np.arange(12) % 2 == 0, 1.0, -1.0)
    off = off - off.mean()
    e = math.sqrt(ratio * np.sum(t * t) / np.sum(off * off))
    c, s = math.cos(angle), math.sin(angle)
    pts = np.column_stack([t * c - e * off * s, t * s + e * off * c]) + [320.0, 240.0]
    ev = np.linalg.eigvalsh(np.cov((pts - pts.mean(axis=0)).T))
    assert ev[0] / ev[1] == pytest.approx(ratio, rel=0.05)
    return pts


@pytest.mark.parametrize('ratio, collinear', [(0.3e-12, True), (1.3e-12, False), (3e-12, False),
                                              (1e-6, False)])
def test_a_set_is_collinear_when_its_second_singular_value_is_a_millionth_of_the_first(ratio, collinear):
    # s2^2 <= 1e-12 s1^2: within a millionth of its length of a straight line, whatever its direction.
    for angle in (0.0, 0.4, math.pi / 4, 1.2, math.pi / 2):
        pts = _thin(ratio, angle)
        assert _collinear(pts) is collinear
        assert _collinear(pts, pts[::-1] + 7.0) is collinear


def test_the_budget_of_the_robust_search_is_the_fits():
    g, _ = _g()
    rng = np.random.default_rng(2)
    src = rng.uniform([20, 20], [620, 460], (60, 2))
    dst = cv2.perspectiveTransform(src[None], g)[0] + rng.normal(0, 0.5, (60, 2))
    dst[:40] = rng.uniform([0, 0], [640, 480], (40, 2))  # two thirds outliers
    full = fit_homography(src, dst, K, FitConfig(method='ransac'))
    assert full.n_inliers >= 19
    # Three RANSAC iterations, or a confidence of 1 %, stop the search before it finds the inliers.
    assert fit_homography(src, dst, K, FitConfig(method='ransac', max_iters=3)).n_inliers < full.n_inliers
    assert fit_homography(src, dst, K, FitConfig(method='ransac', confidence=0.01)).n_inliers < full.n_inliers
    # The same input, the same fit, whatever ran before.
    again = fit_homography(src, dst, K, FitConfig(method='ransac'))
    assert np.array_equal(again.G, full.G) and np.array_equal(again.inliers, full.inliers)


def test_the_sign_of_h_comes_from_the_inliers_in_front_of_both_cameras():
    # The current camera looks back at the wall (psi = pi): h33 < 0, only the points tell the sign.
    goal, cur = SC.goal, (7.5, 1.0, math.pi)
    h = euclidean_homography(goal, cur, SC.plane)
    assert h[2, 2] < 0
    rot, t = relative_pose(goal, cur)
    n, d = SC.goal_normal()
    src, dst = [], []
    for u in np.linspace(-0.4, 0.4, 7):
        for v in (-0.3, 0.0, 0.3):
            ray = np.array([u, v, 1.0])
            x_goal = ray * d / (n @ ray)
            x_cur = rot @ x_goal + t
            if x_goal[2] > 0 and x_cur[2] > 0:
                src.append((K @ (x_goal / x_goal[2]))[:2])
                dst.append((K @ (x_cur / x_cur[2]))[:2])
    assert len(src) >= 8
    fit = fit_homography(np.array(src), np.array(dst), K)
    assert_allclose(fit.H, h, atol=1e-5)


def test_the_level_camera_h_and_its_planar_residual():
    g, h = _g()
    src, dst = _exact(g)
    mount = CameraMount(pitch=0.3, roll=-0.1)
    r = mount.level_rotation()
    plain = fit_homography(src, dst, K)
    level = fit_homography(src, dst, K, level=r)
    assert_allclose(level.H, r @ plain.H @ r.T, atol=1e-12)
    assert level.planar_residual == pytest.approx(planar_motion_residual(r @ plain.H @ r.T))
    assert level.planar_residual != pytest.approx(plain.planar_residual)
    assert np.array_equal(level.G, plain.G) and level.rms == plain.rms and level.condition == plain.condition


def test_the_quality_figures_of_a_fit():
    g, h = _g((0.0, 1.0, 0.3))
    src, dst = _exact(g, 50, seed=4)
    dst = dst + np.where(np.arange(50)[:, None] % 2 == 0, 0.3, -0.3)  # 0.3 px off on each axis
    fit = fit_homography(src, dst, K)
    assert fit.G[2, 2] == 1.0
    err = np.hypot(*(cv2.perspectiveTransform(src[None], fit.G)[0] - dst).T)
    assert fit.rms == pytest.approx(math.sqrt(np.mean(err[fit.inliers] ** 2)), rel=1e-9)
    sv = np.linalg.svd(fit.H, compute_uv=False)
    assert fit.condition == pytest.approx(sv[0] / sv[2], rel=1e-9)
    assert fit.inlier_ratio == fit.n_inliers / 50


def test_transfer_error_is_infinite_where_g_sends_a_point_to_infinity():
    g = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, -100.0]])  # x = 100 goes to infinity
    src = np.array([[100.0, 5.0], [50.0, 5.0], [0.0, 0.0]])
    dst = np.array([[0.0, 0.0], [-1.0, -0.1], [0.0, 0.0]])
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        err = _transfer_error(g, src, dst)
    assert err[0] == math.inf
    assert err[1] == pytest.approx(0.0, abs=1e-12) and err[2] == 0.0


def test_project_points_sends_the_horizon_to_infinity_quietly():
    g = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, -100.0]])
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        out = project_points(g, np.array([[100.0, 5.0], [100.0, 0.0], [50.0, 5.0]]))
    assert np.isinf(out[0, 1]) and np.isnan(out[1, 1])
    assert_allclose(out[2], [-1.0, -0.1])
    assert out.shape == (3, 2)


def _noisy_with_outliers(seed):
    rng = np.random.default_rng(seed)
    pose = np.array(SC.goal) + rng.uniform([-1.5, -1.5, -0.3], [1, 1, 0.3])
    g = euclidean_to_pixel(euclidean_homography(SC.goal, pose, SC.plane), K)
    src = rng.uniform([20, 20], [620, 460], (30, 2))
    dst = cv2.perspectiveTransform(src[None], g)[0] + rng.normal(0, 1.2, (30, 2))
    bad = rng.choice(30, 8, replace=False)
    dst[bad] = rng.uniform([0, 0], [640, 480], (8, 2))
    return src, dst


def test_a_refinement_that_explains_fewer_points_is_not_kept():
    # Noisy points (1.2 px) and outliers: find a draw where the least-squares refit on RANSAC's inliers
    # leaves some of them beyond the threshold (which draws do depends on OpenCV's RANSAC: seeds 18
    # and 40 with OpenCV 4.14, 13 and 54 with 4.6), so the fit must keep RANSAC's G and its inliers.
    for seed in range(100):
        src, dst = _noisy_with_outliers(seed)
        plain = fit_homography(src, dst, K, FitConfig(method='ransac'))
        if plain.G is None or plain.n_inliers < 4:
            continue
        refit, _ = cv2.findHomography(src[plain.inliers], dst[plain.inliers], 0)
        if np.count_nonzero(_transfer_error(refit, src, dst) <= 2.0) < plain.n_inliers:
            break
    else:
        pytest.fail('no draw where the refit explains fewer points than RANSAC')
    refined = fit_homography(src, dst, K, FitConfig(method='ransac', refine=True))
    assert refined.n_inliers == plain.n_inliers and np.array_equal(refined.G, plain.G)
