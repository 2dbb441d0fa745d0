"""Processing at a reduced width: the image downscaled with INTER_AREA, the intrinsics scaled to match.

Pixel-centre convention (OpenCV's and ROS's): pixel u covers [u - 1/2, u + 1/2], so an image
of width w spans [-1/2, w - 1/2]. Resizing it to width w' maps that span onto [-1/2, w' - 1/2]:
x' + 1/2 = s (x + 1/2) with s = w' / w. A point of the plane at u = fx X/Z + cx thus lands at
u' = s fx X/Z + s (cx + 1/2) - 1/2, which is the projection with

    fx' = s fx,    cx' = s (cx + 1/2) - 1/2      (the same with fy, cy and s_y = h' / h).

With K' for the small image, the Euclidean homography H = K'^-1 G' K' is the full-size one
(G' = S G S^-1 with S the pixel scaling, so K'^-1 G' K' = K^-1 G K): H does not depend on
the processing width, only its noise does. docs/tracker.md gives the derivation;
test/core/test_image_scale.py checks the convention on INTER_AREA's output and H on renders.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ['downscale', 'process_size', 'scale_intrinsics']


def process_size(width: int, height: int, process_width: int) -> tuple[int, int]:
    """(width, height) to process a width x height image at; process_width 0: as it is.

    Only downscaling: an image no wider than process_width is processed as it is. The height
    keeps the aspect ratio (rounded to whole pixels, at least 1).
    """
    if process_width <= 0 or width <= process_width:
        return int(width), int(height)
    return int(process_width), max(1, int(round(height * process_width / width)))


def scale_intrinsics(k, sx: float, sy: float) -> np.ndarray:
    """K (3, 3) of an image resized by sx, sy: fx' = sx fx, cx' = sx (cx + 1/2) - 1/2 (likewise y)."""
    k = np.asarray(k, dtype=float)
    out = k.copy()
    out[0, 0], out[0, 1] = k[0, 0] * sx, k[0, 1] * sx
    out[1, 1] = k[1, 1] * sy
    out[0, 2] = sx * (k[0, 2] + 0.5) - 0.5
    out[1, 2] = sy * (k[1, 2] + 0.5) - 0.5
    return out


def downscale(gray: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The image resized to size (width, height) by pixel-area averaging; itself if already that size."""
    if (gray.shape[1], gray.shape[0]) == tuple(size):
        return gray
    return cv2.resize(gray, tuple(size), interpolation=cv2.INTER_AREA)
