"""The per-frame detect-and-match yardstick of `dhc bench tracker` (not product code).

What find_object_2d and RViMLab's h_vs do on every frame: keypoints and descriptors of the
whole image (ORB here), brute-force k-nearest-neighbour matching against the goal's
descriptors with Lowe's ratio test, a RANSAC homography on the matches, then (for the
comparison) the Euclidean H = K^-1 G K normalized as the tracker normalizes it. No state is
carried from frame to frame.
"""

from __future__ import annotations

import cv2
import numpy as np

from dhc_ros.core.homography import pixel_to_euclidean

__all__ = ['DetectMatchPeer']


class DetectMatchPeer:
    """ORB + ratio test + RANSAC on every frame, at the image's native size.

    Args:
        goal: goal image (H, W) uint8.
        K: intrinsics of the images (3, 3).
        n_features: ORB keypoints per image (the goal's too).
        ratio: ratio test threshold.
        reproj_threshold: RANSAC inlier threshold (px).
        min_inliers: fewer RANSAC inliers give no homography.
    """

    def __init__(self, goal: np.ndarray, K, n_features: int = 1000, ratio: float = 0.8,  # noqa: N803
                 reproj_threshold: float = 3.0, min_inliers: int = 12):
        self.K = np.asarray(K, dtype=float)
        self.orb = cv2.ORB_create(nfeatures=n_features)
        self.matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        self.ratio, self.threshold, self.min_inliers = ratio, reproj_threshold, min_inliers
        kps, self.goal_des = self.orb.detectAndCompute(goal, None)
        self.goal_pts = cv2.KeyPoint_convert(kps).reshape(-1, 2)

    def process(self, gray: np.ndarray) -> np.ndarray | None:
        """The Euclidean homography goal -> current of one image, or None."""
        kps, des = self.orb.detectAndCompute(gray, None)
        if des is None or len(kps) < 4:
            return None
        pairs = self.matcher.knnMatch(self.goal_des, des, k=2)
        good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < self.ratio * p[1].distance]
        if len(good) < self.min_inliers:
            return None
        pts = cv2.KeyPoint_convert(kps).reshape(-1, 2)
        src = self.goal_pts[[m.queryIdx for m in good]]
        dst = pts[[m.trainIdx for m in good]]
        cv2.setRNGSeed(0)
        g, mask = cv2.findHomography(src, dst, cv2.RANSAC, self.threshold, maxIters=2000, confidence=0.999)
        if g is None or mask is None or int(mask.sum()) < self.min_inliers:
            return None
        inl = mask.ravel().astype(bool)
        return pixel_to_euclidean(g, self.K, src[inl], dst[inl])
