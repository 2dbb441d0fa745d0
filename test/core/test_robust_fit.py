"""Tests of dhc_ros.core.robust_fit: the robust pixel homography fit and its quality figures."""

import cv2
import numpy as np
import pytest

from dhc_ros.core.homography import euclidean_homography, euclidean_to_pixel, planar_motion_residual
from dhc_ros.core.robust_fit import FitConfig, check_points, fit_homography, project_points
from dhc_ros.core.scenario import Scenario

cv2.setNumThreads(1)


def random_pixel_homography(sc: Scenario, rng) -> tuple[np.ndarray, np.ndarray]:
    pose = np.array(sc.goal) + rng.uniform([-1.5, -1.5, -0.3], [1.0, 1.0, 0.3])
    h = euclidean_homography(sc.goal, pose, sc.plane)
    return euclidean_to_pixel(h, sc.camera.K), h

def correspondences(g, n, rng, noise=0.0, outliers=0):
    src = rng.uniform([20, 20], [620, 460], (n, 2))
    dst = cv2.perspectiveTransform(src[None], g)[0] + rng.normal(0, noise, (n, 2))
    bad = rng.choice(n, outliers, replace=False)
    dst[bad] = rng.uniform([0, 0], [640, 480], (outliers, 2))
    return src, dst, bad


@pytest.mark.parametrize('refine, tol_px, tol_g, tol_h',
                         [(False, 1e-3, 1e-3, 1e-5), (True, 1e-4, 1e-6, 1e-6)])
def test_fit_recovers_known_homography_from_exact_points(refine, tol_px, tol_g, tol_h):
    # MAGSAC++'s own final fit is exact to ~1e-4 px; the Levenberg-Marquardt refit to rounding.
    sc = Scenario()
    rng = np.random.default_rng(1)
    for _ in range(5):
        g, h = random_pixel_homography(sc, rng)
        src, dst, _ = correspondences(g, 60, rng)
        fit = fit_homography(src, dst, sc.camera.K, FitConfig(refine=refine))
        err = np.hypot(*(cv2.perspectiveTransform(src[None], fit.G)[0] - dst).T)
        assert err.max() < tol_px
        np.testing.assert_allclose(fit.G, g / g[2, 2], rtol=tol_g, atol=tol_g)
        np.testing.assert_allclose(fit.H, h, atol=tol_h)
        assert fit.n_inliers == 60 and fit.inlier_ratio == 1.0 and fit.rms < tol_px
        sv = np.linalg.svd(fit.H, compute_uv=False)
        assert fit.condition == pytest.approx(sv[0] / sv[2])
        assert fit.planar_residual == pytest.approx(planar_motion_residual(fit.H))


@pytest.mark.parametrize('method', ['magsac', 'ransac', 'usac_fast'])
def test_fit_rejects_outliers_and_finds_the_inliers(method):
    sc = Scenario()
    rng = np.random.default_rng(2)
    g, h = random_pixel_homography(sc, rng)
    src, dst, bad = correspondences(g, 200, rng, noise=0.3, outliers=60)
    fit = fit_homography(src, dst, sc.camera.K, FitConfig(method=method))
    expected = np.ones(200, bool)
    expected[bad] = False
    # A random outlier can land within the threshold by chance; all true inliers are found.
    assert np.all(fit.inliers[expected])
    assert np.count_nonzero(fit.inliers[~expected]) <= 2
    assert fit.rms < 0.6
    assert np.linalg.norm(fit.H - h) < 2e-3


def test_fit_is_deterministic_whatever_ran_before():
    sc = Scenario()
    rng = np.random.default_rng(3)
    g, _ = random_pixel_homography(sc, rng)
    src, dst, _ = correspondences(g, 100, rng, noise=0.5, outliers=40)
    other = correspondences(g, 50, rng, noise=2.0, outliers=25)
    for params in (FitConfig(), FitConfig(method='ransac')):
        first = fit_homography(src, dst, sc.camera.K, params)
        fit_homography(other[0], other[1], sc.camera.K, params)
        cv2.setRNGSeed(12345)
        again = fit_homography(src, dst, sc.camera.K, params)
        assert np.array_equal(first.G, again.G) and np.array_equal(first.inliers, again.inliers)


def _opencv_ransac_is_least_squares_on_its_inliers(src, dst) -> bool:
    """Whether cv2.findHomography(RANSAC)'s G is already the least-squares fit on its inliers."""
    cv2.setRNGSeed(0)
    g, mask = cv2.findHomography(src, dst, cv2.RANSAC, 2.0, maxIters=2000, confidence=0.999)
    inliers = mask.reshape(-1) != 0
    g_ls, _ = cv2.findHomography(src[inliers], dst[inliers], 0)
    return np.allclose(g / g[2, 2], g_ls / g_ls[2, 2], rtol=0, atol=1e-9)


def test_fit_refinement_on_inliers_helps_ransac_and_does_not_hurt_magsac():
    sc = Scenario()
    rng = np.random.default_rng(4)
    err = {(m, r): [] for m in ('magsac', 'ransac') for r in (False, True)}
    ransac_refines_itself = []
    for _ in range(30):
        g, h = random_pixel_homography(sc, rng)
        src, dst, _ = correspondences(g, 150, rng, noise=0.7, outliers=40)
        ransac_refines_itself.append(_opencv_ransac_is_least_squares_on_its_inliers(src, dst))
        for method, refine in err:
            fit = fit_homography(src, dst, sc.camera.K, FitConfig(method=method, refine=refine))
            err[method, refine].append(np.linalg.norm(fit.H - h))
    mean = {key: np.mean(v) for key, v in err.items()}
    # Depends on OpenCV's RANSAC: in OpenCV 4.6 (Ubuntu Noble's python3-opencv) findHomography
    # with cv2.RANSAC ends with its own Levenberg-Marquardt refit on the inliers, so our refit
    # gives the same G and is a no-op; in 4.14 (constraints.txt) its G is not the least-squares
    # fit on its inliers, and the refit cuts the error. Either way: the refined fit is the
    # least-squares fit on the inliers, never worse than RANSAC's own.
    assert len(set(ransac_refines_itself)) == 1  # one behaviour per OpenCV build
    if ransac_refines_itself[0]:
        assert mean['ransac', True] == pytest.approx(mean['ransac', False], rel=1e-9)
    else:
        assert mean['ransac', True] < 0.9 * mean['ransac', False]
    # MAGSAC++ already polishes its model: the least-squares refit is about neutral there.
    assert mean['magsac', True] < 1.1 * mean['magsac', False]


def test_fit_bad_input_raises_and_degenerate_input_gives_none():
    k = Scenario().camera.K
    pts = np.random.default_rng(5).uniform(0, 400, (10, 2))
    with pytest.raises(ValueError, match='shape'):
        fit_homography(pts[:, :1], pts[:, :1], k)
    with pytest.raises(ValueError, match='differ in shape'):
        fit_homography(pts, pts[:8], k)
    with pytest.raises(ValueError, match='at least 4'):
        fit_homography(pts[:3], pts[:3], k)
    with pytest.raises(ValueError, match='finite'):
        fit_homography(np.full((5, 2), np.nan), pts[:5], k)
    with pytest.raises(ValueError, match='K'):
        fit_homography(pts, pts, np.eye(2))
    line = np.column_stack([np.linspace(0, 600, 10), np.linspace(0, 400, 10)])
    assert fit_homography(line, line * 1.1, k) is None
    assert fit_homography(np.tile(pts[:1], (6, 1)), pts[:6], k) is None
    for bad in (dict(method='lmeds'), dict(reproj_threshold=0.0), dict(max_iters=0),
                dict(confidence=1.0)):
        with pytest.raises(ValueError):
            FitConfig(**bad)


def test_project_points_matches_opencv_and_check_points_names_the_argument():
    g = np.array([[1.1, 0.05, 3.0], [-0.02, 0.95, -4.0], [1e-4, -2e-4, 1.0]])
    pts = np.random.default_rng(7).uniform(0, 600, (20, 2))
    np.testing.assert_allclose(project_points(g, pts), cv2.perspectiveTransform(pts[None], g)[0], atol=1e-9)
    assert check_points(pts.tolist(), 'p').dtype == np.float64
    with pytest.raises(ValueError, match='corners must have shape'):
        check_points(pts[:, :1], 'corners')
