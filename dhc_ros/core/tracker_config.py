"""The feature tracker's configuration: detectors, matchers, gates and their parameters.

TrackerConfig is the tracker's whole set of choices (core/feature_tracker.Tracker takes one);
tracker_node builds it from its parameter table (params/tracker_params.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from dhc_ros.core.robust_fit import FitConfig

__all__ = ['DETECTORS', 'GATES', 'MATCHERS', 'TrackerConfig', 'available_detectors', 'set_opencv_threads']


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
class TrackerConfig:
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
    fit: FitConfig = FitConfig()  # frozen, so sharing the default instance is safe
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
        if not isinstance(self.fit, FitConfig):
            return f'fit must be a FitConfig, got {type(self.fit).__name__}'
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
