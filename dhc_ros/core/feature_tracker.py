"""The feature tracker: camera images to the gated Euclidean homography to the goal image.

Pure OpenCV and numpy (no rclpy), so the node, the experiments and offline bag processing
run exactly the same code.

Each frame's correspondences (tracked by optical flow, anchored on the goal image's corners,
or found by matching keypoints) are fitted by robust_fit.fit_homography, and the fit is
published only if it passes the quality gates (GATES, core/tracker_gates.py). Its
configuration is core/tracker_config.py; debug drawing is in debug_draw.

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

import cv2
import numpy as np

from dhc_ros.core.lens import Lens
from dhc_ros.core.robust_fit import Fit, check_points, fit_homography, project_points
from dhc_ros.core.tracker_config import TrackerConfig
from dhc_ros.core.tracker_gates import (
    NO_POINTS,
    Attempt,
    TrackResult,
    check_gray,
    check_intrinsics,
    empty_result,
    gate_failure,
)

__all__ = ['Tracker', 'spread_indices']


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

    def __init__(self, goal_gray, K, params: TrackerConfig | None = None,  # noqa: N803
                 lens: Lens | None = None, level: np.ndarray | None = None):
        """Build a tracker for intrinsics K, shape (3, 3), and a goal image (H, W) uint8 or None.

        `lens` (its K replaces K) and `level` are as set_lens and set_level_rotation take them.

        Raises:
            ValueError: on bad intrinsics or parameters, or a goal image that is refused
                (see set_goal).
        """
        self.params = TrackerConfig() if params is None else params
        if not isinstance(self.params, TrackerConfig):
            raise ValueError(f'params must be TrackerConfig, got {type(self.params).__name__}')
        self.K = check_intrinsics(K)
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
        self._goal_region: np.ndarray | None = None
        self._goal_pts = NO_POINTS
        self._goal_des: np.ndarray | None = None
        self._goal_corners = NO_POINTS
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

    def _keypoints(self, gray: np.ndarray, goal: bool = False, mask: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray | None]:
        """Keypoint positions (N, 2) and descriptors (N, D) of one image (only inside mask, if given)."""
        detector = self._goal_detector if goal else self._detector
        if self.params.detector == 'akaze':
            n = self.params.goal_features if goal else self.params.n_features
            kps = detector.detect(gray, mask)
            if len(kps) > n:
                # AKAZE has no cap; keep the strongest (ties broken by position: deterministic).
                kps = sorted(kps, key=lambda kp: (-kp.response, kp.pt))[:n]
            if not kps:
                return NO_POINTS, None
            kps, des = detector.compute(gray, kps)
        else:
            # One call: detect() then compute() would build the scale pyramid twice.
            kps, des = detector.detectAndCompute(gray, mask)
        if des is None or not kps:
            return NO_POINTS, None
        return cv2.KeyPoint_convert(kps).astype(np.float64).reshape(-1, 2), des

    def _corners(self, gray: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Sub-pixel Shi-Tomasi corners (N, 2) of the goal image (only inside mask, if given)."""
        c = cv2.goodFeaturesToTrack(gray, maxCorners=self.params.goal_corners, qualityLevel=0.01,
                                    minDistance=8, blockSize=7, mask=mask)
        if c is None:
            return NO_POINTS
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
    def goal_region(self) -> np.ndarray | None:
        """The goal's region mask (set_goal), or None: the whole image."""
        return self._goal_region

    @property
    def n_goal_features(self) -> tuple[int, int]:
        """Keypoints and corners of the goal image."""
        return int(self._goal_pts.shape[0]), int(self._goal_corners.shape[0])

    def set_goal(self, goal_gray, region: np.ndarray | None = None) -> tuple[int, int]:
        """Make an 8-bit grayscale image (H, W) the goal; returns its keypoints and corners.

        region: a uint8 mask (H, W), nonzero where the goal's plane is: only features inside it
        are goal features (a route key at a corner sees two walls, and the robust fit would
        follow whichever has more inliers; docs/route.md). None: the whole image.

        Raises:
            ValueError: naming the reason, if the image is not (H, W) uint8, the region is not
                a mask of its size, or it has fewer than min_goal_features keypoints or corners
                (inside the region); the previous goal, if any, is kept.
        """
        g = check_gray(goal_gray, 'goal image')
        if region is not None:
            region = np.asarray(region)
            if region.shape != g.shape or region.dtype != np.uint8:
                raise ValueError(f'goal region must be a uint8 mask of the goal image size {g.shape[1]}x'
                                 f'{g.shape[0]}, got {region.dtype} {region.shape}')
        pts, des = self._keypoints(g, goal=True, mask=region)
        corners = self._corners(g, region)
        need = self.params.min_goal_features
        for what, n in ((f'{self.params.detector} keypoints', pts.shape[0]), ('corners', corners.shape[0])):
            if n < need:
                raise ValueError(f'goal image has {n} {what}, fewer than min_goal_features = {need} '
                                 f'(too little texture, or a blurred or dark image)')
        self._goal, self._goal_pts, self._goal_des, self._goal_corners = g.copy(), pts, des, corners
        self._goal_region = None if region is None else region.copy()
        self._blurred = {}
        self.reset()
        return pts.shape[0], corners.shape[0]

    def set_intrinsics(self, K) -> None:  # noqa: N803
        """Use new intrinsics K, shape (3, 3), of a pinhole camera from the next frame on."""
        self.K = check_intrinsics(K)
        self.lens = None

    def set_lens(self, lens: Lens) -> None:
        """Use this lens (its K, and its distortion on the points) from the next frame on."""
        self.K = check_intrinsics(lens.K)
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
        self._tracks_goal = NO_POINTS
        self._tracks_cur = NO_POINTS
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
            return empty_result('no_goal', None, 'no goal image', 'none', timings)
        if img.shape != self._goal.shape:
            raise ValueError(f'image size {img.shape[1]}x{img.shape[0]} differs from the goal '
                             f'image size {self._goal.shape[1]}x{self._goal.shape[0]}')
        p = self.params
        contrast = float(cv2.meanStdDev(img[::4, ::4])[1][0, 0])
        if contrast < p.min_contrast:
            timings['total'] = (time.perf_counter() - t_start) * 1e3
            return empty_result('lost', 'min_contrast', f'grey-level spread {contrast:.2f} < '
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

    def _keep(self, img: np.ndarray, attempt: Attempt) -> None:
        """Carry the accepted correspondences over to the next frame."""
        # A copy: the caller may reuse its frame buffer for the next image.
        self._prev = img.copy()
        if not attempt.ok:
            self._tracks_goal, self._tracks_cur, self._last_g = NO_POINTS, NO_POINTS, None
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
             few_gate: str = 'min_inliers') -> Attempt:
        n = pts_goal.shape[0]
        fit, g_warp, pts_goal, pts_cur = self._fit_points(pts_goal, pts_cur)
        if fit is None:
            return Attempt.failed(path, few_gate, f'no homography fits the {n} correspondences', n)
        gate, reason = gate_failure(fit, self.params)
        return Attempt(path, fit, pts_goal, pts_cur, gate, reason, anchored, g_warp=g_warp)

    def _track(self, img: np.ndarray) -> Attempt:
        """Optical flow of the tracks from the previous image, then a fit."""
        cur, ok = self._flow(self._prev, img, self._tracks_cur, self.params.track_fb_check)
        n = int(np.count_nonzero(ok))
        if n < self.params.min_tracks:
            return Attempt.failed('track', 'min_inliers', f'{n} tracks survived the optical flow '
                                   f'(min_tracks = {self.params.min_tracks})', n)
        return self._fit(self._tracks_goal[ok], cur[ok], 'track')

    def _anchor(self, img: np.ndarray, g0: np.ndarray, path: str) -> Attempt:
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
                attempt = Attempt.failed(path, 'min_inliers', f'{goal_pts.shape[0]} goal corners in view '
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

    def _anchor_once(self, img: np.ndarray, g0: np.ndarray, goal_pts: np.ndarray, path: str) -> Attempt:
        h, w = img.shape
        warped = cv2.warpPerspective(img, g0, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        template = self._goal_at_scale(_goal_px_per_image_px(g0, goal_pts.mean(axis=0)))
        warped = _match_brightness(warped, template, goal_pts)
        moved, ok = self._flow(template, warped, goal_pts)
        n = int(np.count_nonzero(ok))
        if n < self.params.min_tracks:
            return Attempt.failed(path, 'min_inliers', f'{n} goal corners found by optical flow '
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

    def _detect(self, img: np.ndarray) -> Attempt:
        """Keypoints matched to the goal's, a coarse fit, then anchoring with it."""
        p = self.params
        pts, des = self._keypoints(img)
        if des is None or pts.shape[0] < 2:
            return Attempt.failed('detect', 'min_match_inliers', f'{pts.shape[0]} keypoints in the image')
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
            return Attempt.failed('detect', 'min_match_inliers',
                                   f'{n_in} of {len(q)} keypoint matches fit a homography '
                                   f'(min_match_inliers = {p.min_match_inliers})', len(q))
        # The keypoint fit itself is never published: its points are quantized by the scale
        # they were found at (errors of several pixels at a distance), which no gate can see.
        return self._anchor(img, g_coarse, 'detect')
