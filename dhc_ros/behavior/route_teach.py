"""Teaching a route: which frames of a drive become the route's keys (issue 26).

ROS-free, like the route follower: a teach (the offline sim teach `dhc route teach` today, a
teach node on a robot later) feeds RouteTeacher every camera frame with the base's odometry
pose and the plane it proposes for that frame (n, d and the plane's image region), and the
teacher decides which frames become keys. It knows nothing of where the frames and planes
come from.

The criterion. Each frame is tracked against the last key with the same Tracker (and the
same TrackerConfig) a repeat uses, the goal features restricted to the key's region. The
frame becomes the next key when, against the last key:

* ||H - I||_F >= key_error: the view has moved on by about what a repeat should servo
  across per key (TeachConfig explains the default);
* the tracker's inliers fall below min_inlier_fraction of its inliers on the first frame
  tracked after the key: the key's plane is leaving the view, or being seen too obliquely,
  so the tracking a repeat would rely on is degrading;
* the odometry since the key exceeds key_distance (m) or key_angle (rad): upper bounds on the
  spacing, for a far wall whose ||H - I|| grows slowly while the base drives a long way.

A frame that cannot be tracked against the last key at all must not simply become a key: the
repeat has to track every key from the neighbourhood of the previous one, which this frame
shows is not possible. So the last frame that was still tracked becomes the key instead (the
teacher keeps the previous frame for this), and the frame is tracked again against it. Only if
that fails too (the view jumped between two frames) does the frame itself become a key, and
the step is counted in `gaps`: a repeat cannot hand over across it. The first frame is always
a key and `finish()` makes the last one a key.

A frame without a proposed plane (None) is tracked but never made a key (a key needs n and
d); a proposed key whose region has too few features for a goal (Tracker.set_goal) is not
made either, and the next frame is tried.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from dhc_ros.behavior.goal_files import calibration_text, goal_sidecar_path
from dhc_ros.behavior.route import Route, RouteKey, write_route
from dhc_ros.core.feature_tracker import Tracker
from dhc_ros.core.homography import wrap_angle
from dhc_ros.core.tracker_config import TrackerConfig

__all__ = ['INLIER_REGION', 'KEY_REASONS', 'KeyPlanes', 'RouteTeacher', 'TeachConfig', 'TeachSession',
           'TeachStep', 'key_image_name', 'teach_world']

# Why a frame became a key (TeachStep.reason).
KEY_REASONS = ('first', 'key_error', 'inliers', 'distance', 'angle', 'fallback', 'gap', 'last')
# A plane's region given as INLIER_REGION: the convex hull of the frame's inliers against the
# last key (the robust fit follows the plane with the most inliers: its features lie there), for
# a teach without ground truth. The first key, or a hull of fewer than MIN_HULL_FRACTION of the
# image, gets the whole image.
INLIER_REGION = 'inliers'
MIN_HULL_FRACTION = 0.05
# How far from unit length a proposed normal may be (the route format's own tolerance is 1e-3).
_UNIT_TOLERANCE = 1e-3


def key_image_name(index: int) -> str:
    """The file name of key `index`'s image in a taught route folder: key_000.png, ..."""
    return f'key_{index:03d}.png'


@dataclass(frozen=True)
class TeachConfig:
    """When the frame being taught becomes the next key (see the module docstring).

    Attributes:
        key_error: ||H - I||_F against the last key at or above which the frame becomes a key.
            The repeat (core/route_follower.py) counts a key as passed when ||H - I||_F
            against it falls below switch_tolerance (0.25). Keys must be farther apart than
            that: a base at or near key k (a repeat started at a key, resumed after a stop,
            homing) must not count key k + 1 as passed already, or keys are skipped without
            ever being servoed to. Not much farther: the follower takes key k + 1 over while
            the base is still about switch_tolerance short of key k, so a repeat tracks each
            key from about switch_tolerance + spacing away, while the teach only checked it
            over the spacing. A key is the first frame at or above key_error, so 0.3 spaces
            keys about 0.3-0.35 apart (up to one frame's motion beyond it).
        min_inlier_fraction: the frame becomes a key when the tracker's inliers against the
            last key fall below this fraction of its inliers on the first frame tracked after
            that key (tracking quality: the key's plane leaving the view).
        key_distance: odometry distance (m) from the last key at or above which the frame
            becomes a key: an upper bound for far walls, where ||H - I||_F ~ distance / d grows
            slowly. It spaces keys closer than key_error only where the wall is farther than
            key_distance / key_error (about 6.7 m).
        key_angle: odometry yaw (rad) from the last key at or above which the frame becomes a
            key. A turn in place gives ||H - I||_F = 2 sqrt(2) sin(angle / 2), so key_error
            alone keys a turn about every 0.21 rad; this bounds turns combined with motion.
    """

    key_error: float = 0.3
    min_inlier_fraction: float = 0.5
    key_distance: float = 2.0
    key_angle: float = 0.35

    def __post_init__(self):
        for name, ok, rule in (
                ('key_error', self.key_error > 0, '> 0'),
                ('min_inlier_fraction', 0 <= self.min_inlier_fraction < 1, 'in [0, 1)'),
                ('key_distance', self.key_distance > 0, '> 0 (m)'),
                ('key_angle', 0 < self.key_angle <= math.pi, 'in (0, pi] (rad)')):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or not ok:
                raise ValueError(f'TeachConfig.{name} must be {rule}, got {value!r}')


@dataclass(frozen=True)
class TeachStep:
    """What the teacher made of one frame.

    Attributes:
        key: the frame became a key.
        reason: why it did (one of KEY_REASONS; 'fallback' when only the previous frame
            became one), or why a due key was not made ('' when nothing was due).
        fallback: the previous frame was made a key first (this frame was not tracked
            against the key before it).
        tracked: the frame was tracked against the last key (the new one after a fallback).
        error: ||H - I||_F of that tracking (None when not tracked).
        n_inliers: the tracker's inliers of that tracking (0 when not tracked).
        h: that tracking's H (None when not tracked), against key `against`.
        against: the index of the key the frame was tracked against (None when not tracked).
    """

    key: bool
    reason: str = ''
    fallback: bool = False
    tracked: bool = False
    error: float | None = None
    n_inliers: int = 0
    h: np.ndarray | None = None
    against: int | None = None


@dataclass
class _Frame:
    gray: np.ndarray
    pose: tuple[float, float, float]
    plane: tuple[tuple[float, float, float], float, tuple[tuple[float, float], ...] | str | None] | None
    inliers: np.ndarray | None = None  # the inlier points (N, 2) of its tracking against the last key


class RouteTeacher:
    """Chooses a route's keys from the frames of one drive (see the module docstring).

    Args:
        K: intrinsics (3, 3) of the images fed in.
        tracker_config: the tracker's configuration: the one the repeat will track with.
        cfg: the key criterion.
        lens: the camera's distortion, as Tracker takes it (None: pinhole).
        level: CameraMount.level_rotation() of a tilted camera, so that H is the level
            camera's, as the repeat's tracker publishes it (None: a level camera).
    """

    def __init__(self, K, tracker_config: TrackerConfig | None = None,  # noqa: N803
                 cfg: TeachConfig = TeachConfig(), lens=None, level: np.ndarray | None = None):
        if not isinstance(cfg, TeachConfig):
            raise ValueError(f'cfg must be a TeachConfig, got {type(cfg).__name__}')
        self.cfg = cfg
        self.tracker = Tracker(None, K, tracker_config, lens=lens, level=level)
        self._keys: list[RouteKey] = []
        self._images: list[np.ndarray] = []
        self._reasons: list[str] = []
        self._ref_inliers: int | None = None
        self._prev: _Frame | None = None  # the last frame tracked against the last key (or the key)
        self._prev_is_key = False
        self._last: _Frame | None = None  # the last frame seen
        self._last_is_key = False
        self.frames = 0
        self.gaps = 0
        self.refused = 0  # due keys that could not be made (no plane, too few features)
        self._h: np.ndarray | None = None  # the H of the last tracking
        self._inliers: np.ndarray | None = None  # and its inlier points in the image

    # -- input -----------------------------------------------------------------------------

    @staticmethod
    def _checked(gray, pose, plane) -> _Frame:
        img = np.asarray(gray)
        if img.ndim != 2 or img.dtype != np.uint8:
            raise ValueError(f'a frame is a grey uint8 image (H, W), got {img.dtype} {img.shape}')
        p = tuple(float(v) for v in np.asarray(pose, dtype=float).reshape(-1))
        if len(p) != 3 or not all(math.isfinite(v) for v in p):
            raise ValueError(f'pose must be a finite (x, y, yaw), got {pose!r}')
        if plane is None:
            return _Frame(img, p, None)
        n, d, region = plane
        n = np.asarray(n, dtype=float).reshape(-1)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or abs(np.linalg.norm(n) - 1.0) > _UNIT_TOLERANCE:
            raise ValueError(f'plane n must be a finite unit normal (3,), got {plane[0]!r}')
        if n[2] <= 0:
            raise ValueError(f'plane n must point toward the plane (n3 > 0), got n3 = {n[2]:g}')
        if isinstance(d, bool) or not isinstance(d, (int, float, np.floating)) or not (
                math.isfinite(d) and d > 0):
            raise ValueError(f'plane d must be a distance in m > 0, got {d!r}')
        if region is not None and not (isinstance(region, str) and region == INLIER_REGION):
            pts = np.asarray(region, dtype=float)
            if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3 or not np.all(np.isfinite(pts)):
                raise ValueError(f'plane region must be a polygon of at least 3 [u, v] points, '
                                 f'got {region!r}')
            region = tuple((float(u), float(v)) for u, v in pts)
        return _Frame(img, p, (tuple(float(v) for v in n / np.linalg.norm(n)), float(d), region))

    # -- keys ------------------------------------------------------------------------------

    def _make_key(self, frame: _Frame, reason: str) -> str | None:
        """Make `frame` the next key; None, or why it cannot be one (the last key stays)."""
        if frame.plane is None:
            return 'no plane proposed for the frame'
        n, d, region = frame.plane
        if isinstance(region, str):
            region = _hull_region(frame.inliers, frame.gray.shape)
        mask = None
        if region is not None:
            mask = np.zeros(frame.gray.shape, np.uint8)
            cv2.fillPoly(mask, [np.round(np.asarray(region)).astype(np.int32)], 255)
        try:
            self.tracker.set_goal(frame.gray, mask)
        except ValueError as exc:
            return str(exc)
        # The key image against itself places the tracks that the next frame follows on, as
        # a repeat's tracker has them near the key. Its inliers are not the reference of
        # min_inlier_fraction: a detection anchors up to anchor_corners points but tracking
        # keeps at most max_tracks, so the first tracked frame after the key sets it.
        self.tracker.process(frame.gray)
        self._ref_inliers = None
        self._keys.append(RouteKey(key_image_name(len(self._keys)), frame.pose, n, d, region))
        self._images.append(frame.gray.copy())
        self._reasons.append(reason)
        self._prev, self._prev_is_key = frame, True
        return None

    def _due(self, error: float, n_inliers: int, pose) -> str:
        """Why the frame should become the next key ('' if it should not)."""
        cfg, key = self.cfg, self._keys[-1].pose
        if error >= cfg.key_error:
            return 'key_error'
        if self._ref_inliers is None:
            self._ref_inliers = n_inliers
        elif n_inliers < cfg.min_inlier_fraction * self._ref_inliers:
            return 'inliers'
        if math.hypot(pose[0] - key[0], pose[1] - key[1]) >= cfg.key_distance:
            return 'distance'
        if abs(wrap_angle(pose[2] - key[2])) >= cfg.key_angle:
            return 'angle'
        return ''

    def _track(self, gray: np.ndarray) -> tuple[float | None, int]:
        r = self.tracker.process(gray)
        self._h = r.H
        self._inliers = None if r.H is None else r.pts_cur
        if r.H is None:
            return None, 0
        return float(np.linalg.norm(r.H - np.eye(3))), int(r.n_inliers)

    def set_plane(self, index: int, n, d: float) -> None:
        """Replace key `index`'s n and d (e.g. by an estimate from the motion after it; KeyPlanes)."""
        key = self._keys[index]
        self._keys[index] = RouteKey(key.image, key.pose, tuple(float(v) for v in n), float(d), key.region,
                                     key.calibration)

    def on_frame(self, gray, pose, plane) -> TeachStep:
        """Take one frame of the drive; whether it (or the previous frame) became a key, and why.

        Args:
            gray: the camera image, grey uint8 (H, W), native size.
            pose: the base's odometry pose (x, y, yaw), m and rad.
            plane: (n, d, region) proposed for this frame: the unit normal (3,) in the camera's
                level optical frame pointing toward the plane (n3 > 0), the distance d > 0 (m)
                and the plane's image polygon [[u, v], ...] (None: the whole image;
                INLIER_REGION: the hull of the frame's inliers against the last key); or None
                when there is no plane to propose (the frame then cannot become a key).

        Raises:
            ValueError: a bad image, pose or plane (named); the first frame cannot be a key.
        """
        frame = self._checked(gray, pose, plane)
        self.frames += 1
        self._last, self._last_is_key = frame, False
        if not self._keys:
            problem = self._make_key(frame, 'first')
            if problem is not None:
                raise ValueError(f'the first frame must be a key but cannot be one: {problem}')
            self._last_is_key = True
            return TeachStep(True, 'first', tracked=True, error=0.0)
        error, inliers = self._track(frame.gray)
        frame.inliers = self._inliers
        against = len(self._keys) - 1
        fallback = False
        if error is None:
            if not self._prev_is_key and self._make_key(self._prev, 'fallback') is None:
                fallback = True
                error, inliers = self._track(frame.gray)
                frame.inliers = self._inliers
                against = len(self._keys) - 1
            if error is None:
                problem = self._make_key(frame, 'gap')
                if problem is not None:
                    self.refused += 1
                    return TeachStep(False, f'not tracked, and not a key: {problem}', fallback)
                self.gaps += 1
                self._last_is_key = True
                return TeachStep(True, 'gap', fallback)
        h = self._h
        reason = self._due(error, inliers, frame.pose)
        if reason:
            problem = self._make_key(frame, reason)
            if problem is None:
                self._last_is_key = True
                return TeachStep(True, reason, fallback, True, error, inliers, h, against)
            self.refused += 1
            reason = f'{reason} due, but not a key: {problem}'
        self._prev, self._prev_is_key = frame, False
        return TeachStep(False, reason or ('fallback' if fallback else ''), fallback, True, error, inliers,
                         h, against)

    def finish(self) -> bool:
        """Make the last frame a key (the route's goal) if it is not one; whether it became one.

        Raises:
            ValueError: no frame was taught, or the last frame cannot be a key (named).
        """
        if self._last is None:
            raise ValueError('no frame was taught')
        if self._last_is_key:
            return False
        problem = self._make_key(self._last, 'last')
        if problem is not None:
            raise ValueError(f'the last frame must be a key but cannot be one: {problem}')
        self._last_is_key = True
        return True

    # -- output ----------------------------------------------------------------------------

    def keys(self) -> list[tuple[RouteKey, np.ndarray]]:
        """The keys so far, in driving order, each with its image (grey, native size)."""
        return list(zip(self._keys, self._images, strict=True))

    @property
    def reasons(self) -> list[str]:
        """Why each key was made (KEY_REASONS), in key order."""
        return list(self._reasons)

    def write(self, folder: str | os.PathLike, frame_id: str = 'odom', camera: tuple | None = None) -> Route:
        """Write the keys as a new route folder (behavior/route.write_route: atomic); the loaded Route.

        camera: (K, lens, source) of the images (K at their size, lens None or a core.lens.Lens,
        source 'camera_info' or 'parameters'): each key gets its calibration sidecar
        (key_000.yaml beside key_000.png, the goal files' format); None: no sidecars.
        """
        if not self._keys:
            raise ValueError('no keys to write: no frame was taught')
        keys, images, extra = list(self._keys), {}, {}
        for i, (key, img) in enumerate(zip(self._keys, self._images, strict=True)):
            ok, png = cv2.imencode('.png', img)
            if not ok:
                raise ValueError(f'key {i} cannot be encoded as PNG')
            images[key.image] = png.tobytes()
            if camera is not None:
                k, lens, source = camera
                sidecar = goal_sidecar_path(key.image)
                extra[sidecar] = calibration_text(key.image, images[key.image], k, img.shape[1], img.shape[0],
                                                  source, lens).encode()
                keys[i] = dataclasses.replace(key, calibration=sidecar)
        return write_route(folder, keys, images, frame_id, extra)


class KeyPlanes:
    """Each key's plane on a real robot: a given plane, or the online estimate over the motion after it.

    Without ground truth a key's n and d come from `fallback` (the plane a user measured, e.g.
    a wall ahead at a known distance) or, with `estimate`, from a NormalEstimator (the
    controller's, core/normal_estimate.py: the same object, docs/normal-estimation.md) fed with
    the homographies of the frames tracked against that key and the odometry poses of those
    frames. When the next key is made the estimate of the previous one, if trustworthy,
    replaces its plane (d only if its d is trustworthy). The estimate needs translation that is
    not along the normal (driving straight at a wall gives none, a sideways or oblique drive
    does): where it never becomes trustworthy the key keeps the fallback, and `sources` says
    so.
    """

    def __init__(self, fallback: tuple, estimate: bool = False, estimator_config=None):
        from dhc_ros.core.normal_estimate import EstimatorConfig

        n, d = fallback
        n = np.asarray(n, dtype=float).reshape(-1)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0 or n[2] <= 0:
            raise ValueError(f'the teach plane n must be a finite 3-vector with n3 > 0, got {fallback[0]!r}')
        if not (math.isfinite(d) and d > 0):
            raise ValueError(f'the teach plane d must be > 0 m, got {d!r}')
        self.fallback = (tuple(float(v) for v in n / np.linalg.norm(n)), float(d))
        self.estimate = bool(estimate)
        self._config = estimator_config or EstimatorConfig()
        self._estimator = None
        self._key: int | None = None
        self.sources: list[str] = []  # per key: 'parameters' or 'estimate' (n and d), 'estimate n'

    def plane(self) -> tuple:
        """The plane to propose for a frame (RouteTeacher.on_frame): the fallback n, d, INLIER_REGION."""
        return self.fallback[0], self.fallback[1], INLIER_REGION

    def on_step(self, teacher: RouteTeacher, step: TeachStep, t_ns: int, odom) -> list[str]:
        """After each on_frame: settle the plane of every key that got a successor, feed the estimator.

        Returns notes for the log, one per key whose plane was settled.
        """
        from dhc_ros.core.normal_estimate import NormalEstimator

        notes = []
        last = len(teacher.keys()) - 1
        while self._key is None or self._key < last:  # a step can make two keys (a fallback)
            if self._key is not None:
                notes.append(self._settle(teacher, self._key))
            self._key = 0 if self._key is None else self._key + 1
            self.sources.append('parameters')
            self._estimator = NormalEstimator(self._config) if self.estimate else None
        if self._estimator is not None and step.h is not None and step.against == self._key:
            self._estimator.update(step.h, t_ns, odom)
        return notes

    def finish(self, teacher: RouteTeacher) -> str:
        """Settle the last key's plane (before writing)."""
        return '' if self._key is None else self._settle(teacher, self._key)

    def _settle(self, teacher: RouteTeacher, index: int) -> str:
        est = None if self._estimator is None else self._estimator.estimate
        if est is None or not est.trustworthy:
            why = '' if est is None else f' (estimate not trustworthy: {est.reason})'
            n, d = self.fallback
            return f'key {index}: plane n {n}, d {d:g} m from the parameters{why}'
        d = est.d if est.d_trustworthy else self.fallback[1]
        teacher.set_plane(index, est.n, d)
        self.sources[index] = 'estimate' if est.d_trustworthy else 'estimate n'
        return (f'key {index}: plane estimated from {est.frames} frames: n ({est.n[0]:.3f}, {est.n[1]:.3f}, '
                f'{est.n[2]:.3f}) +- {est.n_std_deg:.1f} deg, d {d:.3f} m '
                f'({"estimated" if est.d_trustworthy else "from the parameters"})')


class TeachSession:
    """A teach on a robot: camera frames and odometry in, a route folder out (tracker_node, teach).

    The operator drives the route (a joystick); each frame with a recent odometry pose goes to a
    RouteTeacher, with the plane KeyPlanes proposes; `finish()` makes the last frame a key,
    settles the planes and writes the folder (write_route: atomically, never over an existing
    folder). Frames without odometry younger than `max_odom_age` are not taught (a key's pose
    would be wrong).

    Args:
        folder: the route folder to write (must not exist yet: checked now and at finish).
        cfg: the key criterion.
        planes: where each key's n and d come from.
        frame_id: the odometry frame (route.yaml's frame_id).
        max_odom_age: s between a frame and the odometry pose used for it.
    """

    def __init__(self, folder: str | os.PathLike, cfg: TeachConfig, planes: KeyPlanes,
                 frame_id: str = 'odom', max_odom_age: float = 0.5):
        if os.path.exists(folder):
            raise ValueError(f'{folder}: exists already; a route is taught into a new folder')
        self.folder, self.cfg, self.planes, self.frame_id = str(folder), cfg, planes, frame_id
        self.max_odom_age = float(max_odom_age)
        self.teacher: RouteTeacher | None = None
        self._odom: tuple[float, tuple[float, float, float]] | None = None
        self.state = 'teaching'  # then 'written', or 'failed'
        self.skipped_no_odom = 0

    def on_odometry(self, pose, t: float) -> None:
        self._odom = (float(t), tuple(float(v) for v in pose))

    def on_frame(self, gray: np.ndarray, t: float, make_teacher) -> tuple[str, ...]:
        """One frame at time t (s): the events (a key taught, a plane settled).

        make_teacher() builds the RouteTeacher at the first frame (the camera is known by then).
        """
        if self.state != 'teaching':
            return ()
        if self._odom is None or abs(t - self._odom[0]) > self.max_odom_age:
            self.skipped_no_odom += 1
            return ()
        if self.teacher is None:
            self.teacher = make_teacher()
        before = len(self.teacher.keys())
        step = self.teacher.on_frame(gray, self._odom[1], self.planes.plane())
        events = list(self.planes.on_step(self.teacher, step, int(t * 1e9), self._odom[1]))
        for k in range(before, len(self.teacher.keys())):
            key = self.teacher.keys()[k][0]
            why = self.teacher.reasons[k]
            events.append(f'key {k} taught ({why}) at pose ({key.pose[0]:.3f}, {key.pose[1]:.3f}, '
                          f'{key.pose[2]:.3f})')
        return tuple(events)

    def finish(self, camera: tuple | None = None) -> tuple[bool, str]:
        """Make the last frame a key, settle the planes, write the folder: (success, message).

        camera: (K, lens, source) for the keys' calibration sidecars (RouteTeacher.write).
        """
        if self.state != 'teaching':
            return False, f'the teach is {self.state} already'
        if self.teacher is None:
            return False, 'nothing taught yet: no frame with odometry came'
        try:
            self.teacher.finish()
            self.planes.on_step(self.teacher, TeachStep(False), 0, None)
            self.planes.finish(self.teacher)
            route = self.teacher.write(self.folder, self.frame_id, camera)
        except (ValueError, OSError) as exc:
            return False, f'route not written: {exc}'
        self.state = 'written'
        sources = ', '.join(f'{k}: {s}' for k, s in enumerate(self.planes.sources))
        return True, f'wrote {self.folder}: {len(route.keys)} keys (planes {sources})'

    def fields(self) -> dict[str, str]:
        """The teach's status fields (route/status, tracker/status)."""
        keys = 0 if self.teacher is None else len(self.teacher.keys())
        return {'teach_state': self.state, 'teach_keys': str(keys), 'teach_folder': self.folder,
                'teach_frames_without_odometry': str(self.skipped_no_odom)}


def _hull_region(points, shape: tuple[int, int]) -> tuple[tuple[float, float], ...] | None:
    """The convex hull (clipped to the image) of a frame's inlier points, or None (the whole image)."""
    if points is None or len(points) < 3:
        return None
    h, w = shape
    pts = np.clip(np.asarray(points, dtype=np.float64).reshape(-1, 2), 0.0, [w - 1.0, h - 1.0])
    pts = pts.astype(np.float32)  # convexHull takes float32 or int32 points
    hull = cv2.convexHull(pts).reshape(-1, 2)
    if len(hull) < 3 or cv2.contourArea(hull) < MIN_HULL_FRACTION * w * h:
        return None
    return tuple((float(u), float(v)) for u, v in hull)


def teach_world(out: str | os.PathLike, world_file: str, speed: float = 0.5, turn_rate: float = 0.5,
                rate: float = 10.0, cfg: TeachConfig | None = None,
                sim_overrides: dict | None = None) -> dict:
    """Teach the route of a world file in the simulator and write it to `out`; the summary.

    `dhc route teach`, `dhc demo --route` and `dhc experiments route` teach with it: the world's
    route driven at `speed` m/s, turning in place at `turn_rate` rad/s, a frame every 1/`rate` s;
    each key's plane from the world's ground truth (core/route_geometry.py). cfg: the key
    criterion (default TeachConfig()). The camera is sim_node's for that world at its
    default parameters (a Simulator with the world's rectangles: the same WorldRenderer, camera,
    mount and background), or with sim_overrides (e.g. `dhc demo --route --realistic`'s
    camera), the tracker tracker_node's at its defaults.
    """
    import collections
    import itertools
    import time

    from dhc_ros.core.route_geometry import dominant_plane, drive_route
    from dhc_ros.core.simulator import Simulator
    from dhc_ros.params import sim_params, tracker_params

    cfg = cfg or TeachConfig()
    out = Path(out)
    if out.exists():
        raise ValueError(f'{out}: exists already; a route is written into a new folder')
    world = sim_params.load_sim_world(world_file)
    if world is None:
        raise ValueError('--world must name a world file or a shipped world')
    if len(world.route) < 2:
        raise ValueError(f'{world.source}: has no route to teach (a `route:` of at least two poses)')
    s = sim_params.SimSettings.from_parameters(
        sim_params.TABLE.resolve({**(sim_overrides or {}), 'world_file': world_file,
                                  'start_pose': list(world.route[0])}))
    sim = Simulator(s.scenario, None, s.sim, background=s.background, mount=s.mount, lens=s.lens,
                    scene=world.textured_rects())
    tracker = tracker_params.TrackerSettings.from_parameters(tracker_params.TABLE.defaults()).tracker
    teacher = RouteTeacher(s.scenario.camera.K, tracker, cfg, lens=s.lens, level=s.mount.level_rotation())
    poses = drive_route(world.route, speed, turn_rate, rate)
    t0 = time.perf_counter()
    for pose in poses:
        view = dominant_plane(sim.renderer, pose)
        teacher.on_frame(sim.render(pose, mono=True), pose, None if view is None else view.plane)
    teacher.finish()
    seconds = time.perf_counter() - t0
    # The sidecars record sim_node's camera_info for these keys (K at native size, its lens).
    route = teacher.write(out, s.odom_frame, (s.scenario.camera.K, s.lens, 'camera_info'))
    length = sum(math.dist(a[:2], b[:2]) for a, b in itertools.pairwise(world.route))
    turned = sum(abs(math.remainder(b[2] - a[2], math.tau)) for a, b in itertools.pairwise(world.route))
    n_keys = len(route.keys)
    return {'route': str(out), 'world': str(world.source), 'keys': n_keys, 'length_m': round(length, 3),
            'turn_rad': round(turned, 3), 'keys_per_m': round(n_keys / length, 3) if length > 0 else None,
            'frames': len(poses), 'seconds': round(seconds, 3), 'gaps': teacher.gaps,
            'refused': teacher.refused, 'reasons': dict(collections.Counter(teacher.reasons)),
            'speed': speed, 'turn_rate': turn_rate, 'rate': rate, 'config': dataclasses.asdict(cfg)}
