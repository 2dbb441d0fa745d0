"""Frames, the Euclidean homography of two poses, and pixel <-> Euclidean normalization.

Conventions (written once, used everywhere in dhc_ros):

* World frame W: x_W, y_W on the ground, z_W up. A vehicle pose is (x, y, psi) with psi the
  heading about +z_W (counter-clockwise seen from above), as in Section IV of the paper.
* Vehicle frame (REP-103 base_link): x forward, y left, z up.
* Camera optical frame (REP-103): x right, y down, z forward. The camera sits at the vehicle
  origin looking along vehicle x, so camera z = vehicle x, camera x = -vehicle y,
  camera y = -vehicle z.
* o1 is the GOAL camera, o2 the CURRENT camera. A point on the plane maps as
  X_cur = R X_goal + t (Eq. 1): t is the goal camera's origin seen from the current camera.
* The plane satisfies n^T X_goal = d (Eq. 2), n the unit normal in the goal camera frame
  pointing from the camera toward the plane, d > 0 the distance of the goal camera to it.
* H = R + t n^T / d (Eq. 3) maps goal normalized image points to current ones,
  m_cur ~ H m_goal (Eq. 4); the controller's target is H* = I.
* From pixels: H ~ K^-1 G K with G the pixel homography goal -> current.
* Scale: H is divided by its middle singular value (Ma et al., Lemma 5.18), and its sign
  chosen so that m_cur^T H m_goal > 0 (positive depth).
* Yaw: alpha = psi_cur - psi_goal and, for planar motion, R is Eq. (7)'s rotation
  [[cos a, 0, sin a], [0, 1, 0], [-sin a, 0, cos a]].

Units: metres, radians, seconds. Arrays are numpy float64.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    'Plane',
    'alpha_estimate',
    'camera_rotation',
    'euclidean_homography',
    'euclidean_to_pixel',
    'intrinsics_matrix',
    'normalize_homography',
    'pixel_to_euclidean',
    'pixel_to_euclidean_sv',
    'planar_motion_residual',
    'plane_in_camera',
    'relative_pose',
    'wrap_angle',
]


def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle (or array of angles) to [-pi, pi)."""
    if isinstance(a, (float, int)):  # the same operations without numpy's per-call cost (hot loops)
        return (a + math.pi) % (2.0 * math.pi) - math.pi
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def _as_pose(pose) -> np.ndarray:
    p = np.asarray(pose, dtype=float)
    if p.shape != (3,):
        raise ValueError(f'a pose is (x, y, psi), got shape {p.shape}')
    if not np.all(np.isfinite(p)):
        raise ValueError(f'pose must be finite, got {p}')
    return p


def camera_rotation(psi: float) -> np.ndarray:
    """Rotation camera -> world for a vehicle heading psi, shape (3, 3).

    Columns are the optical axes (x right, y down, z forward) expressed in the world frame.
    """
    c, s = np.cos(psi), np.sin(psi)
    return np.array([
        [s, 0.0, c],
        [-c, 0.0, s],
        [0.0, -1.0, 0.0],
    ])


def relative_pose(goal_pose, current_pose) -> tuple[np.ndarray, np.ndarray]:
    """Motion (R, t) with X_cur = R X_goal + t (Eq. 1) between two vehicle poses.

    Args:
        goal_pose: (x, y, psi) of the goal camera, shape (3,).
        current_pose: (x, y, psi) of the current camera, shape (3,).

    Returns:
        R of shape (3, 3) and t of shape (3,), both in the current camera frame.
    """
    g, c = _as_pose(goal_pose), _as_pose(current_pose)
    r_goal, r_cur = camera_rotation(g[2]), camera_rotation(c[2])
    rot = r_cur.T @ r_goal
    t = r_cur.T @ np.array([g[0] - c[0], g[1] - c[1], 0.0])
    return rot, t


@dataclass(frozen=True)
class Plane:
    """A plane in the world frame: normal_w . P = offset, normal_w of unit length.

    Attributes:
        normal_w: unit normal in the world frame, shape (3,).
        offset: signed distance of the plane from the world origin along normal_w.
    """

    normal_w: tuple[float, float, float]
    offset: float

    @classmethod
    def from_coefficients(cls, a: float, b: float, c: float, e: float = 0.0) -> Plane:
        """Plane a x + b y + e z + c = 0 in world coordinates (the paper writes x + y - 10 = 0)."""
        v = np.array([a, b, e], dtype=float)
        norm = float(np.linalg.norm(v))
        if not np.isfinite(norm) or norm == 0.0 or not np.isfinite(c):
            raise ValueError(f'plane coefficients must be finite and not all zero: {a, b, e, c}')
        return cls(tuple(v / norm), float(-c / norm))

    def signed_distance(self, point_w) -> float:
        """Signed distance of a world point to the plane (positive on the normal's side)."""
        return float(np.dot(self.normal_w, point_w) - self.offset)


def plane_in_camera(plane: Plane, pose) -> tuple[np.ndarray, float]:
    """Normal n (camera frame, pointing toward the plane) and distance d > 0 for a pose (Eq. 2).

    Raises:
        ValueError: if the camera centre lies on the plane (d = 0).
    """
    p = _as_pose(pose)
    centre = np.array([p[0], p[1], 0.0])
    dist = plane.signed_distance(centre)
    if abs(dist) < 1e-12:
        raise ValueError('the camera centre lies on the plane')
    # The normal must point from the camera toward the plane.
    n_w = -np.sign(dist) * np.asarray(plane.normal_w)
    n = camera_rotation(p[2]).T @ n_w
    return n, abs(dist)


def euclidean_homography(goal_pose, current_pose, plane: Plane) -> np.ndarray:
    """Analytic Euclidean homography H = R + t n^T / d (Eq. 3) from goal to current camera.

    Args:
        goal_pose: (x, y, psi) of the goal camera, shape (3,).
        current_pose: (x, y, psi) of the current camera, shape (3,).
        plane: the scene plane.

    Returns:
        H of shape (3, 3), with middle singular value 1 by construction (Lemma 5.18).
    """
    rot, t = relative_pose(goal_pose, current_pose)
    n, d = plane_in_camera(plane, goal_pose)
    return rot + np.outer(t, n) / d


def intrinsics_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Pinhole intrinsics K of shape (3, 3)."""
    vals = np.array([fx, fy, cx, cy], dtype=float)
    if not np.all(np.isfinite(vals)) or fx <= 0 or fy <= 0:
        raise ValueError(f'intrinsics need finite fx, fy > 0: fx={fx}, fy={fy}, cx={cx}, cy={cy}')
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def _check_3x3(m, name: str) -> np.ndarray:
    a = np.asarray(m, dtype=float)
    if a.shape != (3, 3):
        raise ValueError(f'{name} must have shape (3, 3), got {a.shape}')
    if not np.all(np.isfinite(a)):
        raise ValueError(f'{name} must be finite')
    return a


def normalize_homography(h, m_goal=None, m_cur=None) -> np.ndarray:
    """Fix the scale and sign of an up-to-scale Euclidean homography.

    The scale is the middle singular value (Ma et al., Lemma 5.18: sigma_2(R + t n^T/d) = 1).
    The sign makes m_cur^T H m_goal > 0 for the majority of the given correspondences
    (positive depth); without correspondences the optical-axis ray is used, i.e. the sign of
    e3^T H e3, which is right whenever the plane point on the goal's optical axis is in front
    of the current camera.

    Args:
        h: homography of shape (3, 3), any non-zero scale.
        m_goal: optional normalized goal points, shape (N, 3) or (N, 2).
        m_cur: optional normalized current points, same shape as m_goal.

    Raises:
        ValueError: on a bad shape, non-finite entries or a rank-deficient matrix.
    """
    a, _ = _scaled(_check_3x3(h, 'homography'))
    if m_goal is not None and m_cur is not None:
        g, c = _homogeneous(m_goal), _homogeneous(m_cur)
        if g.shape != c.shape:
            raise ValueError(f'point sets differ in shape: {g.shape} vs {c.shape}')
        positive = _mostly_positive(np.einsum('ij,ij->i', c, g @ a.T))
    else:
        positive = a[2, 2] >= 0
    return a if positive else -a


def _scaled(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The matrix divided by its middle singular value, and its singular values (s1, 1, s3) then."""
    sv = np.linalg.svd(a, compute_uv=False)
    if sv[1] <= 1e-12 * max(sv[0], 1e-300):
        raise ValueError(f'homography is rank deficient (singular values {sv})')
    return a / sv[1], sv / sv[1]


def _mostly_positive(depth_score: np.ndarray) -> bool:
    """The positive-depth sign rule: at least as many correspondences in front as behind."""
    return np.count_nonzero(depth_score > 0) >= np.count_nonzero(depth_score < 0)


def _homogeneous(pts) -> np.ndarray:
    p = np.asarray(pts, dtype=float)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f'points must have shape (N, 2) or (N, 3), got {p.shape}')
    if p.shape[1] == 2:
        p = np.hstack([p, np.ones((p.shape[0], 1))])
    return p


def pixel_to_euclidean(g, k, pts_goal=None, pts_cur=None) -> np.ndarray:
    """Euclidean homography H = normalize(K^-1 G K) from a pixel homography G.

    Args:
        g: pixel homography goal -> current, shape (3, 3).
        k: intrinsics K, shape (3, 3) (the same camera took both images).
        pts_goal: optional goal pixel points, shape (N, 2), for the sign test.
        pts_cur: optional current pixel points, shape (N, 2).
    """
    return pixel_to_euclidean_sv(g, k, pts_goal, pts_cur)[0]


def pixel_to_euclidean_sv(g, k, pts_goal=None, pts_cur=None) -> tuple[np.ndarray, np.ndarray]:
    """pixel_to_euclidean, and the singular values (sigma_1, 1, sigma_3) of the H it returns.

    The sign test runs in pixels: m^T H m' = p^T (K^-T H K^-1) p' for m = K^-1 p, so the
    points need no normalization (this is the tracker's and the experiments' inner loop).
    """
    g = _check_3x3(g, 'pixel homography')
    k = _check_3x3(k, 'intrinsics')
    k_inv = np.linalg.inv(k)
    h, sv = _scaled(k_inv @ g @ k)
    if pts_goal is None or pts_cur is None:
        return (h if h[2, 2] >= 0 else -h), sv
    pg, pc = np.asarray(pts_goal, dtype=float), np.asarray(pts_cur, dtype=float)
    if pg.ndim != 2 or pg.shape[1] != 2 or pg.shape != pc.shape:
        raise ValueError(f'pixel points must both have shape (N, 2), got {pg.shape} and {pc.shape}')
    # m_cur^T (K^-1 G K) m_goal = p_cur^T (K^-T K^-1 G) p_goal, and h is K^-1 G K over s2 > 0.
    w = k_inv.T @ (k_inv @ g)
    q = pg @ w[:, :2].T + w[:, 2]
    positive = _mostly_positive(pc[:, 0] * q[:, 0] + pc[:, 1] * q[:, 1] + q[:, 2])
    return (h if positive else -h), sv


def euclidean_to_pixel(h, k) -> np.ndarray:
    """Pixel homography G = K H K^-1 (goal pixels -> current pixels), shape (3, 3)."""
    h = _check_3x3(h, 'homography')
    k = _check_3x3(k, 'intrinsics')
    return k @ h @ np.linalg.inv(k)


def planar_motion_residual(h) -> float:
    """Distance of H's middle row from [0, 1, 0].

    Planar motion with a vertical plane (n2 = 0) gives exactly [0, 1, 0] (Eq. 7), so this is a
    cheap sanity figure for an estimated H.
    """
    a = _check_3x3(h, 'homography')
    return float(np.linalg.norm(a[1] - np.array([0.0, 1.0, 0.0])))


def alpha_estimate(h, n) -> float:
    """Yaw alpha = psi_cur - psi_goal read from H with the known normal, no decomposition.

    From Eq. (7) with n2 = 0: n3 h11 - n1 h13 = sin(gamma - alpha) and
    n1 h33 - n3 h31 = cos(gamma - alpha), with n1 = cos(gamma), n3 = sin(gamma) (Eq. 18);
    t cancels in both. Only the direction of (n1, n3) matters.
    """
    a = _check_3x3(h, 'homography')
    n1, n3 = float(n[0]), float(n[2])
    gamma = np.arctan2(n3, n1)
    s = n3 * a[0, 0] - n1 * a[0, 2]
    c = n1 * a[2, 2] - n3 * a[2, 0]
    return float(wrap_angle(gamma - np.arctan2(s, c)))
