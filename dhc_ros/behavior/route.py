"""A taught route: key images in order, each with the plane the controller needs for it (issue 26).

A route is a folder: `route.yaml` and the key images (docs/route.md gives the format field by
field, so that another program can write one). Each key is a goal image of the direct method:
the image, the base's odometry pose when it was taken, the plane's unit normal n (in that key's
level camera optical frame, pointing toward the plane, n3 > 0) and distance d, and optionally
the image region of that plane (a polygon: a key at a corner sees two walls, and the tracker
keeps only the goal features inside it) and the camera calibration it was taken with (the
tracker's goal sidecar format, behavior/goal_files.GoalCalibration).

`load_route` checks everything a repeat relies on and refuses a route with an error that names
the file, the key and the field; `write_route` writes one atomically (a folder that appears
complete or not at all).
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from dhc_ros.behavior.goal_files import GoalCalibration

__all__ = ['ROUTE_FILE', 'ROUTE_FORMAT', 'Route', 'RouteKey', 'load_route', 'write_route']

ROUTE_FORMAT = 'dhc_ros.route/1'
ROUTE_FILE = 'route.yaml'
# How far from unit length a stored normal may be (it is stored rounded; it is normalised on load).
_UNIT_TOLERANCE = 1e-3


@dataclass(frozen=True)
class RouteKey:
    """One key of a route (paths relative to the route folder)."""

    image: str
    pose: tuple[float, float, float]  # x (m), y (m), yaw (rad) of the base when taught
    n: tuple[float, float, float]  # unit normal, the key camera's level optical frame, n3 > 0
    d: float  # m, from the key camera to the plane along n
    region: tuple[tuple[float, float], ...] | None = None  # polygon, native pixels; None: all
    calibration: str | None = None  # the goal sidecar of the image (GoalCalibration), if any

    def to_dict(self) -> dict:
        out = {'image': self.image, 'pose': [float(v) for v in self.pose], 'n': [float(v) for v in self.n],
               'd': float(self.d)}
        if self.region is not None:
            out['region'] = [[float(u), float(v)] for u, v in self.region]
        if self.calibration is not None:
            out['calibration'] = self.calibration
        return out


@dataclass(frozen=True)
class Route:
    """A loaded, checked route."""

    folder: Path
    frame_id: str
    keys: tuple[RouteKey, ...]

    def order(self, reverse: bool = False) -> list[int]:
        """The key indices in the order a repeat visits them (reverse: homing, last key first)."""
        idx = list(range(len(self.keys)))
        return idx[::-1] if reverse else idx

    def image(self, k: int) -> np.ndarray:
        """Key k's image, grey, native size."""
        path = self.folder / self.keys[k].image
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise ValueError(f'{path}: key {k} image cannot be read')
        return img

    def region_mask(self, k: int, shape: tuple[int, int]) -> np.ndarray:
        """uint8 mask (255 inside) of key k's plane region in an image of `shape` (h, w)."""
        region = self.keys[k].region
        if region is None:
            return np.full(shape, 255, np.uint8)
        mask = np.zeros(shape, np.uint8)
        cv2.fillPoly(mask, [np.round(np.asarray(region)).astype(np.int32)], 255)
        return mask


def _numbers(value, n: int, what: str) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ValueError(f'{what} must be a list of {n} numbers, got {value!r}')
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f'{what} must be a list of {n} finite numbers, got {value!r}')
        out.append(float(v))
    return tuple(out)


def _key(folder: Path, doc) -> RouteKey:
    """One key of route.yaml, checked; ValueError naming the field (the caller adds file and key)."""
    if not isinstance(doc, dict):
        raise ValueError(f'must be a mapping, got {type(doc).__name__}')
    unknown = sorted(set(doc) - {'image', 'pose', 'n', 'd', 'region', 'calibration'})
    if unknown:
        raise ValueError(f'unknown field(s) {unknown}')
    image = doc.get('image')
    if not isinstance(image, str) or not image:
        raise ValueError(f'image must name a file in the route folder, got {image!r}')
    if os.path.isabs(image) or '..' in Path(image).parts:
        raise ValueError(f'image {image!r} must be a path inside the route folder')
    img = cv2.imread(str(folder / image), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ValueError(f'image {image!r} does not exist or cannot be read as an image')
    pose = _numbers(doc.get('pose'), 3, 'pose [x, y, yaw]')
    n = np.array(_numbers(doc.get('n'), 3, 'n [n1, n2, n3]'))
    norm = float(np.linalg.norm(n))
    if abs(norm - 1.0) > _UNIT_TOLERANCE:
        raise ValueError(f'n must be a unit normal, its length is {norm:.6g}')
    if n[2] <= 0:
        raise ValueError(f'n must point toward the plane (n3 > 0), got n3 = {n[2]:g}')
    d = doc.get('d')
    if isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d) or d <= 0:
        raise ValueError(f'd must be a distance in m > 0, got {d!r}')
    region = _region(doc.get('region'), img.shape)
    calibration = doc.get('calibration')
    if calibration is not None:
        if not isinstance(calibration, str) or not calibration:
            raise ValueError(f'calibration must name a file in the route folder, got {calibration!r}')
        cal = GoalCalibration.load(str(folder / calibration))
        if (cal.width, cal.height) != (img.shape[1], img.shape[0]):
            raise ValueError(f'calibration {calibration!r} is for a {cal.width}x{cal.height} image but '
                             f'{image!r} is {img.shape[1]}x{img.shape[0]}')
        if cal.sha256 and cal.sha256 != hashlib.sha256((folder / image).read_bytes()).hexdigest():
            raise ValueError(f'calibration {calibration!r} was written for another image than {image!r} '
                             '(SHA-256 differs)')
    return RouteKey(image, pose, tuple(float(v) for v in n / norm), float(d), region, calibration)


def _region(value, shape: tuple[int, int]) -> tuple[tuple[float, float], ...] | None:
    if value is None:
        return None
    if not isinstance(value, (list, tuple)) or len(value) < 3:
        raise ValueError(f'region must be a polygon of at least 3 [u, v] points, got {value!r}')
    pts = tuple(_numbers(p, 2, f'region point {j}') for j, p in enumerate(value))
    h, w = shape
    for j, (u, v) in enumerate(pts):
        if not (-0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5):
            raise ValueError(f'region point {j} ({u:g}, {v:g}) is outside the {w}x{h} image')
    nxt = pts[1:] + pts[:1]
    area = 0.5 * abs(sum(u0 * v1 - u1 * v0 for (u0, v0), (u1, v1) in zip(pts, nxt, strict=True)))
    if area < 1.0:
        raise ValueError(f'region encloses {area:.3g} px^2: no image area')
    return pts


def load_route(folder: str | os.PathLike) -> Route:
    """Read and check a route folder; ValueError naming the file, the key and the field."""
    import yaml

    folder = Path(folder)
    path = folder / ROUTE_FILE
    try:
        with open(path) as f:
            doc = yaml.safe_load(f)
    except OSError as exc:
        raise ValueError(f'{path}: cannot be read: {exc.strerror or exc}') from exc
    except yaml.YAMLError as exc:
        raise ValueError(f'{path}: not YAML: {exc}') from exc
    if not isinstance(doc, dict):
        raise ValueError(f'{path}: must be a mapping with format, frame_id and keys')
    if doc.get('format') != ROUTE_FORMAT:
        raise ValueError(f'{path}: format must be {ROUTE_FORMAT!r}, got {doc.get("format")!r}')
    frame_id = doc.get('frame_id', 'odom')
    if not isinstance(frame_id, str) or not frame_id:
        raise ValueError(f'{path}: frame_id must be a non-empty string, got {frame_id!r}')
    keys = doc.get('keys')
    if not isinstance(keys, list) or not keys:
        raise ValueError(f'{path}: keys must be a non-empty list')
    out = []
    for i, key in enumerate(keys):
        try:
            out.append(_key(folder, key))
        except ValueError as exc:
            raise ValueError(f'{path}: key {i}: {exc}') from None
    return Route(folder, frame_id, tuple(out))


def write_route(folder: str | os.PathLike, keys: list[RouteKey], images: dict[str, np.ndarray],
                frame_id: str = 'odom', extra_files: dict[str, bytes] | None = None) -> Route:
    """Write a route folder atomically (and check it by loading it back); the loaded Route.

    images: file name -> image array for every key's `image` (written with cv2.imwrite: PNG is
    lossless), or its encoded bytes (written as they are: what a calibration's SHA-256 is of).
    extra_files: file name -> bytes (e.g. the calibration sidecars). The folder must not exist
    yet: nothing is overwritten, and a failure leaves no folder behind.
    """
    import yaml

    folder = Path(folder)
    if folder.exists():
        raise ValueError(f'{folder}: exists already; a route is written into a new folder')
    missing = sorted({k.image for k in keys} - set(images))
    if missing:
        raise ValueError(f'no image given for key file(s) {missing}')
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f'.{folder.name}.', dir=folder.parent))
    try:
        for name, img in images.items():
            if isinstance(img, bytes):
                (tmp / name).write_bytes(img)
            elif not cv2.imwrite(str(tmp / name), img):
                raise ValueError(f'{name}: cannot be written as an image')
        for name, data in (extra_files or {}).items():
            (tmp / name).write_bytes(data)
        doc = {'format': ROUTE_FORMAT, 'frame_id': frame_id, 'keys': [k.to_dict() for k in keys]}
        (tmp / ROUTE_FILE).write_text(yaml.safe_dump(doc, sort_keys=False))
        load_route(tmp)  # what is written must load
        os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return load_route(folder)
