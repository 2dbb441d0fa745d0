"""The robust fit of the pixel homography goal -> current, and its quality figures.

Pure OpenCV and numpy (no rclpy). The tracker fits every frame's correspondences with it, and
the experiments fit their simulated measurements with the very same code.

G, the pixel homography goal -> current (p_cur ~ G p_goal), is fitted robustly to the
correspondences (MAGSAC++, RANSAC or USAC_FAST), and then H = normalize(K^-1 G K)
(homography.pixel_to_euclidean: scale by the middle singular value, sign by positive depth of
the inliers). The quality figures (inliers, RMS, condition, planar residual) are what the
tracker's gates judge.

With a lens that distorts, the tracker gives this fit ideal (undistorted) pixels, so G is the
pinhole camera's and the RMS is in ideal pixels. With a tilted camera it passes the mount's
level rotation R (camera_mount.CameraMount.level_rotation): H is then the level camera's,
R normalize(K^-1 G K) R^T, and so is the planar-motion residual (docs/camera-mount.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from dhc_ros.core.homography import pixel_to_euclidean_sv, planar_motion_residual

__all__ = [
    'FIT_METHODS',
    'Fit',
    'FitConfig',
    'check_points',
    'fit_homography',
    'project_points',
]


# name -> OpenCV robust method flag.
FIT_METHODS = {
    'magsac': cv2.USAC_MAGSAC,
    'ransac': cv2.RANSAC,
    'usac_fast': cv2.USAC_FAST,
}


@dataclass(frozen=True)
class FitConfig:
    """Parameters of the robust homography fit.

    Attributes:
        method: 'magsac' (cv2.USAC_MAGSAC, MAGSAC++), 'ransac' (cv2.RANSAC) or 'usac_fast'
            (cv2.USAC_FAST: RANSAC with MSAC scoring and a short local optimization, about half
            MAGSAC++'s cost where there are few outliers).
        reproj_threshold: inlier threshold in pixels (for MAGSAC++ the upper bound of the
            noise scale it marginalizes over).
        max_iters: bound on the robust iterations, so one frame's cost is bounded.
        confidence: the robust estimator's confidence, in ]0, 1[.
        refine: re-fit on the inliers (least squares with Levenberg-Marquardt, OpenCV
            method 0) and re-classify the inliers with the refined G. Off by default:
            MAGSAC++ ends with a weighted least-squares fit of its own, so the refit changes
            its accuracy little (within 10 % on noisy points, tested; ~1e-4 px on exact
            ones) and costs a second fit; with 'ransac' it helps.
        seed: cv2.setRNGSeed value set before every fit, so the fit is a function of its
            input alone.
    """

    method: str = 'magsac'
    reproj_threshold: float = 2.0
    max_iters: int = 2000
    confidence: float = 0.999
    refine: bool = False
    seed: int = 0

    def __post_init__(self):
        problem = self.problem()
        if problem:
            raise ValueError(problem)

    def problem(self) -> str | None:
        """Why these parameters are invalid (naming the parameter), or None."""
        if self.method not in FIT_METHODS:
            return f'method must be one of {tuple(FIT_METHODS)}, got {self.method!r}'
        if not (np.isfinite(self.reproj_threshold) and self.reproj_threshold > 0):
            return f'reproj_threshold must be finite and > 0 px, got {self.reproj_threshold}'
        if not 1 <= int(self.max_iters) <= 1_000_000:
            return f'max_iters must be in [1, 1000000], got {self.max_iters}'
        if not 0.0 < self.confidence < 1.0:
            return f'confidence must be in ]0, 1[, got {self.confidence}'
        return None


@dataclass(frozen=True)
class Fit:
    """A fitted homography and its quality figures.

    Attributes:
        G: pixel homography goal -> current, shape (3, 3), G[2, 2] = 1.
        H: Euclidean homography normalize(K^-1 G K), shape (3, 3) (homography.py conventions).
        inliers: bool mask of the correspondences consistent with G, shape (N,).
        n_inliers: number of inliers.
        inlier_ratio: n_inliers / N.
        rms: reprojection RMS of the inliers in pixels (goal points mapped by G vs current).
        condition: condition number sigma_1 / sigma_3 of H (the Euclidean one: unlike G's, it
            does not depend on the pixel scale of K).
        planar_residual: distance of H's middle row from [0, 1, 0]
            (homography.planar_motion_residual).
    """

    G: np.ndarray
    H: np.ndarray
    inliers: np.ndarray
    n_inliers: int
    inlier_ratio: float
    rms: float
    condition: float
    planar_residual: float


def check_points(pts, name: str) -> np.ndarray:
    """The points pts as a finite float64 array (N, 2); ValueError naming `name` otherwise."""
    p = np.asarray(pts, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f'{name} must have shape (N, 2), got {p.shape}')
    if not np.all(np.isfinite(p)):
        raise ValueError(f'{name} must be finite')
    return p


def _transfer_error(g: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Pixel distance |dst - G src| per point, shape (N,); inf where G sends a point to infinity."""
    q = src @ g[:, :2].T + g[:, 2]
    w = q[:, 2]
    bad = np.abs(w) < 1e-12
    w = np.where(bad, 1.0, w)
    err = np.hypot(q[:, 0] / w - dst[:, 0], q[:, 1] / w - dst[:, 1])
    err[bad | ~np.isfinite(err)] = np.inf
    return err


def _collinear(*point_sets: np.ndarray) -> bool:
    """Whether any of the point sets (N, 2) lies on a line (or a point): no homography then.

    The test is on the singular values s1 >= s2 of each set's centred points, from the
    eigenvalues s^2 of its 2x2 scatter matrix in closed form; all sets share one product
    (this runs on every fit).
    """
    c = np.hstack(point_sets)
    c = c - c.mean(axis=0)
    scatter = (c.T @ c).tolist()
    for i in range(0, len(scatter), 2):
        sxx, sxy, syy = scatter[i][i], scatter[i][i + 1], scatter[i + 1][i + 1]
        big = 0.5 * (sxx + syy) + math.hypot(0.5 * (sxx - syy), sxy)  # s1^2
        small = (sxx * syy - sxy * sxy) / big if big > 0 else 0.0  # s2^2 = det / s1^2
        if small <= 1e-12 * max(big, 1e-24) or small < 1e-18:
            return True
    return False


def fit_homography(pts_goal, pts_cur, K, params: FitConfig | None = None,  # noqa: N803
                   level: np.ndarray | None = None) -> Fit | None:
    """Robust pixel homography goal -> current and its Euclidean normalization.

    Args:
        pts_goal: goal image points in pixels, shape (N, 2), N >= 4.
        pts_cur: the corresponding current image points in pixels, shape (N, 2).
        K: intrinsics of the camera that took both images, shape (3, 3).
        params: the fit's parameters (FitConfig() when None).
        level: rotation (3, 3) from the camera's optical frame to the level camera's; H (and
            its planar residual) is then the level camera's, level H level^T. None: the
            camera's own H (the identity mount).

    Returns:
        The Fit, or None when no homography is found: OpenCV finds none, fewer than 4
        inliers remain, the inliers are collinear in either image, or G is degenerate
        (rank deficient, so H cannot be normalized).

    Raises:
        ValueError: on bad shapes, non-finite values or N < 4.
    """
    params = FitConfig() if params is None else params
    src = check_points(pts_goal, 'pts_goal')
    dst = check_points(pts_cur, 'pts_cur')
    if src.shape != dst.shape:
        raise ValueError(f'pts_goal and pts_cur differ in shape: {src.shape} vs {dst.shape}')
    n = src.shape[0]
    if n < 4:
        raise ValueError(f'a homography needs at least 4 correspondences, got {n}')
    k = np.asarray(K, dtype=np.float64)
    if k.shape != (3, 3) or not np.all(np.isfinite(k)):
        raise ValueError(f'K must be a finite (3, 3) matrix, got shape {k.shape}')

    # Seed OpenCV's RNG before every fit: RANSAC draws from it, so the same input gives the
    # same G whatever was fitted before.
    cv2.setRNGSeed(int(params.seed))
    g, mask = cv2.findHomography(src, dst, FIT_METHODS[params.method], params.reproj_threshold,
                                 maxIters=int(params.max_iters), confidence=params.confidence)
    if g is None or mask is None or not np.all(np.isfinite(g)):
        return None
    inliers = mask.reshape(-1) != 0
    if params.refine and np.count_nonzero(inliers) >= 4:
        g_ref, _ = cv2.findHomography(src[inliers], dst[inliers], 0)
        if g_ref is not None and np.all(np.isfinite(g_ref)):
            err = _transfer_error(g_ref, src, dst)
            refined = err <= params.reproj_threshold
            # Keep the refinement only if it explains at least as many points.
            if np.count_nonzero(refined) >= np.count_nonzero(inliers):
                g, inliers = g_ref, refined
    n_in = int(np.count_nonzero(inliers))
    if n_in < 4 or abs(g[2, 2]) < 1e-12:
        return None
    src_in, dst_in = src[inliers], dst[inliers]
    if _collinear(src_in, dst_in):
        return None
    g = g / g[2, 2]
    try:
        h, sv = pixel_to_euclidean_sv(g, k, src_in, dst_in)
    except ValueError:
        return None
    if level is not None:
        # H_level = R H R^T: the same optical centre, the axes turned (docs/camera-mount.md);
        # the normalization (middle singular value, sign) is invariant under it.
        h = level @ h @ level.T
    err = _transfer_error(g, src_in, dst_in)
    rms = float(np.sqrt(np.mean(err * err)))
    cond = float(sv[0] / sv[2]) if sv[2] > 0 else float('inf')
    return Fit(G=g, H=h, inliers=inliers, n_inliers=n_in, inlier_ratio=n_in / n, rms=rms,
               condition=cond, planar_residual=planar_motion_residual(h))


def project_points(g: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points (N, 2) mapped by the homography g (3, 3)."""
    q = pts @ g[:, :2].T + g[:, 2]
    with np.errstate(divide='ignore', invalid='ignore'):
        return q[:, :2] / q[:, 2:3]
