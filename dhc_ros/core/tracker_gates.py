"""The tracker's quality gates and what one frame yields (TrackResult).

A fit becomes a published homography only if it passes every gate, in GATES order
(core/tracker_config.py): the image's contrast, the coarse match of the detection path, then
the inliers, inlier ratio, reprojection RMS, conditioning and planar-motion residual of the fit.
gate_failure says which gate a fit fails and why; Attempt carries one fit through them to a
TrackResult.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dhc_ros.core.robust_fit import Fit
from dhc_ros.core.tracker_config import TrackerConfig

__all__ = ['NO_POINTS', 'Attempt', 'TrackResult', 'check_gray', 'check_intrinsics', 'empty_result',
           'gate_failure']


@dataclass(frozen=True)
class TrackResult:
    """What the tracker made of one image.

    Attributes:
        state: 'tracking' (H is valid), 'lost' (a gate failed) or 'no_goal' (no goal image).
        H: Euclidean homography goal -> current, shape (3, 3); None unless tracking. The
            level camera's with a level rotation (Tracker.set_level_rotation).
        G: pixel homography goal -> current of the last fit, or None; also set when a gate
            failed, for diagnostics (never publish it then). In ideal (undistorted) pixels
            with a distorting lens; the actual camera's, not the level one's.
        gate: name of the failed gate (one of GATES), or None. Fewer than four
            correspondences, or no homography at all, fail 'min_match_inliers' on the
            detection path and 'min_inliers' otherwise, with n_inliers 0.
        reason: human-readable explanation ('' when tracking).
        path: 'track' (optical flow from the previous frame), 'detect' (keypoints matched to
            the goal's) or 'none' (no goal, or the image failed min_contrast).
        anchored: whether the tracks were (re-)placed on the goal image's corners this frame
            (always after a successful detection, every anchor_interval tracked frames).
        n_inliers: inliers of the last fit.
        n_points: correspondences of the last fit.
        inlier_ratio: n_inliers / n_points (0 without a fit).
        rms: inlier reprojection RMS in pixels (nan without a fit).
        condition: condition number of H (nan without a fit).
        planar_residual: distance of H's middle row from [0, 1, 0] (nan without a fit).
        pts_goal: inlier goal points in pixels, shape (M, 2) (for drawing).
        pts_cur: the matching current points, shape (M, 2).
        timings: milliseconds spent on 'track' (optical flow and fit), 'anchor' (warp,
            flow against the goal and fit), 'detect' (keypoints, matching, anchoring and
            fits) and 'total'; 0 for a step not run.
    """

    state: str
    H: np.ndarray | None
    G: np.ndarray | None
    gate: str | None
    reason: str
    path: str
    anchored: bool
    n_inliers: int
    n_points: int
    inlier_ratio: float
    rms: float
    condition: float
    planar_residual: float
    pts_goal: np.ndarray
    pts_cur: np.ndarray
    timings: dict


NO_POINTS = np.zeros((0, 2))


def check_gray(img, name: str) -> np.ndarray:
    """The image as a contiguous 8-bit grayscale array (H, W), at least 32x32; else ValueError."""
    a = np.asarray(img)
    if a.ndim != 2 or a.dtype != np.uint8:
        raise ValueError(f'{name} must be an 8-bit grayscale image (H, W), got {a.dtype} {a.shape}')
    if a.shape[0] < 32 or a.shape[1] < 32:
        raise ValueError(f'{name} is too small: {a.shape[1]}x{a.shape[0]} (need 32x32)')
    return np.ascontiguousarray(a)


def check_intrinsics(K) -> np.ndarray:  # noqa: N803
    k = np.asarray(K, dtype=np.float64)
    if k.shape != (3, 3) or not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0:
        raise ValueError(f'K must be finite intrinsics of shape (3, 3) with fx, fy > 0, got {K!r}')
    return k


def gate_failure(fit: Fit, params: TrackerConfig) -> tuple[str | None, str]:
    """The first gate of the published fit (GATES order) that fit fails and why, or (None, '')."""
    p = params
    if fit.n_inliers < p.min_inliers:
        return 'min_inliers', f'{fit.n_inliers} inliers < min_inliers = {p.min_inliers}'
    if fit.inlier_ratio < p.min_inlier_ratio:
        return 'min_inlier_ratio', (f'inlier ratio {fit.inlier_ratio:.3f} < min_inlier_ratio = '
                                    f'{p.min_inlier_ratio:g}')
    if not fit.rms <= p.max_rms_px:
        return 'max_rms_px', f'RMS {fit.rms:.3f} px > max_rms_px = {p.max_rms_px:g}'
    if not fit.condition <= p.max_condition:
        return 'max_condition', f'condition {fit.condition:.4g} > max_condition = {p.max_condition:g}'
    if not fit.planar_residual <= p.max_planar_residual:
        return 'max_planar_residual', (f'planar-motion residual {fit.planar_residual:.4f} > '
                                       f'max_planar_residual = {p.max_planar_residual:g}')
    return None, ''


@dataclass(frozen=True)
class Attempt:
    """One fit (tracked, anchored or matched) before it becomes a TrackResult."""

    path: str
    fit: Fit | None
    pts_goal: np.ndarray
    pts_cur: np.ndarray
    gate: str | None
    reason: str
    anchored: bool = False
    n_points: int = 0
    # Goal -> current in delivered pixels, for warping and predicting points in the delivered
    # image: the fit's G for a pinhole lens, else its least-squares stand-in (_warp_homography).
    g_warp: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        return self.gate is None

    @classmethod
    def failed(cls, path: str, gate: str, reason: str, n_points: int = 0) -> Attempt:
        return cls(path, None, NO_POINTS, NO_POINTS, gate, reason, False, n_points)

    def result(self, timings: dict) -> TrackResult:
        f = self.fit
        if f is None:
            return empty_result('lost', self.gate, self.reason, self.path, timings, self.n_points)
        inl = f.inliers
        return TrackResult(
            state='tracking' if self.ok else 'lost', H=f.H.copy() if self.ok else None,
            G=f.G.copy(), gate=self.gate, reason=self.reason, path=self.path,
            anchored=self.anchored and self.ok, n_inliers=f.n_inliers, n_points=int(inl.shape[0]),
            inlier_ratio=f.inlier_ratio, rms=f.rms, condition=f.condition,
            planar_residual=f.planar_residual, pts_goal=self.pts_goal[inl],
            pts_cur=self.pts_cur[inl], timings=timings)


def empty_result(state: str, gate: str | None, reason: str, path: str, timings: dict,
                  n_points: int = 0) -> TrackResult:
    nan = float('nan')
    return TrackResult(state=state, H=None, G=None, gate=gate, reason=reason, path=path,
                       anchored=False, n_inliers=0, n_points=n_points, inlier_ratio=0.0, rms=nan,
                       condition=nan, planar_residual=nan, pts_goal=NO_POINTS, pts_cur=NO_POINTS,
                       timings=timings)
