"""The feature tracker: camera images to the gated Euclidean homography to the goal image.

Pure OpenCV and numpy (no rclpy), so the node, the experiments and offline bag processing
run exactly the same code.

Each frame's correspondences (tracked by optical flow, anchored on the goal image's corners,
or found by matching keypoints) are fitted by robust_fit.fit_homography, and the fit is
published only if it passes the quality gates (GATES). Debug drawing is in debug_draw.

Lens distortion (core/lens.py) is handled on the feature points, never on whole images: the
flow, the corners and the keypoints live in the delivered (distorted) image; the points are
undistorted just before each fit, so G, H and the RMS gate are the pinhole camera's. The
anchoring warp, which works on the delivered image, uses the homography between delivered
pixels that best fits the inliers (least squares): a local approximation that the flow against
the goal image then corrects. A tilted camera's fit gives the level camera's H (fit_homography's
`level`), so the planar-motion gate holds for it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

from dhc_ros.core.lens import Lens
from dhc_ros.core.robust_fit import Fit, FitParams, check_points, fit_homography, project_points

__all__ = [
    'DETECTORS',
    'GATES',
    'MATCHERS',
    'TrackResult',
    'Tracker',
    'TrackerParams',
    'available_detectors',
    'check_gray',
    'gate_failure',
    'set_opencv_threads',
    'spread_indices',
]


def set_opencv_threads(n: int) -> int:
    """OpenCV's worker threads for this process: n >= 1, or 0 for OpenCV's default (all cores).

    cv2.setNumThreads(0) itself means no worker threads (sequential), and a negative count the
    default; the tracker's `opencv_threads` parameter keeps 0 for the default. On 640x480
    images one thread is the fastest on a 2-core machine: the per-call cost of OpenCV's thread
    pool is larger than the work it splits. Returns the previous count.
    """
    if n < 0:
        raise ValueError(f'opencv_threads must be >= 0, got {n}')
    previous = cv2.getNumThreads()
    cv2.setNumThreads(n if n > 0 else -1)
    return previous


DETECTORS = ('orb', 'sift', 'akaze')
MATCHERS = ('ratio', 'cross')
# The quality gates, in the order they are checked; each is named after its parameter.
# min_contrast applies to the image, min_match_inliers to the coarse keypoint fit of the
# detection path, the others to the fit whose H is published.
GATES = ('min_contrast', 'min_match_inliers', 'min_inliers', 'min_inlier_ratio', 'max_rms_px',
         'max_condition', 'max_planar_residual')


def available_detectors() -> tuple[str, ...]:
    """The detectors this OpenCV build provides (AKAZE and SIFT are missing from some builds)."""
    have = {'orb': 'ORB_create', 'sift': 'SIFT_create', 'akaze': 'AKAZE_create'}
    return tuple(d for d in DETECTORS if hasattr(cv2, have[d]))


@dataclass(frozen=True)
class TrackerParams:
    """Parameters of the Tracker: features, matching, optical flow, fit and quality gates.

    Attributes:
        detector: 'orb' (default), 'sift' or 'akaze' (where the OpenCV build has them).
        n_features: most keypoints detected per camera image (AKAZE has no cap of its own
            and keeps its strongest).
        goal_features: most keypoints of the goal image. Matching costs n_features x
            goal_features descriptor comparisons; beyond a few hundred, more goal keypoints
            add few matches (the camera image, where the goal may be small, needs more).
        matcher: 'ratio' (Lowe's ratio test on the two nearest goal keypoints) or 'cross'
            (mutual nearest neighbours).
        ratio: the ratio test's threshold, in ]0, 1].
        min_goal_features: a goal image with fewer keypoints, or fewer corners, is refused.
        goal_corners: most sub-pixel corners taken from the goal image; they are the goal
            points of the tracks (keypoints only serve to find a coarse homography).
        lk_window: side of the Lucas-Kanade window in pixels (odd).
        lk_levels: pyramid levels above the full image for Lucas-Kanade.
        lk_max_iters: Lucas-Kanade iterations per level.
        lk_epsilon: Lucas-Kanade stop criterion (pixels of update).
        fb_max_error: forward-backward check of the flow against the goal image (anchoring):
            a corner whose backward flow misses its start by more than this many pixels is
            dropped; 0 disables the check.
        track_fb_check: apply the same check to the frame-to-frame flow too. Off by default:
            it costs a second flow (about as much again as the whole tracking step) and the
            robust fit rejects the tracks it would drop.
        min_tracks: fewest tracks that make a tracking step (or an anchoring) worth fitting.
        max_tracks: most tracks carried from frame to frame (spread over the image); bounds
            the cost of a tracking step (whose fixed part, the two image pyramids, costs
            about as much as 130 tracks).
        anchor_corners: most goal corners sought when anchoring (spread over the view). More
            than max_tracks: an anchoring after a detection starts from a coarse G, and far
            from the goal many corners are lost; the inliers then seed max_tracks tracks.
        anchor_interval: re-anchor the tracks on the goal image every this many tracked
            frames (removes optical-flow drift and replaces tracks that left the view);
            0 anchors only after detection or when tracking fails.
        anchor_rms_px: re-anchor when a tracked fit's RMS exceeds this many pixels: the
            flow has drifted (the fit degrades long before the max_rms_px gate fails).
        fit: the robust fit's parameters.
        min_contrast: gate: smallest standard deviation of the image's grey levels. A frame
            below it (dark, washed out, lens covered) is refused before any work, and the
            tracks survive it for the next frame: with a real sensor's noise of a grey level
            or two, such a frame's texture is mostly noise.
        min_match_inliers: gate: fewest inliers of the coarse fit to matched keypoints.
        min_inliers: gate: fewest inliers of an accepted fit.
        min_inlier_ratio: gate: smallest inliers / correspondences of an accepted fit.
        max_rms_px: gate: largest inlier reprojection RMS in pixels.
        max_condition: gate: largest condition number of the Euclidean H.
        max_planar_residual: gate: largest distance of H's middle row from [0, 1, 0]
            (planar motion in front of a vertical plane gives exactly [0, 1, 0], Eq. 7).
    """

    detector: str = 'orb'
    n_features: int = 1000
    goal_features: int = 300
    matcher: str = 'ratio'
    ratio: float = 0.8
    min_goal_features: int = 50
    goal_corners: int = 500
    lk_window: int = 11
    lk_levels: int = 3
    lk_max_iters: int = 20
    lk_epsilon: float = 0.03
    fb_max_error: float = 1.0
    track_fb_check: bool = False
    min_tracks: int = 40
    max_tracks: int = 120
    anchor_corners: int = 200
    anchor_interval: int = 20
    anchor_rms_px: float = 0.5
    fit: FitParams = FitParams()  # frozen, so sharing the default instance is safe
    min_contrast: float = 8.0
    min_match_inliers: int = 12
    min_inliers: int = 25
    min_inlier_ratio: float = 0.5
    max_rms_px: float = 1.5
    max_condition: float = 100.0
    max_planar_residual: float = 0.1

    def __post_init__(self):
        problem = self.problem()
        if problem:
            raise ValueError(problem)

    def problem(self) -> str | None:
        """Why these parameters are invalid (naming the parameter), or None."""
        if self.detector not in DETECTORS:
            return f'detector must be one of {DETECTORS}, got {self.detector!r}'
        if self.detector not in available_detectors():
            return f'detector {self.detector!r} is not in this OpenCV build ({cv2.__version__})'
        if self.matcher not in MATCHERS:
            return f'matcher must be one of {MATCHERS}, got {self.matcher!r}'
        if not isinstance(self.fit, FitParams):
            return f'fit must be a FitParams, got {type(self.fit).__name__}'
        checks = [
            ('n_features', 10 <= self.n_features <= 100_000, 'in [10, 100000]'),
            ('goal_features', 10 <= self.goal_features <= 100_000, 'in [10, 100000]'),
            ('ratio', 0.0 < self.ratio <= 1.0, 'in ]0, 1]'),
            ('min_goal_features', self.min_goal_features >= 4, '>= 4'),
            ('goal_corners', self.goal_corners >= self.min_goal_features, '>= min_goal_features'),
            ('lk_window', self.lk_window >= 5 and self.lk_window % 2 == 1, 'odd and >= 5'),
            ('lk_levels', 0 <= self.lk_levels <= 8, 'in [0, 8]'),
            ('lk_max_iters', 1 <= self.lk_max_iters <= 1000, 'in [1, 1000]'),
            ('lk_epsilon', np.isfinite(self.lk_epsilon) and self.lk_epsilon > 0, '> 0'),
            ('fb_max_error', np.isfinite(self.fb_max_error) and self.fb_max_error >= 0, '>= 0'),
            ('min_tracks', self.min_tracks >= 4, '>= 4'),
            ('max_tracks', self.max_tracks >= self.min_tracks, '>= min_tracks'),
            ('anchor_corners', self.anchor_corners >= self.min_tracks, '>= min_tracks'),
            ('anchor_interval', self.anchor_interval >= 0, '>= 0'),
            ('anchor_rms_px', np.isfinite(self.anchor_rms_px) and self.anchor_rms_px > 0, 'finite and > 0'),
            ('min_contrast', np.isfinite(self.min_contrast) and self.min_contrast >= 0, 'finite and >= 0'),
            ('min_match_inliers', self.min_match_inliers >= 4, '>= 4'),
            ('min_inliers', self.min_inliers >= 4, '>= 4 (a homography has 8 degrees of freedom)'),
            ('min_inlier_ratio', 0.0 <= self.min_inlier_ratio <= 1.0, 'in [0, 1]'),
            ('max_rms_px', np.isfinite(self.max_rms_px) and self.max_rms_px > 0, 'finite and > 0'),
            ('max_condition', self.max_condition >= 1.0, '>= 1'),
            ('max_planar_residual', self.max_planar_residual > 0, '> 0'),
        ]
        for name, ok, rule in checks:
            if not ok:
                return f'{name} must be {rule}, got {getattr(self, name)}'
        return self.fit.problem()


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


_NO_PTS = np.zeros((0, 2))


def check_gray(img, name: str) -> np.ndarray:
    """The image as a contiguous 8-bit grayscale array (H, W), at least 32x32; else ValueError."""
    a = np.asarray(img)
    if a.ndim != 2 or a.dtype != np.uint8:
        raise ValueError(f'{name} must be an 8-bit grayscale image (H, W), got {a.dtype} {a.shape}')
    if a.shape[0] < 32 or a.shape[1] < 32:
        raise ValueError(f'{name} is too small: {a.shape[1]}x{a.shape[0]} (need 32x32)')
    return np.ascontiguousarray(a)


def _check_k(K) -> np.ndarray:  # noqa: N803
    k = np.asarray(K, dtype=np.float64)
    if k.shape != (3, 3) or not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0:
        raise ValueError(f'K must be finite intrinsics of shape (3, 3) with fx, fy > 0, got {K!r}')
    return k



def spread_indices(pts, k: int, width: int, height: int, grid: tuple[int, int] = (8, 6)) -> np.ndarray:
    """Indices of at most k points spread over the image (round robin over grid cells).

    Points earlier in `pts` win within a cell, so the choice is deterministic.

    Args:
        pts: points in pixels, shape (N, 2).
        k: how many to keep.
        width: image width in pixels.
        height: image height in pixels.
        grid: cells across and down.

    Returns:
        Sorted indices into pts, shape (min(N, k),).
    """
    p = check_points(pts, 'pts')
    n = p.shape[0]
    if n <= k:
        return np.arange(n)
    cx = np.clip((p[:, 0] * grid[0] / width).astype(int), 0, grid[0] - 1)
    cy = np.clip((p[:, 1] * grid[1] / height).astype(int), 0, grid[1] - 1)
    cell = cy * grid[0] + cx
    order = np.argsort(cell, kind='stable')
    # Rank of each point within its cell is the round-robin key.
    starts = np.searchsorted(cell[order], cell[order], side='left')
    rank = np.empty(n, dtype=int)
    rank[order] = np.arange(n) - starts
    pick = np.lexsort((np.arange(n), rank))[:k]
    return np.sort(pick)


def _match_brightness(img: np.ndarray, ref: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Give img the mean and spread of ref around pts (N, 2) by a gain and an offset.

    Lucas-Kanade assumes constant brightness; against the goal image, taken at another time
    or exposure, that holds only after this correction. The statistics come from the box
    around the points, where both images show the goal.
    """
    h, w = img.shape
    x0, y0 = np.clip(np.floor(pts.min(axis=0)).astype(int), 0, [w - 1, h - 1])
    x1, y1 = np.clip(np.ceil(pts.max(axis=0)).astype(int) + 1, 1, [w, h])
    m_i, s_i = cv2.meanStdDev(img[y0:y1, x0:x1])
    m_r, s_r = cv2.meanStdDev(ref[y0:y1, x0:x1])
    m_i, s_i, m_r, s_r = float(m_i[0, 0]), float(s_i[0, 0]), float(m_r[0, 0]), float(s_r[0, 0])
    if s_i < 1.0 or s_r < 1.0:
        return img  # (nearly) flat: nothing to match, and the flow will fail on its own
    gain = s_r / s_i
    if abs(gain - 1.0) < 0.02 and abs(m_r - m_i) < 2.0:
        return img
    return cv2.convertScaleAbs(img, alpha=gain, beta=m_r - gain * m_i)


def _goal_px_per_image_px(g: np.ndarray, x: np.ndarray) -> float:
    """How many goal pixels one image pixel spans near goal point x (2,), for G goal -> image."""
    u = g @ np.array([x[0], x[1], 1.0])
    # Jacobian of the perspective map at x: (G[:2, :2] - q G[2, :2]) / w with q the image point.
    jac = (g[:2, :2] - np.outer(u[:2] / u[2], g[2, :2])) / u[2]
    det = abs(float(np.linalg.det(jac)))
    return 1.0 / np.sqrt(det) if det > 1e-12 else 1.0


def _warp_homography(pts_goal: np.ndarray, pts_cur: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """The homography between delivered pixels that best fits inlier correspondences (N, 2).

    Through a distorting lens the map goal -> current in delivered pixels is no homography;
    this least-squares one is what the anchoring warp and the view predictions need (the flow
    against the goal image removes what it misses). `fallback` (the ideal G) if none fits.
    """
    g, _ = cv2.findHomography(pts_goal, pts_cur, 0)
    if g is None or not np.all(np.isfinite(g)) or abs(g[2, 2]) < 1e-12:
        return fallback
    return g / g[2, 2]


def gate_failure(fit: Fit, params: TrackerParams) -> tuple[str | None, str]:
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
class _Attempt:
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
    def failed(cls, path: str, gate: str, reason: str, n_points: int = 0) -> _Attempt:
        return cls(path, None, _NO_PTS, _NO_PTS, gate, reason, False, n_points)

    def result(self, timings: dict) -> TrackResult:
        f = self.fit
        if f is None:
            return _empty_result('lost', self.gate, self.reason, self.path, timings, self.n_points)
        inl = f.inliers
        return TrackResult(
            state='tracking' if self.ok else 'lost', H=f.H.copy() if self.ok else None,
            G=f.G.copy(), gate=self.gate, reason=self.reason, path=self.path,
            anchored=self.anchored and self.ok, n_inliers=f.n_inliers, n_points=int(inl.shape[0]),
            inlier_ratio=f.inlier_ratio, rms=f.rms, condition=f.condition,
            planar_residual=f.planar_residual, pts_goal=self.pts_goal[inl],
            pts_cur=self.pts_cur[inl], timings=timings)


def _empty_result(state: str, gate: str | None, reason: str, path: str, timings: dict,
                  n_points: int = 0) -> TrackResult:
    nan = float('nan')
    return TrackResult(state=state, H=None, G=None, gate=gate, reason=reason, path=path,
                       anchored=False, n_inliers=0, n_points=n_points, inlier_ratio=0.0, rms=nan,
                       condition=nan, planar_residual=nan, pts_goal=_NO_PTS, pts_cur=_NO_PTS,
                       timings=timings)


class Tracker:
    """Goal image -> tracked correspondences -> gated Euclidean homography, one image at a time.

    The goal image gives keypoints (to find the goal in any view) and sub-pixel corners (the
    goal points of the correspondences). Each call of process() takes one of two paths:

    * track: the correspondences of the last accepted frame are followed from the previous
      image with pyramidal Lucas-Kanade optical flow (forward-backward checked) and fitted.
      This is the cheap path that most frames take.
    * detect: keypoints of the image are matched to the goal's, fitted coarsely, and the
      tracks are anchored with that coarse G. Taken when there are no tracks, or when the
      tracks and their anchoring both fail.

    Anchoring warps the image into the goal's frame with the current G and finds each goal
    corner there by optical flow against the goal image itself: the correspondences are then
    as precise as the corners, free of the keypoints' scale quantization and of the drift of
    frame-to-frame flow. It follows every detection, every anchor_interval tracked frames, and
    any tracking step with too few surviving tracks or a failed gate.

    A fit is published only if it passes every gate (GATES). Results are deterministic for a
    given image sequence: OpenCV's detectors, matchers and flow are, and the robust fit is
    seeded before each call.
    """

    def __init__(self, goal_gray, K, params: TrackerParams | None = None,  # noqa: N803
                 lens: Lens | None = None, level: np.ndarray | None = None):
        """Build a tracker for intrinsics K, shape (3, 3), and a goal image (H, W) uint8 or None.

        `lens` (its K replaces K) and `level` are as set_lens and set_level_rotation take them.

        Raises:
            ValueError: on bad intrinsics or parameters, or a goal image that is refused
                (see set_goal).
        """
        self.params = TrackerParams() if params is None else params
        if not isinstance(self.params, TrackerParams):
            raise ValueError(f'params must be TrackerParams, got {type(self.params).__name__}')
        self.K = _check_k(K)
        self.lens: Lens | None = None
        self.level: np.ndarray | None = None
        if lens is not None:
            self.set_lens(lens)
        self.set_level_rotation(level)
        self._detector = self._make_detector(self.params.n_features)
        self._goal_detector = self._make_detector(self.params.goal_features)
        self._norm = cv2.NORM_L2 if self.params.detector == 'sift' else cv2.NORM_HAMMING
        self._matcher = cv2.BFMatcher(self._norm, crossCheck=True)
        self._goal: np.ndarray | None = None
        self._goal_pts = _NO_PTS
        self._goal_des: np.ndarray | None = None
        self._goal_corners = _NO_PTS
        self._blurred: dict[int, np.ndarray] = {}
        self.reset()
        if goal_gray is not None:
            self.set_goal(goal_gray)

    # -- set-up ----------------------------------------------------------------------------

    def _make_detector(self, n: int):
        p = self.params
        if p.detector == 'orb':
            return cv2.ORB_create(nfeatures=n)
        if p.detector == 'sift':
            return cv2.SIFT_create(nfeatures=n)
        return cv2.AKAZE_create()

    def _keypoints(self, gray: np.ndarray, goal: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """Keypoint positions (N, 2) and descriptors (N, D) of one image."""
        detector = self._goal_detector if goal else self._detector
        if self.params.detector == 'akaze':
            n = self.params.goal_features if goal else self.params.n_features
            kps = detector.detect(gray, None)
            if len(kps) > n:
                # AKAZE has no cap; keep the strongest (ties broken by position: deterministic).
                kps = sorted(kps, key=lambda kp: (-kp.response, kp.pt))[:n]
            if not kps:
                return _NO_PTS, None
            kps, des = detector.compute(gray, kps)
        else:
            # One call: detect() then compute() would build the scale pyramid twice.
            kps, des = detector.detectAndCompute(gray, None)
        if des is None or not kps:
            return _NO_PTS, None
        return cv2.KeyPoint_convert(kps).astype(np.float64).reshape(-1, 2), des

    def _corners(self, gray: np.ndarray) -> np.ndarray:
        """Sub-pixel Shi-Tomasi corners (N, 2) of the goal image."""
        c = cv2.goodFeaturesToTrack(gray, maxCorners=self.params.goal_corners, qualityLevel=0.01,
                                    minDistance=8, blockSize=7)
        if c is None:
            return _NO_PTS
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
        c = cv2.cornerSubPix(gray, c.astype(np.float32), (5, 5), (-1, -1), crit)
        return c.reshape(-1, 2).astype(np.float64)

    @property
    def has_goal(self) -> bool:
        """Whether a goal image is set."""
        return self._goal is not None

    @property
    def goal_image(self) -> np.ndarray | None:
        """The goal image (H, W) uint8, or None."""
        return self._goal

    @property
    def n_goal_features(self) -> tuple[int, int]:
        """Keypoints and corners of the goal image."""
        return int(self._goal_pts.shape[0]), int(self._goal_corners.shape[0])

    def set_goal(self, goal_gray) -> tuple[int, int]:
        """Make an 8-bit grayscale image (H, W) the goal; returns its keypoints and corners.

        Raises:
            ValueError: naming the reason, if the image is not (H, W) uint8 or has fewer than
                min_goal_features keypoints or corners; the previous goal, if any, is kept.
        """
        g = check_gray(goal_gray, 'goal image')
        pts, des = self._keypoints(g, goal=True)
        corners = self._corners(g)
        need = self.params.min_goal_features
        for what, n in ((f'{self.params.detector} keypoints', pts.shape[0]), ('corners', corners.shape[0])):
            if n < need:
                raise ValueError(f'goal image has {n} {what}, fewer than min_goal_features = {need} '
                                 f'(too little texture, or a blurred or dark image)')
        self._goal, self._goal_pts, self._goal_des, self._goal_corners = g.copy(), pts, des, corners
        self._blurred = {}
        self.reset()
        return pts.shape[0], corners.shape[0]

    def set_intrinsics(self, K) -> None:  # noqa: N803
        """Use new intrinsics K, shape (3, 3), of a pinhole camera from the next frame on."""
        self.K = _check_k(K)
        self.lens = None

    def set_lens(self, lens: Lens) -> None:
        """Use this lens (its K, and its distortion on the points) from the next frame on."""
        self.K = _check_k(lens.K)
        # A pinhole lens touches no point: None keeps the code path of plain intrinsics.
        self.lens = None if lens.is_pinhole else lens

    def set_level_rotation(self, level: np.ndarray | None) -> None:
        """Publish the level camera's H: R (3, 3) from camera_mount.CameraMount.level_rotation.

        None, or the identity, publishes the camera's own H (the code path of a level camera).
        """
        if level is None:
            self.level = None
            return
        r = np.asarray(level, dtype=np.float64)
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-9) \
                or not np.linalg.det(r) > 0:
            raise ValueError(f'level rotation must be a rotation matrix (3, 3), got {level!r}')
        self.level = None if np.array_equal(r, np.eye(3)) else r

    def reset(self) -> None:
        """Forget the tracks: the next frame takes the detection path."""
        self._tracks_goal = _NO_PTS
        self._tracks_cur = _NO_PTS
        self._prev: np.ndarray | None = None
        self._last_g: np.ndarray | None = None
        self._since_anchor = 0

    # -- one frame ---------------------------------------------------------------------------

    def process(self, gray) -> TrackResult:
        """Estimate the homography of one 8-bit grayscale image (H, W) of the goal's size.

        Raises:
            ValueError: if the image is not (H, W) uint8 or its size differs from the goal's.
        """
        t_start = time.perf_counter()
        img = check_gray(gray, 'image')
        timings = {'track': 0.0, 'anchor': 0.0, 'detect': 0.0, 'total': 0.0}
        if self._goal is None:
            timings['total'] = (time.perf_counter() - t_start) * 1e3
            return _empty_result('no_goal', None, 'no goal image', 'none', timings)
        if img.shape != self._goal.shape:
            raise ValueError(f'image size {img.shape[1]}x{img.shape[0]} differs from the goal '
                             f'image size {self._goal.shape[1]}x{self._goal.shape[0]}')
        p = self.params
        contrast = float(cv2.meanStdDev(img[::4, ::4])[1][0, 0])
        if contrast < p.min_contrast:
            timings['total'] = (time.perf_counter() - t_start) * 1e3
            return _empty_result('lost', 'min_contrast', f'grey-level spread {contrast:.2f} < '
                                 f'min_contrast = {p.min_contrast:g}', 'none', timings)
        attempt = None
        if self._prev is not None and self._last_g is not None:
            t = time.perf_counter()
            attempt = self._track(img)
            timings['track'] = (time.perf_counter() - t) * 1e3
            due = (p.anchor_interval > 0 and self._since_anchor + 1 >= p.anchor_interval) or (
                attempt.ok and attempt.fit.rms > p.anchor_rms_px)
            if not attempt.ok or due:
                guess = attempt.g_warp if attempt.ok else self._last_g
                t = time.perf_counter()
                anchored = self._anchor(img, guess, 'track')
                timings['anchor'] = (time.perf_counter() - t) * 1e3
                # A failed periodic anchoring leaves a good tracking step standing.
                if anchored.ok or not attempt.ok:
                    attempt = anchored
        if attempt is None or not attempt.ok:
            t = time.perf_counter()
            attempt = self._detect(img)
            timings['detect'] = (time.perf_counter() - t) * 1e3
        self._keep(img, attempt)
        timings['total'] = (time.perf_counter() - t_start) * 1e3
        return attempt.result(timings)

    def _keep(self, img: np.ndarray, attempt: _Attempt) -> None:
        """Carry the accepted correspondences over to the next frame."""
        # A copy: the caller may reuse its frame buffer for the next image.
        self._prev = img.copy()
        if not attempt.ok:
            self._tracks_goal, self._tracks_cur, self._last_g = _NO_PTS, _NO_PTS, None
            return
        inl = attempt.fit.inliers
        goal_in, cur_in = attempt.pts_goal[inl], attempt.pts_cur[inl]
        keep = spread_indices(cur_in, self.params.max_tracks, img.shape[1], img.shape[0])
        self._tracks_goal, self._tracks_cur = goal_in[keep], cur_in[keep]
        self._last_g = attempt.g_warp
        self._since_anchor = 0 if attempt.anchored else self._since_anchor + 1

    def _flow(self, prev: np.ndarray, nxt: np.ndarray, pts: np.ndarray,
              fb_check: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Pyramidal Lucas-Kanade of pts (N, 2) from prev to nxt: new points and a valid mask.

        A point is valid if the flow converged, the backward flow returns within fb_max_error
        pixels (when fb_check and fb_max_error > 0), and it stays inside the image.
        """
        p = self.params
        win = (p.lk_window, p.lk_window)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, p.lk_max_iters, p.lk_epsilon)
        start = pts.astype(np.float32).reshape(-1, 1, 2)
        cur, st, _ = cv2.calcOpticalFlowPyrLK(prev, nxt, start, None, winSize=win,
                                              maxLevel=p.lk_levels, criteria=crit)
        ok = st.reshape(-1) == 1
        if fb_check and p.fb_max_error > 0:
            back, st_b, _ = cv2.calcOpticalFlowPyrLK(nxt, prev, cur, None, winSize=win,
                                                     maxLevel=p.lk_levels, criteria=crit)
            fb = np.linalg.norm((back - start).reshape(-1, 2), axis=1)
            ok &= (st_b.reshape(-1) == 1) & (fb <= p.fb_max_error)
        cur = cur.reshape(-1, 2).astype(np.float64)
        h, w = nxt.shape
        ok &= (cur[:, 0] >= 0) & (cur[:, 0] <= w - 1) & (cur[:, 1] >= 0) & (cur[:, 1] <= h - 1)
        return cur, ok

    def _fit_points(self, pts_goal: np.ndarray, pts_cur: np.ndarray
                    ) -> tuple[Fit | None, np.ndarray | None, np.ndarray, np.ndarray]:
        """Fit delivered-pixel correspondences: (fit, its G in delivered pixels, the points used).

        With a distorting lens the fit sees the undistorted points (a point the lens cannot
        have produced is left out); a pinhole lens's points go to the fit as they are.
        """
        if self.lens is None:
            fit = fit_homography(pts_goal, pts_cur, self.K, self.params.fit, self.level) \
                if pts_goal.shape[0] >= 4 else None
            return fit, None if fit is None else fit.G, pts_goal, pts_cur
        ideal_goal = self.lens.undistort_points(pts_goal)
        ideal_cur = self.lens.undistort_points(pts_cur)
        ok = np.isfinite(ideal_goal).all(axis=1) & np.isfinite(ideal_cur).all(axis=1)
        if not ok.all():
            pts_goal, pts_cur = pts_goal[ok], pts_cur[ok]
            ideal_goal, ideal_cur = ideal_goal[ok], ideal_cur[ok]
        if pts_goal.shape[0] < 4:
            return None, None, pts_goal, pts_cur
        fit = fit_homography(ideal_goal, ideal_cur, self.K, self.params.fit, self.level)
        if fit is None:
            return None, None, pts_goal, pts_cur
        return fit, _warp_homography(pts_goal[fit.inliers], pts_cur[fit.inliers], fit.G), pts_goal, pts_cur

    def _fit(self, pts_goal: np.ndarray, pts_cur: np.ndarray, path: str, anchored: bool = False,
             few_gate: str = 'min_inliers') -> _Attempt:
        n = pts_goal.shape[0]
        fit, g_warp, pts_goal, pts_cur = self._fit_points(pts_goal, pts_cur)
        if fit is None:
            return _Attempt.failed(path, few_gate, f'no homography fits the {n} correspondences', n)
        gate, reason = gate_failure(fit, self.params)
        return _Attempt(path, fit, pts_goal, pts_cur, gate, reason, anchored, g_warp=g_warp)

    def _track(self, img: np.ndarray) -> _Attempt:
        """Optical flow of the tracks from the previous image, then a fit."""
        cur, ok = self._flow(self._prev, img, self._tracks_cur, self.params.track_fb_check)
        n = int(np.count_nonzero(ok))
        if n < self.params.min_tracks:
            return _Attempt.failed('track', 'min_inliers', f'{n} tracks survived the optical flow '
                                   f'(min_tracks = {self.params.min_tracks})', n)
        return self._fit(self._tracks_goal[ok], cur[ok], 'track')

    def _anchor(self, img: np.ndarray, g0: np.ndarray, path: str) -> _Attempt:
        """Goal corners found in the image by optical flow against the goal image, then a fit.

        The image warped into the goal's frame by g0 differs from the goal image only by g0's
        error, so Lucas-Kanade from the goal image finds where each goal corner really is.
        When most corners are lost, g0 was off by more than the flow reaches outside some
        region; the fit is right at least there, so the corners are chosen and found again
        with it (at most three passes). The best accepted pass is returned.
        """
        best = None
        attempt = None
        for _ in range(3):
            goal_pts = self._corners_in_view(g0, img.shape)
            if goal_pts.shape[0] < self.params.min_tracks:
                attempt = _Attempt.failed(path, 'min_inliers', f'{goal_pts.shape[0]} goal corners in view '
                                          f'(min_tracks = {self.params.min_tracks})', goal_pts.shape[0])
                break
            attempt = self._anchor_once(img, g0, goal_pts, path)
            if not attempt.ok:
                break
            if best is None or attempt.fit.n_inliers > best.fit.n_inliers:
                best = attempt
            if attempt.fit.n_inliers >= 0.5 * goal_pts.shape[0]:
                break
            g0 = attempt.g_warp
        return best if best is not None else attempt

    def _corners_in_view(self, g0: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """Goal corners (N, 2) whose flow window maps into the image under g0, spread out."""
        p = self.params
        h, w = shape
        corners = self._goal_corners
        # The whole window (with a window's margin for the coarse pyramid levels) must come
        # from inside the image, or the warp's black border would pull the flow.
        half = p.lk_window
        inside = np.ones(corners.shape[0], dtype=bool)
        for dx, dy in ((-half, -half), (half, -half), (half, half), (-half, half)):
            q = project_points(g0, corners + (dx, dy))
            with np.errstate(invalid='ignore'):
                inside &= (q[:, 0] >= 0) & (q[:, 0] <= w - 1) & (q[:, 1] >= 0) & (q[:, 1] <= h - 1)
        goal_pts = corners[inside]
        keep = spread_indices(project_points(g0, goal_pts), p.anchor_corners, w, h)
        return goal_pts[keep]

    def _anchor_once(self, img: np.ndarray, g0: np.ndarray, goal_pts: np.ndarray, path: str) -> _Attempt:
        h, w = img.shape
        warped = cv2.warpPerspective(img, g0, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        template = self._goal_at_scale(_goal_px_per_image_px(g0, goal_pts.mean(axis=0)))
        warped = _match_brightness(warped, template, goal_pts)
        moved, ok = self._flow(template, warped, goal_pts)
        n = int(np.count_nonzero(ok))
        if n < self.params.min_tracks:
            return _Attempt.failed(path, 'min_inliers', f'{n} goal corners found by optical flow '
                                   f'(min_tracks = {self.params.min_tracks})', n)
        return self._fit(goal_pts[ok], project_points(g0, moved[ok]), path, anchored=True)

    def _goal_at_scale(self, scale: float) -> np.ndarray:
        """The goal image blurred to the detail an image seeing it `scale` times smaller has.

        Warped into the goal's frame, such an image is an s-fold enlargement that lacks the
        goal's finest detail; Lucas-Kanade between the two would chase detail that is not
        there. The extra blur sigma = 0.5 sqrt(s^2 - 1) goal pixels gives the goal the same
        half-pixel blur as the image has. Cached per scale step of ~12 %.
        """
        if scale < 1.25:
            return self._goal
        key = int(round(np.log(scale) / np.log(1.125)))
        img = self._blurred.get(key)
        if img is None:
            sigma = 0.5 * np.sqrt(1.125 ** (2 * key) - 1.0)
            img = cv2.GaussianBlur(self._goal, (0, 0), sigma)
            if len(self._blurred) > 16:
                self._blurred.clear()
            self._blurred[key] = img
        return img

    def _detect(self, img: np.ndarray) -> _Attempt:
        """Keypoints matched to the goal's, a coarse fit, then anchoring with it."""
        p = self.params
        pts, des = self._keypoints(img)
        if des is None or pts.shape[0] < 2:
            return _Attempt.failed('detect', 'min_match_inliers', f'{pts.shape[0]} keypoints in the image')
        if p.matcher == 'cross':
            found = self._matcher.match(des, self._goal_des)
            q = np.array([m.queryIdx for m in found], dtype=int)
            t = np.array([m.trainIdx for m in found], dtype=int)
        else:
            # The two nearest goal keypoints of each image keypoint as arrays (the goal has at
            # least min_goal_features >= 4): the same pairs as BFMatcher.knnMatch, without a
            # Python object per match.
            dtype = cv2.CV_32F if self._norm == cv2.NORM_L2 else cv2.CV_32S
            dist, nearest = cv2.batchDistance(des, self._goal_des, dtype, normType=self._norm, K=2)
            q = np.flatnonzero(dist[:, 0] < p.ratio * dist[:, 1])
            t = nearest[q, 0].astype(int)
        goal_pts, cur_pts = self._goal_pts[t], pts[q]
        coarse, g_coarse, _, _ = self._fit_points(goal_pts, cur_pts)
        if coarse is None or coarse.n_inliers < p.min_match_inliers:
            n_in = 0 if coarse is None else coarse.n_inliers
            return _Attempt.failed('detect', 'min_match_inliers',
                                   f'{n_in} of {len(q)} keypoint matches fit a homography '
                                   f'(min_match_inliers = {p.min_match_inliers})', len(q))
        # The keypoint fit itself is never published: its points are quantized by the scale
        # they were found at (errors of several pixels at a distance), which no gate can see.
        return self._anchor(img, g_coarse, 'detect')
