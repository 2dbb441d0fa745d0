"""The camera's lens from CameraInfo: pinhole intrinsics plus the distortion models ROS names.

A `Lens` maps between the pixels a camera delivers (distorted, as the lens bends the rays) and
the ideal pixels of the pinhole camera with the same K (the pixels the homography model of
the paper, Eq. (2), holds for). Supported, as sensor_msgs/distortion_models names them and
OpenCV implements them:

- plumb_bob: D = [k1, k2, p1, p2, k3] (exactly 5; OpenCV's radial-tangential model).
- rational_polynomial: D = [k1, k2, p1, p2, k3, k4, k5, k6] (exactly 8).
- equidistant: D = [k1, k2, k3, k4] (exactly 4; OpenCV's cv2.fisheye model).

A D of the model's length with every coefficient zero, or an empty D, is the pinhole camera:
then no point is touched (undistort_points returns its input's values unchanged), so a
calibrated-without-distortion camera behaves exactly as before distortion was supported.
Any other name, or a D of another length, is refused with a ValueError naming it: a lens the
tracker cannot model must never be silently treated as a pinhole.

`rectified=True` is for image_proc's image_rect (and other already-rectified streams): the
images are already undistorted, their intrinsics are P's left 3x3 (CameraInfo's K describes
the raw image; the rectifier projects with P), and D does not apply to them.

Pixel coordinates are OpenCV's (the centre of the top-left pixel is (0, 0)), as cv2.remap and
cv2.goodFeaturesToTrack use them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from dhc_ros.core.image_scale import scale_intrinsics

__all__ = ['DISTORTION_MODELS', 'Lens', 'calibration_fields']

# The models and the number of coefficients each takes (sensor_msgs/distortion_models.hpp names).
DISTORTION_MODELS = {'plumb_bob': 5, 'rational_polynomial': 8, 'equidistant': 4}

# Undistortion: OpenCV's iteration stops after 5 steps by default (cv2.undistortPoints), which
# leaves pixels of error near the corners of a k1 = -0.28 lens. Iterate to TOL_PX instead.
UNDISTORT_TOL_PX = 1e-4
UNDISTORT_MAX_ITER = 200
# A point whose undistorted position does not distort back to within this of where it was
# (beyond the lens's fold-over radius, where the forward model is not one-to-one) is NaN.
VALID_REPROJECTION_PX = 0.05


def calibration_fields(doc) -> tuple[int, int, str, np.ndarray, np.ndarray, np.ndarray]:
    """(width, height, distortion_model, D, K (9,), P) from camera_calibration's YAML layout.

    The layout camera_calibration writes and `dhc bag process --camera-info` and a saved goal's
    sidecar use: image_width, image_height, camera_matrix.data, and optionally
    distortion_model, distortion_coefficients.data, projection_matrix.data (absent: '' and
    empty arrays). Nothing is validated beyond the types: Lens.from_fields does that.

    Raises:
        KeyError, TypeError, ValueError, AttributeError: a field missing or of the wrong type.
    """
    k = np.asarray(doc['camera_matrix']['data'], dtype=float)
    width, height = int(doc['image_width']), int(doc['image_height'])
    model = str(doc.get('distortion_model') or '')
    d = np.asarray((doc.get('distortion_coefficients') or {}).get('data') or [], dtype=float)
    p = np.asarray((doc.get('projection_matrix') or {}).get('data') or [], dtype=float)
    return width, height, model, d, k, p


def _pinhole(k, what: str) -> np.ndarray:
    k = np.asarray(k, dtype=float)
    if k.shape != (3, 3) or not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0 \
            or not np.allclose(k[2], [0, 0, 1]) or k[1, 0] != 0:
        raise ValueError(f'{what} is not a pinhole matrix with fx, fy > 0: {k.reshape(-1).tolist()}')
    return k


@dataclass(frozen=True, eq=False)
class Lens:
    """Pinhole intrinsics K (3, 3), the image size (0 x 0: unknown) and the distortion.

    Attributes:
        K: the intrinsics of both the delivered and the ideal pixels.
        width, height: the image size K belongs to (0, 0 when unknown).
        model: 'pinhole' (no distortion) or one of DISTORTION_MODELS.
        D: the model's coefficients (empty for 'pinhole'), float64.
    """

    K: np.ndarray  # noqa: N815 (the usual symbol)
    width: int = 0
    height: int = 0
    model: str = 'pinhole'
    D: np.ndarray = field(default_factory=lambda: np.zeros(0))  # noqa: N815

    def __post_init__(self):
        object.__setattr__(self, 'K', _pinhole(self.K, 'K'))
        d = np.asarray(self.D, dtype=float).reshape(-1)
        if self.model == 'pinhole':
            if d.size:
                raise ValueError(f'a pinhole lens takes no distortion coefficients, got {d.tolist()}')
        elif self.model not in DISTORTION_MODELS:
            raise ValueError(f'unknown distortion model {self.model!r} '
                             f'(supported: {", ".join(DISTORTION_MODELS)})')
        elif d.size != DISTORTION_MODELS[self.model]:
            raise ValueError(f'distortion model {self.model} takes {DISTORTION_MODELS[self.model]} '
                             f'coefficients, D has {d.size}: {d.tolist()}')
        if not np.all(np.isfinite(d)):
            raise ValueError(f'distortion coefficients must be finite, got {d.tolist()}')
        if self.width < 0 or self.height < 0:
            raise ValueError(f'image size must not be negative, got {self.width}x{self.height}')
        object.__setattr__(self, 'D', d)
        object.__setattr__(self, 'width', int(self.width))
        object.__setattr__(self, 'height', int(self.height))

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_fields(cls, width: int, height: int, distortion_model: str, d: Sequence[float],
                    k: Sequence[float], p: Sequence[float] | None = None,
                    rectified: bool = False) -> Lens:
        """From CameraInfo's fields (k: 9 values row-major, p: 12 values row-major).

        All-zero or empty D gives the pinhole lens whatever the (known) model; an empty model
        name with an all-zero D too (uncalibrated distortion). With rectified=True the lens is
        the pinhole camera of P's left 3x3 and D is not looked at.
        """
        if rectified:
            pm = np.asarray(p if p is not None else [], dtype=float).reshape(-1)
            if pm.size != 12:
                raise ValueError(f'rectified: P must hold 12 values, got {pm.size}')
            return cls(_pinhole(pm.reshape(3, 4)[:, :3], "rectified: P's left 3x3"), width, height)
        km = np.asarray(k, dtype=float).reshape(-1)
        if km.size != 9:
            raise ValueError(f'K has {km.size} values, not 9')
        dm = np.asarray(d if d is not None else [], dtype=float).reshape(-1)
        model = str(distortion_model or '')
        if model and model not in DISTORTION_MODELS:
            raise ValueError(f'unknown distortion model {model!r} '
                             f'(supported: {", ".join(DISTORTION_MODELS)}; or rectified: true '
                             'for images already rectified)')
        if not np.all(np.isfinite(dm)):
            raise ValueError(f'distortion coefficients must be finite, got {dm.tolist()}')
        if not np.any(dm):
            return cls(km.reshape(3, 3), width, height)
        if not model:
            raise ValueError(f'distortion_model is empty but D is not zero: {dm.tolist()}')
        return cls(km.reshape(3, 3), width, height, model, dm)

    @classmethod
    def from_camera_info(cls, msg, rectified: bool = False) -> Lens:
        """From a sensor_msgs/CameraInfo (any object with its fields); ValueError if unusable."""
        return cls.from_fields(int(msg.width), int(msg.height), msg.distortion_model,
                               list(msg.d), list(msg.k), list(msg.p), rectified)

    def scaled(self, sx: float, sy: float | None = None) -> Lens:
        """The same lens for images resized by (sx, sy) (D is in normalized units: unchanged)."""
        sy = sx if sy is None else sy
        # Pixel centres: u' + 0.5 = sx (u + 0.5), as cv2.resize maps them (core/image_scale.py).
        return Lens(scale_intrinsics(self.K, sx, sy), round(self.width * sx), round(self.height * sy),
                    self.model, self.D)

    def __eq__(self, other) -> bool:
        return isinstance(other, Lens) and np.array_equal(self.K, other.K) \
            and (self.width, self.height, self.model) == (other.width, other.height, other.model) \
            and np.array_equal(self.D, other.D)

    __hash__ = None

    @property
    def is_pinhole(self) -> bool:
        """No distortion: undistort_points and distort_points are the identity."""
        return self.model == 'pinhole'

    def describe(self) -> str:
        """One line for status and logs, e.g. 'plumb_bob [-0.28, 0.07, 0, 0, 0]'."""
        if self.is_pinhole:
            return 'pinhole'
        return f'{self.model} [{", ".join(f"{c:.6g}" for c in self.D)}]'

    # -- the model ------------------------------------------------------------------------------
    def _normalize(self, pixels: np.ndarray) -> np.ndarray:
        h = np.column_stack([pixels, np.ones(len(pixels))])
        n = np.linalg.solve(self.K, h.T).T
        return n[:, :2]

    def _to_pixels(self, normalized: np.ndarray) -> np.ndarray:
        h = np.column_stack([normalized, np.ones(len(normalized))])
        return (self.K @ h.T).T[:, :2]

    def _distort_normalized(self, xy: np.ndarray) -> np.ndarray:
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        if self.model == 'equidistant':
            # OpenCV fisheye: theta = atan(r), theta_d = theta (1 + k1 th^2 + k2 th^4 + k3 th^6 + k4 th^8).
            k1, k2, k3, k4 = self.D
            r = np.sqrt(r2)
            th = np.arctan(r)
            t2 = th * th
            th_d = th * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
            scale = np.where(r > 1e-12, th_d / np.where(r > 1e-12, r, 1.0), 1.0)
            return xy * scale[:, None]
        k1, k2, p1, p2, k3 = self.D[:5]
        k4, k5, k6 = self.D[5:8] if self.model == 'rational_polynomial' else (0.0, 0.0, 0.0)
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.column_stack([xd, yd])

    def distort_points(self, pixels) -> np.ndarray:
        """Ideal (pinhole) pixels (N, 2) -> the pixels the lens delivers, (N, 2) float64."""
        pts = np.asarray(pixels, dtype=float).reshape(-1, 2)
        if self.is_pinhole:
            return pts.copy()
        return self._to_pixels(self._distort_normalized(self._normalize(pts)))

    def undistort_points(self, pixels) -> np.ndarray:
        """Delivered pixels (N, 2) -> ideal pixels in the same K, (N, 2) float64.

        Iterates to UNDISTORT_TOL_PX (OpenCV's default of 5 iterations is not enough for
        strong barrel distortion). A point the lens cannot have produced (beyond its fold-over
        radius: no ideal point distorts to within VALID_REPROJECTION_PX of it) comes back NaN.
        """
        pts = np.asarray(pixels, dtype=float).reshape(-1, 2)
        if self.is_pinhole or len(pts) == 0:
            return pts.copy()
        # Work in normalized coordinates (K = I to OpenCV), so a skewed K is handled exactly
        # and both OpenCV models see the same stopping rule: eps in normalized units.
        xy = self._normalize(pts).reshape(-1, 1, 2)
        f = float(max(self.K[0, 0], self.K[1, 1]))
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, UNDISTORT_MAX_ITER,
                    UNDISTORT_TOL_PX / f)
        eye = np.eye(3)
        if self.model == 'equidistant':
            und = cv2.fisheye.undistortPoints(xy, eye, self.D.reshape(1, 4), R=eye, P=eye,
                                              criteria=criteria)
        else:
            und = cv2.undistortPointsIter(xy, eye, self.D.reshape(1, -1), eye, eye, criteria)
        und = und.reshape(-1, 2).astype(float)
        back = self._distort_normalized(und)
        bad = ~(np.hypot(*(back - xy.reshape(-1, 2)).T) * f <= VALID_REPROJECTION_PX)
        out = self._to_pixels(und)
        out[bad] = math.nan
        return out

    def distortion_maps(self, width: int | None = None, height: int | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
        """(map_x, map_y) float32 (H, W) for cv2.remap: an ideal (pinhole) image -> the delivered one.

        For each pixel of the distorted output, where it comes from in the ideal image (the
        undistortion of the output grid): distorted = cv2.remap(ideal, map_x, map_y, ...).
        Pixels the lens cannot produce map to (-1, -1) (the border value).
        """
        w = int(width or self.width)
        h = int(height or self.height)
        if w <= 0 or h <= 0:
            raise ValueError(f'distortion_maps needs an image size, got {w}x{h}')
        u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        src = self.undistort_points(np.column_stack([u.ravel(), v.ravel()]))
        src[~np.all(np.isfinite(src), axis=1)] = -1.0
        return (src[:, 0].reshape(h, w).astype(np.float32),
                src[:, 1].reshape(h, w).astype(np.float32))
