"""Ground truth of a route in a simulated world: the path driven and the plane each view proposes.

A taught route (behavior/route.py, docs/route.md) needs, for each key, the plane the key's
homography is induced by: its unit normal n in the key camera's LEVEL optical frame (the mount's
roll and pitch taken out, core/camera_mount.py), pointing from the camera toward the plane
(n . X = d for the plane's points X in that frame, so n3 > 0 for a plane ahead), its distance d,
and the plane's region in the image. In a simulated world all three are known exactly; this
module computes them from the world (its textured rectangles) and the camera (a WorldRenderer,
which holds the intrinsics and the mount), so that the sim teach (`dhc route teach`) can
propose them. On a real robot they have to come from elsewhere.

`drive_route` samples the world's `route` polyline as a base driven at a constant speed along
each segment (turning in place where a segment only turns) would be seen by a camera at a
fixed rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from dhc_ros.core.homography import wrap_angle
from dhc_ros.core.render import TexturedRect, WorldRenderer

__all__ = ['PlaneView', 'dominant_plane', 'drive_route', 'label_region', 'level_camera',
           'rectangle_plane']

# A camera closer than this (m) to a rectangle's plane sees it edge-on: it has no distance d.
_MIN_DISTANCE = 1e-6
# A proposed plane must face the camera at least this much (n3 = cos of the angle between the
# normal and the optical axis, about 73 degrees here): a wall along the direction of travel
# (n3 near 0) covers much of a corridor's view at grazing incidence, but the route format
# requires n3 > 0 and the law's III/IV solutions divide by n3 cos(alpha) - n1 sin(alpha)
# (docs/controller.md), so such a wall would make a poor key plane.
DEFAULT_MIN_N3 = 0.3
# Simplification tolerance of a region's outline (px): a straight occlusion edge or image edge
# becomes one polygon edge, and the polygon stays within ~1 px of the labelled pixels.
DEFAULT_REGION_EPSILON = 1.5


def level_camera(renderer: WorldRenderer, pose) -> tuple[np.ndarray, np.ndarray]:
    """The level camera at base pose (x, y, psi): R_world_level (3, 3) and the optical centre (3,).

    The level camera has the mounted camera's optical centre and its axes with the mount's roll
    and pitch taken out (X_level = R X with R = CameraMount.level_rotation(), so
    R_world_level = R_world_optical R^T).
    """
    rot, centre = renderer.camera_pose(pose)
    return rot @ renderer.mount.level_rotation().T, centre


def rectangle_plane(rect: TexturedRect, rotation, centre) -> tuple[np.ndarray, float]:
    """The plane of a rectangle in a camera's frame: unit normal n (3,) toward the plane and d > 0.

    Args:
        rect: the rectangle (its plane passes through rect.center, normal rect.rotation[:, 0]).
        rotation: R_world_camera (3, 3), the camera's axes as columns in world coordinates.
        centre: the camera's centre in the world (3,).

    Returns:
        n and d with n . X = d for every point X of the plane in camera coordinates
        (X = R^T (P - centre)); n points from the camera toward the plane.

    Raises:
        ValueError: bad shapes, or the camera centre in the plane (no distance).
    """
    rot = np.asarray(rotation, dtype=float)
    c = np.asarray(centre, dtype=float)
    if rot.shape != (3, 3) or c.shape != (3,):
        raise ValueError(f'a camera is a rotation (3, 3) and a centre (3,), got {rot.shape} and {c.shape}')
    normal_w = np.asarray(rect.rotation, dtype=float)[:, 0]
    side = float(normal_w @ (c - np.asarray(rect.center, dtype=float)))
    if abs(side) < _MIN_DISTANCE:
        raise ValueError(f'rectangle {rect.name!r}: the camera centre lies in its plane')
    # Toward the plane: against the normal when the camera is on the side it points to.
    n = -math.copysign(1.0, side) * (rot.T @ normal_w)
    return n / np.linalg.norm(n) + 0.0, abs(side)  # + 0.0: no -0.0 in a written route


def label_region(labels: np.ndarray, index,
                 epsilon: float = DEFAULT_REGION_EPSILON) -> list[list[float]] | None:
    """The image polygon [[u, v], ...] of the pixels labelled `index` (WorldRenderer.labels).

    index: one label, or several (the rectangles of one plane: their union).

    The outline of the largest connected part (a wall split by a nearer one keeps its larger
    piece: a key's region is one polygon), simplified with cv2.approxPolyDP to within `epsilon`
    px. Its vertices are pixel centres of the part's border, so the polygon lies inside the
    image. None when no pixel, or too few for a polygon of at least 1 px^2, has the label.
    """
    lab = np.asarray(labels)
    if lab.ndim != 2:
        raise ValueError(f'labels must be an image (H, W), got shape {lab.shape}')
    mask = np.isin(lab, np.atleast_1d(np.asarray(index))).astype(np.uint8)
    if not mask.any():
        return None
    # [-2]: OpenCV 3 returned (image, contours, hierarchy), 4 returns (contours, hierarchy).
    contours = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)[-2]
    outline = max(contours, key=cv2.contourArea)
    poly = cv2.approxPolyDP(outline, float(epsilon), True).reshape(-1, 2)
    if len(poly) < 3 or cv2.contourArea(poly.astype(np.float32)) < 1.0:
        return None
    return [[float(u), float(v)] for u, v in poly]


@dataclass(frozen=True)
class PlaneView:
    """The plane a view proposes for a key: which rectangle, and its n, d and image region.

    Attributes:
        index: the index in the renderer's `rects` of the rectangle of that plane covering the most.
        name: its name.
        fraction: the fraction of the image the plane covers (0..1; all its rectangles).
        n: unit normal in the level camera's optical frame, toward the plane (n3 > 0).
        d: distance (m) of the camera's optical centre to the plane.
        region: the polygon of its visible part, [[u, v], ...] in native pixels.
    """

    index: int
    name: str
    fraction: float
    n: tuple[float, float, float]
    d: float
    region: list[list[float]]

    @property
    def plane(self) -> tuple[tuple[float, float, float], float, list[list[float]]]:
        """(n, d, region), as RouteTeacher.on_frame takes a plane."""
        return self.n, self.d, self.region


def dominant_plane(renderer: WorldRenderer, pose, min_n3: float = DEFAULT_MIN_N3,
                   epsilon: float = DEFAULT_REGION_EPSILON) -> PlaneView | None:
    """The plane that covers the most of the view at base pose (x, y, psi).

    A plane is every textured rectangle in it (two photos side by side on one wall are one
    plane: the region is their union, so the key keeps the features of both). Only planes
    that face the level camera with n3 >= min_n3 compete (see DEFAULT_MIN_N3); None when no
    such plane is in view.
    """
    cover = renderer.coverage(pose)
    rot, centre = level_camera(renderer, pose)
    planes: list[dict] = []  # {'n', 'd', 'members': [(fraction, index)]}
    for i, rect in enumerate(renderer.rects):
        if cover[rect.name] <= 0.0:
            continue
        n, d = rectangle_plane(rect, rot, centre)
        if n[2] < min_n3:
            continue
        same = next((p for p in planes if np.allclose(p['n'], n, atol=1e-6) and abs(p['d'] - d) < 1e-6),
                    None)
        if same is None:
            planes.append({'n': n, 'd': d, 'members': [(cover[rect.name], i)]})
        else:
            same['members'].append((cover[rect.name], i))
    labels = renderer.labels(pose) if planes else None
    def order(p):  # most covered first; ties by the first rectangle (deterministic)
        return -sum(f for f, _ in p['members']), min(i for _, i in p['members'])

    for p in sorted(planes, key=order):
        region = label_region(labels, [i for _, i in p['members']], epsilon)
        if region is not None:
            _, first = max(p['members'], key=lambda m: (m[0], -m[1]))
            return PlaneView(first, renderer.rects[first].name, float(sum(f for f, _ in p['members'])),
                             tuple(float(v) for v in p['n']), float(p['d']), region)
    return None


def drive_route(route, speed: float, turn_rate: float, rate: float) -> np.ndarray:
    """Base poses (N, 3) of a drive along a polyline of poses (x, y, psi), sampled at `rate` Hz.

    Each segment takes max(length / speed, |turn| / turn_rate) seconds, position and heading
    moving uniformly over it (a segment that only turns is a turn in place at turn_rate); the
    heading turns the short way (the wrapped difference). Samples are every 1 / rate seconds
    of the whole drive from its start; the first and the last pose of the route are always
    included.

    Raises:
        ValueError: fewer than two poses, a non-finite pose, or a speed, turn rate or rate <= 0.
    """
    pts = np.asarray(route, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2 or not np.all(np.isfinite(pts)):
        raise ValueError(f'a route is at least two finite poses (x, y, psi), got {np.shape(route)}')
    for name, v in (('speed', speed), ('turn_rate', turn_rate), ('rate', rate)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f'{name} must be > 0, got {v!r}')
    step = np.diff(pts, axis=0)
    turn = np.asarray(wrap_angle(step[:, 2]))
    durations = np.maximum(np.hypot(step[:, 0], step[:, 1]) / speed, np.abs(turn) / turn_rate)
    ends = np.concatenate([[0.0], np.cumsum(durations)])
    # The 1e-9 keeps a sample that rounding puts a hair past the end from doubling the last pose.
    times = np.arange(0.0, ends[-1] - 1e-9, 1.0 / rate)
    times = np.append(times, ends[-1])
    seg = np.clip(np.searchsorted(ends, times, side='right') - 1, 0, len(step) - 1)
    span = durations[seg]
    s = np.divide(times - ends[seg], span, out=np.zeros_like(times), where=span > 0)
    s = np.clip(s, 0.0, 1.0)[:, None]
    out = pts[seg] + s * np.column_stack([step[seg, 0], step[seg, 1], turn[seg]])
    return out
