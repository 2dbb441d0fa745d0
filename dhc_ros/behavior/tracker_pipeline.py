"""tracker_node's behaviour without ROS: camera info, goal image, the per-frame step, the status.

tracker_node drives a TrackerPipeline from its callbacks; `dhc bag process` drives the same
object with a bag's messages in receive order, so a replay is the live node's run. Messages are
read through their fields only (dhc_ros.msgs), so rclpy's, rosbags' and msgs/cdr.py's
messages all work.

A frame that cannot be used is dropped with a kind (DROP_KINDS) and a reason: the decoding
checks of msgs/images.msg_to_gray and compressed_to_gray, a size that differs from the
CameraInfo or the goal image, a CameraInfo that was refused ('camera_info': an unknown
distortion model, say: the lens cannot be modelled, so nothing is published until a usable
CameraInfo comes), and a failure inside the tracker. Nothing about one image can stop the
pipeline.

The lens (core/lens.py) comes from CameraInfo: K and D for raw images, or P's left 3x3 with
the `rectified` setting. The camera_mount setting's roll and pitch make the published H the
level camera's (core/camera_mount.py).

Images arrive at their native size (the size camera_info, the goal image and a saved goal
are in); with process_width they are downscaled before tracking and the tracker's lens is
scaled to match (core.image_scale), so H is the same at any processing width.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import tempfile
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from dhc_ros.behavior.goal_files import GoalCalibration, calibration_text, goal_sidecar_path
from dhc_ros.behavior.route import load_route
from dhc_ros.behavior.route_repeat import RouteFrame, RouteRepeat
from dhc_ros.behavior.route_teach import KeyPlanes, RouteTeacher, TeachConfig, TeachSession
from dhc_ros.core.feature_tracker import Tracker
from dhc_ros.core.homography import intrinsics_matrix
from dhc_ros.core.image_scale import downscale, process_size, scale_intrinsics
from dhc_ros.core.lens import Lens
from dhc_ros.core.route_follower import FollowConfig
from dhc_ros.core.tracker_gates import TrackResult
from dhc_ros.msgs.cdr import image_from_cdr
from dhc_ros.msgs.images import ImageError, image_msg_to_gray, image_msg_to_gray_for_width

if TYPE_CHECKING:
    from dhc_ros.msgs.homography_msg import RouteTag
    from dhc_ros.params.tracker_params import TrackerSettings

__all__ = ['DROP_KINDS', 'CameraIntrinsics', 'FrameOutcome', 'GoalCalibration', 'Status', 'TrackerPipeline',
           'goal_sidecar_path']

DROP_KINDS = ImageError.KINDS + ('size', 'camera_info', 'processing')
# Why frames are dropped before the first camera_info when the intrinsics parameter is unset.
NO_CAMERA_INFO = ('no camera_info yet: nothing is tracked before a camera_info of the image size '
                  '(or set the intrinsics parameter)')


@dataclass(frozen=True)
class CameraIntrinsics:
    """The camera's lens (intrinsics K, distortion) and the image size (0 x 0: unknown)."""

    lens: Lens

    @property
    def K(self) -> np.ndarray:  # noqa: N802 (the usual symbol)
        return self.lens.K

    @property
    def width(self) -> int:
        return self.lens.width

    @property
    def height(self) -> int:
        return self.lens.height

    @classmethod
    def from_msg(cls, msg, rectified: bool = False) -> CameraIntrinsics:
        """From a sensor_msgs/CameraInfo; ValueError naming what cannot be used.

        rectified: the images are image_proc's image_rect: P's left 3x3, no distortion.
        """
        return cls(Lens.from_camera_info(msg, rectified))

    @classmethod
    def from_matrix(cls, k, width: int, height: int, distortion_model: str = '',
                    d=()) -> CameraIntrinsics:
        """From K (3, 3) and optionally a distortion; ValueError if unusable."""
        return cls(Lens.from_fields(width, height, distortion_model, d, np.asarray(k, dtype=float)))

    def size_problem(self, size: tuple[int, int], what: str) -> str | None:
        """Why an image of size (width, height) does not belong to this camera, or None."""
        if self.width and tuple(size) != (self.width, self.height):
            return f'{what} is {size[0]}x{size[1]} but camera_info says {self.width}x{self.height}'
        return None


def _atomic_write(path: str, data: bytes) -> None:
    """Write data to path through a temporary file in its folder: a reader sees the old or the new file."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix='.' + os.path.basename(path) + '.', suffix='.tmp')
    try:
        with os.fdopen(fd, 'wb') as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@dataclass(frozen=True)
class FrameOutcome:
    """What the pipeline made of one camera image.

    Attributes:
        result: the tracker's result; None when the image was dropped.
        dropped: (kind, reason) when the image was dropped, else None.
        gray: the decoded image (None if it could not be decoded), for the debug view.
        goal: the goal image the frame was compared with (None without one).
        capture: (success, message) of a goal capture requested with this frame, else None.
        header: the image's header (stamp, frame_id), to stamp what the frame gives; None if the
            serialized image could not be read.
        route: repeating a route, what the route made of the frame (the tag H is published
            with, why an H is withheld, the events); None otherwise.
    """

    result: TrackResult | None
    dropped: tuple[str, str] | None = None
    gray: np.ndarray | None = None
    goal: np.ndarray | None = None
    capture: tuple[bool, str] | None = None
    header: object = None
    route: RouteFrame | None = None

    @property
    def H(self) -> np.ndarray | None:  # noqa: N802 (the paper's symbol)
        """The Euclidean homography to publish, or None (repeating a route: only with its tag)."""
        if self.result is None or (self.route is not None and self.route.tag is None):
            return None
        return self.result.H

    @property
    def route_tag(self) -> RouteTag | None:
        """The route tag to publish H with (None without a route)."""
        return None if self.route is None else self.route.tag


@dataclass(frozen=True)
class Status:
    """tracker/status content: level 'ok', 'warn' or 'stale', a message, key -> text fields."""

    level: str
    message: str
    fields: dict[str, str]


class TrackerPipeline:
    """The tracker node's state and per-message steps.

    Attributes:
        settings: the current TrackerSettings.
        tracker: the core Tracker (its state carries tracks from frame to frame).
        camera: intrinsics from camera info (or a calibration file), or None: the `intrinsics`
            parameter is used until one comes.
        camera_error: why the last CameraInfo was refused ('' if it was not); while set, every
            image is dropped (kind 'camera_info').
        awaiting_calibration: the last image was dropped for want of a camera_info of its size
            (none yet, without the intrinsics parameter, or one of another size).
        dropped: drop kind -> count.
        skipped: images the driver received but replaced by a newer one before they were
            processed (tracker_node counts them; a bag replay processes every image).
        frames, frames_tracking: images processed, and those that gave a homography.
        goal_native: the goal image at its native size (what is saved), or None.
        goal_calibration: the sidecar of the goal image file, when it had one.
        goal_origin, goal_error: where the goal came from; why the last goal was refused.
        last_result, last_drop: the last processed frame's result and the last drop ('kind: why').
    """

    def __init__(self, settings: TrackerSettings):
        self.settings = settings
        self.camera: CameraIntrinsics | None = None
        self.camera_error = ''
        self._info_key: tuple | None = None  # the last CameraInfo taken (_calibration_key)
        self.awaiting_calibration = False  # the last image had no camera_info of its size
        self._tracker = Tracker(None, self._parameter_k(settings), settings.tracker,
                                level=_level(settings))
        self.route: RouteRepeat | None = None
        self.teach: TeachSession | None = None
        self.goal_origin = 'none'
        self.goal_error = ''
        self.dropped = dict.fromkeys(DROP_KINDS, 0)
        self.skipped = 0
        self.goal_native: np.ndarray | None = None
        self.goal_calibration: GoalCalibration | None = None
        self.goal_saved = ''
        # (sx, sy) from native to processed pixels, for the native size last seen.
        self._scale = (1.0, 1.0)
        self.frames = 0
        self.frames_tracking = 0
        self.last_result: TrackResult | None = None
        self.last_drop = ''

    # -- settings ------------------------------------------------------------------------
    def check(self, settings: TrackerSettings) -> None:
        """ValueError if `settings` would refuse the current goal image (e.g. min_goal_features grew)."""
        if settings.tracker != self.settings.tracker:
            for t in self._all_trackers():
                _rebuilt(t, settings.tracker)

    def configure(self, settings: TrackerSettings) -> None:
        """Take new settings; the goal is kept (check() them first), the tracks start again."""
        old, self.settings = self.settings, settings
        if settings.tracker != old.tracker:
            self._tracker = Tracker(self._tracker.goal_image, self._tracker.K, settings.tracker,
                                    self._tracker.lens, self._tracker.level)
            if self.route is not None:
                self.route.trackers = [_rebuilt(t, settings.tracker) for t in self.route.trackers]
        if self.camera is None:
            self._apply_intrinsics()
        if settings.camera_mount != old.camera_mount:
            for t in self._all_trackers():
                t.set_level_rotation(_level(settings))

    @property
    def tracker(self) -> Tracker:
        """The tracker the frames go to: the goal's, or the current route key's."""
        return self._tracker if self.route is None else self.route.tracker

    def _all_trackers(self) -> list[Tracker]:
        return [self._tracker] + ([] if self.route is None else self.route.trackers)

    # -- processing size -------------------------------------------------------------------
    @staticmethod
    def _parameter_k(settings: TrackerSettings) -> np.ndarray:
        # Without intrinsics the tracker still needs a K to exist; on_image tracks nothing until
        # a camera_info comes, so this stand-in never shapes a homography.
        return intrinsics_matrix(*(settings.intrinsics or (1.0, 1.0, 0.0, 0.0)))

    @property
    def has_intrinsics(self) -> bool:
        """Whether a K is known: from a camera_info (or calibration file), or the intrinsics parameter."""
        return self.camera is not None or self.settings.intrinsics is not None

    def _intrinsics_source(self) -> str:
        if self.camera is not None:
            return 'camera_info'
        return 'parameters' if self.settings.intrinsics is not None else 'none'

    def _native_k(self) -> np.ndarray:
        """K at the images' native size: the camera's, or the intrinsics parameter's."""
        return self.camera.K if self.camera is not None else self._parameter_k(self.settings)

    def _native_lens(self) -> Lens | None:
        """The camera's lens at the images' native size (None: the intrinsics parameter, a pinhole)."""
        return None if self.camera is None else self.camera.lens

    def _apply_intrinsics(self) -> None:
        """The tracker's lens: the camera's (or the intrinsics parameter's), scaled to the processing size."""
        for t in self._all_trackers():
            if self.camera is not None:
                t.set_lens(self.camera.lens.scaled(*self._scale))
            else:
                t.set_intrinsics(scale_intrinsics(self._native_k(), *self._scale))

    def _processed(self, gray: np.ndarray, native: tuple[int, int] | None = None) -> np.ndarray:
        """The image at the processing size; the tracker's lens is scaled for it.

        native: the image's (width, height) when gray is a reduced decoding of it (a JPEG decoded
        at 1/r by libjpeg: its pixel centres follow the same convention as INTER_AREA's).
        """
        w, h = native if native is not None else (gray.shape[1], gray.shape[0])
        size = process_size(w, h, self.settings.process_width)
        scale = (size[0] / w, size[1] / h)
        if scale != self._scale:
            self._scale = scale
            self._apply_intrinsics()
        return downscale(gray, size)

    # -- camera ------------------------------------------------------------------------------
    def set_camera(self, camera: CameraIntrinsics) -> bool:
        """Use this lens from the next frame on; True if it changed (K or distortion)."""
        self.camera_error = ''
        self._info_key = None
        changed = self.camera is None or camera.lens != self.camera.lens
        self.camera = camera
        if changed:
            self._apply_intrinsics()
        return changed

    def on_camera_info(self, msg) -> bool:
        """A sensor_msgs/CameraInfo; True if the lens changed.

        ValueError if it cannot be used (malformed K, unknown distortion model, ...): the
        lens stays, but images are dropped (kind 'camera_info') until a usable one comes, so
        nothing is published with a lens the tracker cannot model.
        """
        # A camera repeats the same calibration with every frame: the fields the lens is made
        # of, compared as they come, spare building and comparing a Lens 30 times a second.
        key = _calibration_key(msg, self.settings.rectified)
        if key is not None and key == self._info_key and not self.camera_error:
            return False
        try:
            camera = CameraIntrinsics.from_msg(msg, self.settings.rectified)
        except ValueError as exc:
            self._info_key = None
            self.camera_error = f'camera_info refused: {exc}'
            raise
        changed = self.set_camera(camera)
        self._info_key = key
        return changed

    # -- the goal ------------------------------------------------------------------------------
    def set_goal(self, gray: np.ndarray, origin: str) -> str | None:
        """Make gray (native size) the goal; the reason if refused (the previous goal stays)."""
        problem = None if self.camera is None else self.camera.size_problem(gray.shape[::-1], 'goal image')
        if problem:
            return problem
        previous = self._scale
        try:
            self._tracker.set_goal(self._processed(gray))
        except ValueError as exc:
            if self._scale != previous:
                self._scale = previous
                self._apply_intrinsics()
            return str(exc)
        self.goal_native = gray.copy()
        self.goal_origin, self.goal_error = origin, ''
        self.goal_calibration = None
        return None

    def load_route(self, folder: str, follow: FollowConfig, reverse: bool = False,
                   start: bool = True) -> None:
        """Repeat the route in `folder`: every key becomes a goal; ValueError naming the route and key.

        Each key's tracker is built now, its goal features limited to the key's region (at the
        processing size), so a switch costs nothing. The keys must all have one size, which the
        camera's images must have too (checked per frame, as for a goal image).
        """
        route = load_route(folder)
        images = [route.image(k) for k in range(len(route.keys))]
        sizes = {img.shape for img in images}
        if len(sizes) != 1:
            found = sorted(s[::-1] for s in sizes)
            raise ValueError(f'route {folder}: the key images differ in size ({found}): a route is '
                             'taught with one camera')
        native = images[0].shape
        problem = None if self.camera is None else \
            self.camera.size_problem(native[::-1], f'route {folder} key image')
        if problem:
            raise ValueError(problem)
        trackers = []
        for k, img in enumerate(images):
            gray = self._processed(img)
            mask = route.region_mask(k, native)
            if mask.shape != gray.shape:
                mask = cv2.resize(mask, (gray.shape[1], gray.shape[0]), interpolation=cv2.INTER_NEAREST)
            t = Tracker(None, self._tracker.K, self.settings.tracker, self._tracker.lens, self._tracker.level)
            try:
                t.set_goal(gray, mask)
            except ValueError as exc:
                raise ValueError(f'route {folder}: key {k} ({route.keys[k].image}): {exc}') from None
            trackers.append(t)
        self.route = RouteRepeat(route, trackers, follow, reverse, start)
        self._apply_intrinsics()
        self.goal_native = images[0]
        self.goal_origin, self.goal_error, self.goal_calibration = f'route {folder}', '', None

    def start_teach(self, folder: str, teach: dict) -> None:
        """Teach a new route into `folder` from the frames and on_odometry (TrackerSettings.teach).

        Frames are taught at their native size with the camera's own lens (the keys are what a
        repeat with this camera compares its images with); no homography is published.
        """
        planes = KeyPlanes((teach['n'], teach['d']), teach['plane'] == 'estimate')
        self.teach = TeachSession(folder, TeachConfig(**teach['config']), planes,
                                  max_odom_age=teach['max_odom_age'])
        self.goal_origin = f'teach into {folder}'

    def finish_teach(self) -> tuple[bool, str]:
        """End the teach: the route folder written, each key with its calibration sidecar."""
        return self.teach.finish((self._native_k(), self._native_lens(), self._intrinsics_source()))

    def _make_teacher(self) -> RouteTeacher:
        return RouteTeacher(self._native_k(), self.settings.tracker, self.teach.cfg, lens=self._native_lens(),
                            level=_level(self.settings))

    def on_odometry(self, pose, t: float) -> None:
        """The base's odometry pose (x, y, yaw) at t (s): what a key taught now records."""
        if self.teach is not None:
            self.teach.on_odometry(pose, t)

    def load_goal_file(self, path: str) -> None:
        """Read a goal image file (and its calibration file, if beside it); ValueError naming the file.

        The calibration file (goal_sidecar_path) must describe an image of the goal's size and,
        when it records one, the goal's SHA-256: a pair that does not belong together is refused.
        """
        if not os.path.isfile(path):
            raise ValueError(f'goal image file {path!r} does not exist')
        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise ValueError(f'goal image file {path!r} cannot be read as an image')
        calibration = None
        sidecar = goal_sidecar_path(path)
        if os.path.isfile(sidecar) and sidecar != path:
            calibration = GoalCalibration.load(sidecar)
            if (calibration.width, calibration.height) != (img.shape[1], img.shape[0]):
                raise ValueError(f'goal image file {path!r} is {img.shape[1]}x{img.shape[0]} but its '
                                 f'calibration {sidecar!r} says {calibration.width}x{calibration.height}')
            with open(path, 'rb') as f:
                digest = hashlib.sha256(f.read()).hexdigest()
            if calibration.sha256 and calibration.sha256 != digest:
                raise ValueError(f'goal calibration {sidecar!r} was saved with another image than {path!r} '
                                 '(SHA-256 differs): capture the goal again')
        reason = self.set_goal(img, f'file {path}')
        if reason:
            raise ValueError(f'goal image file {path!r} is refused: {reason}')
        self.goal_calibration = calibration

    def goal_camera_problem(self) -> str | None:
        """Why the current camera is not the one the goal file was saved with, or None.

        A different size is refused (every frame is then dropped as 'size'); a different K is
        a warning: the homography assumes one camera for the goal and the current image.
        """
        cal, cam = self.goal_calibration, self.camera
        if cal is None or cam is None:
            return None
        if cam.width and (cam.width, cam.height) != (cal.width, cal.height):
            return (f'camera_info says {cam.width}x{cam.height} but the goal image was saved from a '
                    f'{cal.width}x{cal.height} camera: every frame is dropped; capture the goal again')
        if not np.allclose(cam.K, cal.K, rtol=1e-3, atol=0.5):
            now, then = (np.round(k[:2].reshape(-1), 2).tolist() for k in (cam.K, cal.K))
            return (f'camera_info K {now} differs from the K the goal was saved with {then}: the '
                    'homography assumes one camera (tracking goes on)')
        return None

    def save_goal(self, path: str) -> None:
        """Save the goal (native size) as PNG at path and its calibration beside it; OSError/ValueError.

        Each file is written to a temporary file and renamed over the old one, so neither is
        ever half-written; the calibration records the image's SHA-256, so a pair left
        mismatched by a crash between the two renames is refused when loaded.
        """
        if self.goal_native is None:
            raise ValueError('there is no goal image to save')
        ok, png = cv2.imencode('.png', self.goal_native)
        if not ok:
            raise ValueError('the goal image could not be encoded as PNG')
        if not self.has_intrinsics:
            raise ValueError('no calibration to save with the goal: no camera_info has arrived '
                             '(and the intrinsics parameter is not set)')
        data = png.tobytes()
        h, w = self.goal_native.shape
        text = calibration_text(path, data, self._native_k(), w, h, self._intrinsics_source(),
                                self._native_lens())
        _atomic_write(path, data)
        _atomic_write(goal_sidecar_path(path), text.encode())

    def on_goal_image(self, msg) -> str | None:
        """A goal image message (used with goal_source topic); the reason if refused."""
        if self.settings.goal_source != 'topic':
            return None
        try:
            reason = self.set_goal(image_msg_to_gray(msg), 'camera/goal_image')
        except ImageError as exc:
            reason = str(exc)
        if reason:
            self.goal_error = f'goal image from camera/goal_image refused: {reason}'
        return reason

    # -- frames ----------------------------------------------------------------------------------
    def _drop(self, kind: str, reason: str, gray=None, capture=None, header=None) -> FrameOutcome:
        self.dropped[kind] += 1
        self.last_drop = f'{kind}: {reason}'
        return FrameOutcome(None, (kind, reason), gray, self.tracker.goal_image, capture, header)

    def on_image(self, msg, capture: bool = False) -> FrameOutcome:
        """One camera image message (sensor_msgs/Image or CompressedImage): decode, check its size, track.

        With capture=True the image first becomes the goal (if it can), and the outcome's
        `capture` says how that went. The outcome's gray is the image as processed (downscaled
        with process_width).

        msg may also be the serialized (CDR) bytes of a sensor_msgs/Image, as a raw
        subscription hands them over: read in place (msgs/cdr.py), without rclpy's copy of the
        pixels; bytes that are not a complete Image are dropped (kind 'decode').
        """
        if isinstance(msg, (bytes, bytearray, memoryview)):
            try:
                msg = image_from_cdr(msg)
            except ValueError as exc:
                return self._drop('decode', f'serialized sensor_msgs/Image unreadable: {exc}')
        header = getattr(msg, 'header', None)
        try:
            # A capture keeps the native image (the goal is stored at native size); otherwise a
            # JPEG is decoded no larger than the processing needs (libjpeg's scaled decoding).
            gray, native = image_msg_to_gray_for_width(
                msg, 0 if capture or self.teach is not None else self.settings.process_width)
        except ImageError as exc:
            return self._drop(exc.kind, str(exc), header=header)
        if self.camera_error:
            return self._drop('camera_info', self.camera_error, gray, header=header)
        problem = None if self.camera is None else self.camera.size_problem(native, 'image')
        # No calibration of this image size: nothing to track with until a camera_info of it.
        self.awaiting_calibration = bool(problem) or not self.has_intrinsics
        if problem:
            return self._drop('size', problem, gray, header=header)
        captured = self._capture(gray) if capture else None
        if not self.has_intrinsics:
            return self._drop('camera_info', NO_CAMERA_INFO, gray, captured, header)
        if self.teach is not None:
            try:
                events = self.teach.on_frame(gray, _stamp_s(header), self._make_teacher)
            except Exception as exc:  # noqa: BLE001 (no image may stop the node)
                return self._drop('processing', f'{type(exc).__name__}: {exc}', gray, captured, header)
            self.frames += 1
            taught = RouteFrame(None, withheld='teaching: no homography is published', events=events)
            return FrameOutcome(None, None, gray, None, captured, header, taught)
        goal = self.goal_native if self.tracker.has_goal else None
        if goal is not None and native != goal.shape[::-1]:
            return self._drop('size', f'image is {native[0]}x{native[1]} but the goal image is '
                                      f'{goal.shape[1]}x{goal.shape[0]}', gray, captured, header)
        gray = self._processed(gray, native)
        goal = self.tracker.goal_image
        route = None
        try:
            if self.route is None:
                result = self.tracker.process(gray)
            else:
                route = self.route.process(gray, _stamp_s(header))
                result = route.result
                goal = self.tracker.goal_image  # the key that took the frame (a start may pick one)
        except Exception as exc:  # noqa: BLE001 (no image may stop the node)
            return self._drop('processing', f'{type(exc).__name__}: {exc}', gray, captured, header)
        out = FrameOutcome(result, None, gray, goal, captured, header, route)
        if result is None:  # the route is stopped or paused: nothing was tracked
            return out
        self.frames += 1
        if out.H is not None:
            self.frames_tracking += 1
        self.last_result = result
        return out

    def _capture(self, gray: np.ndarray) -> tuple[bool, str]:
        if self.teach is not None:
            return False, 'goal_source is teach: the keys are taught from the frames, not captured'
        if self.route is not None:
            return False, 'goal_source is route: the goals are the route keys (route_folder)'
        reason = self.set_goal(gray, 'capture_goal')
        if reason:
            self.goal_error = f'captured goal image refused: {reason}'
            return False, reason
        n_kp, n_c = self.tracker.n_goal_features
        message = f'goal captured: {gray.shape[1]}x{gray.shape[0]}, {n_kp} keypoints, {n_c} corners'
        path = self.settings.goal_save_file
        if path:
            try:
                self.save_goal(path)
            except (OSError, ValueError) as exc:
                self.goal_saved = f'failed: {exc}'
                return True, f'{message}; NOT saved to {path}: {exc}'
            self.goal_saved = path
            message += f'; saved to {path} and {goal_sidecar_path(path)}'
        return True, message

    # -- status ---------------------------------------------------------------------------------
    def status(self, result: TrackResult | None, processing_ms: float | None = None,
               stale: str = '') -> Status:
        """tracker/status for a frame's result (or None), or a stale notice.

        processing_ms None leaves out the wall-clock timing fields (a replay's outputs are then
        a function of its input alone).
        """
        if stale:
            # Images come but none can be tracked before a calibration: a set-up to fix (WARN),
            # not a camera gone quiet (STALE).
            level = 'warn' if self.awaiting_calibration else 'stale'
            message = stale
        elif self.camera_error:
            level, message = 'warn', self.camera_error
        elif self.teach is not None:
            level = 'ok' if self.teach.state != 'failed' else 'warn'
            message = f'teaching into {self.teach.folder}: {self.teach.fields()["teach_keys"]} keys' \
                if self.teach.state == 'teaching' else f'teach {self.teach.state}: {self.teach.folder}'
            result = None
        elif self.route is not None and self.route.state in ('idle', 'paused', 'searching'):
            # Nothing is tracked against a key now: say why (a search tracks every key, with no result).
            level = 'warn' if self.route.state == 'searching' else 'ok'
            message = {'idle': 'route stopped: call route/start', 'paused': 'route paused: call route/start',
                       'searching': 'route: no key of the route tracked yet'}[self.route.state]
            result = None
        elif result is None or result.state == 'no_goal':
            level = 'warn'
            message = 'no goal image' + (f' ({self.goal_error})' if self.goal_error else '')
        elif result.state == 'tracking':
            level, message = 'ok', 'tracking'
            if self.route is not None:
                passed, total = self.route.progress
                message = f'tracking route key {self.route.follower.key} ({passed} of {total} passed)'
        else:
            level, message = 'warn', f'lost: {result.gate}: {result.reason}'
        none = result is None
        idle = 'teaching' if self.teach is not None else (
            'no_goal' if self.route is None else f'route_{self.route.state}')
        kv = {
            'state': idle if none else result.state,
            'gate': '' if none else (result.gate or ''),
            'reason': '' if none else result.reason,
            'path': 'none' if none else result.path,
            'anchored': str(not none and result.anchored).lower(),
            'inliers': 0 if none else result.n_inliers,
            'correspondences': 0 if none else result.n_points,
            'inlier_ratio': f'{0.0 if none else result.inlier_ratio:.4f}',
            'rms_px': f'{math.nan if none else result.rms:.4f}',
            'condition': f'{math.nan if none else result.condition:.4g}',
            'planar_residual': f'{math.nan if none else result.planar_residual:.5f}',
        }
        if processing_ms is not None:
            kv['processing_ms'] = f'{processing_ms:.3f}'
            for step in ('track', 'anchor', 'detect'):
                kv[f'{step}_ms'] = f'{0.0 if none else result.timings[step]:.3f}'
        kv.update({'frames': self.frames, 'frames_tracking': self.frames_tracking, 'skipped': self.skipped,
                   'dropped': sum(self.dropped.values())})
        kv.update({f'dropped_{k}': v for k, v in self.dropped.items()})
        n_kp, n_c = self.tracker.n_goal_features
        kv.update({
            'goal': self.goal_origin if self.tracker.has_goal else 'none',
            'goal_keypoints': n_kp,
            'goal_corners': n_c,
            'goal_error': self.goal_error,
            'goal_saved': self.goal_saved,
            'intrinsics': self._intrinsics_source(),
            'lens': 'pinhole' if self.camera is None else self.camera.lens.describe(),
            'camera_error': self.camera_error,
        })
        if self.route is not None:
            kv.update(self.route.fields())
        if self.teach is not None:
            kv.update(self.teach.fields())
        return Status(level, message, {k: str(v) for k, v in kv.items()})


def _stamp_s(header) -> float:
    """The image's stamp in seconds (the route's lost timeout runs on the images' clock)."""
    stamp = getattr(header, 'stamp', None)
    if stamp is None:
        return 0.0
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def _rebuilt(t: Tracker, config) -> Tracker:
    """A tracker like t (goal, region features, lens, level) with another TrackerConfig."""
    new = Tracker(None, t.K, config, t.lens, t.level)
    if t.has_goal:
        new.set_goal(t.goal_image, t.goal_region)
    return new


def _calibration_key(msg, rectified: bool) -> tuple | None:
    """What Lens.from_camera_info reads of a CameraInfo, as a comparable value (None: unreadable)."""
    try:
        return (int(msg.width), int(msg.height), str(msg.distortion_model), rectified,
                *(tuple(float(v) for v in values) for values in (msg.d, msg.k, msg.p)))
    except (TypeError, ValueError, AttributeError):
        return None


def _level(settings: TrackerSettings) -> np.ndarray | None:
    """The level rotation of the settings' camera_mount, or None for a level mount."""
    mount = settings.camera_mount
    if mount.roll == 0.0 and mount.pitch == 0.0:
        return None
    return mount.level_rotation()
