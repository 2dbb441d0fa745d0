"""tracker_node's behaviour without ROS: camera info, goal image, the per-frame step, the status.

tracker_node drives a TrackerPipeline from its callbacks; `dhc bag process` drives the same
object with a bag's messages in receive order, so a replay is the live node's run. Messages are
read through their fields only (dhc_ros.conversions), so rclpy's, rosbags' and bag/cdr.py's
messages all work.

A frame that cannot be used is dropped with a kind (DROP_KINDS) and a reason: the decoding
checks of conversions.msg_to_gray, a size that differs from the CameraInfo or the goal image,
a CameraInfo that was refused ('camera_info': an unknown distortion model, say: the lens
cannot be modelled, so nothing is published until a usable CameraInfo comes), and a failure
inside the tracker. Nothing about one image can stop the pipeline.

The lens (core/lens.py) comes from CameraInfo: K and D for raw images, or P's left 3x3 with
the `rectified` setting. The camera_mount setting's roll and pitch make the published H the
level camera's (core/camera_mount.py).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from dhc_ros.conversions import ImageError, msg_to_gray
from dhc_ros.core.homography import intrinsics_matrix
from dhc_ros.core.lens import Lens
from dhc_ros.core.tracking import Tracker, TrackResult

if TYPE_CHECKING:
    from dhc_ros.params.tracker_node import TrackerSettings

__all__ = ['DROP_KINDS', 'CameraIntrinsics', 'FrameOutcome', 'Status', 'TrackerPipeline']

DROP_KINDS = ImageError.KINDS + ('size', 'camera_info', 'processing')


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

    def size_problem(self, gray: np.ndarray, what: str) -> str | None:
        """Why an image (H, W) does not belong to this camera, or None."""
        if self.width and gray.shape != (self.height, self.width):
            return (f'{what} is {gray.shape[1]}x{gray.shape[0]} but camera_info says '
                    f'{self.width}x{self.height}')
        return None


@dataclass(frozen=True)
class FrameOutcome:
    """What the pipeline made of one camera image.

    Attributes:
        result: the tracker's result; None when the image was dropped.
        dropped: (kind, reason) when the image was dropped, else None.
        gray: the decoded image (None if it could not be decoded), for the debug view.
        goal: the goal image the frame was compared with (None without one).
        capture: (success, message) of a goal capture requested with this frame, else None.
    """

    result: TrackResult | None
    dropped: tuple[str, str] | None = None
    gray: np.ndarray | None = None
    goal: np.ndarray | None = None
    capture: tuple[bool, str] | None = None

    @property
    def H(self) -> np.ndarray | None:  # noqa: N802 (the paper's symbol)
        """The Euclidean homography to publish, or None."""
        return None if self.result is None else self.result.H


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
        dropped: drop kind -> count.
        frames, frames_tracking: images processed, and those that gave a homography.
        goal_origin, goal_error: where the goal came from; why the last goal was refused.
        last_result, last_drop: the last processed frame's result and the last drop ('kind: why').
    """

    def __init__(self, settings: TrackerSettings):
        self.settings = settings
        self.camera: CameraIntrinsics | None = None
        self.camera_error = ''
        self.tracker = Tracker(None, intrinsics_matrix(*settings.intrinsics), settings.tracker,
                               level=_level(settings))
        self.goal_origin = 'none'
        self.goal_error = ''
        self.dropped = dict.fromkeys(DROP_KINDS, 0)
        self.frames = 0
        self.frames_tracking = 0
        self.last_result: TrackResult | None = None
        self.last_drop = ''

    # -- settings ------------------------------------------------------------------------
    def check(self, settings: TrackerSettings) -> None:
        """ValueError if `settings` would refuse the current goal image (e.g. min_goal_features grew)."""
        if settings.tracker != self.settings.tracker and self.tracker.has_goal:
            Tracker(self.tracker.goal_image, self.tracker.K, settings.tracker)

    def configure(self, settings: TrackerSettings) -> None:
        """Take new settings; the goal is kept (check() them first), the tracks start again."""
        old, self.settings = self.settings, settings
        if settings.tracker != old.tracker:
            self.tracker = Tracker(self.tracker.goal_image, self.tracker.K, settings.tracker,
                                   self.tracker.lens, self.tracker.level)
        if self.camera is None:
            self.tracker.set_intrinsics(intrinsics_matrix(*settings.intrinsics))
        if settings.camera_mount != old.camera_mount:
            self.tracker.set_level_rotation(_level(settings))

    # -- camera ------------------------------------------------------------------------------
    def set_camera(self, camera: CameraIntrinsics) -> bool:
        """Use this lens from the next frame on; True if it changed (K or distortion)."""
        self.camera_error = ''
        changed = self.camera is None or camera.lens != self.camera.lens
        if changed:
            self.tracker.set_lens(camera.lens)
        self.camera = camera
        return changed

    def on_camera_info(self, msg) -> bool:
        """A sensor_msgs/CameraInfo; True if the lens changed.

        ValueError if it cannot be used (malformed K, unknown distortion model, ...): the
        lens stays, but images are dropped (kind 'camera_info') until a usable one comes, so
        nothing is published with a lens the tracker cannot model.
        """
        try:
            camera = CameraIntrinsics.from_msg(msg, self.settings.rectified)
        except ValueError as exc:
            self.camera_error = f'camera_info refused: {exc}'
            raise
        return self.set_camera(camera)

    # -- the goal ------------------------------------------------------------------------------
    def set_goal(self, gray: np.ndarray, origin: str) -> str | None:
        """Make gray the goal; the reason if refused (the previous goal stays)."""
        problem = None if self.camera is None else self.camera.size_problem(gray, 'goal image')
        if problem:
            return problem
        try:
            self.tracker.set_goal(gray)
        except ValueError as exc:
            return str(exc)
        self.goal_origin, self.goal_error = origin, ''
        return None

    def load_goal_file(self, path: str) -> None:
        """Read a goal image file; ValueError naming the file if it cannot be the goal."""
        if not os.path.isfile(path):
            raise ValueError(f'goal image file {path!r} does not exist')
        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise ValueError(f'goal image file {path!r} cannot be read as an image')
        reason = self.set_goal(img, f'file {path}')
        if reason:
            raise ValueError(f'goal image file {path!r} is refused: {reason}')

    def on_goal_image(self, msg) -> str | None:
        """A goal image message (used with goal_source topic); the reason if refused."""
        if self.settings.goal_source != 'topic':
            return None
        try:
            reason = self.set_goal(msg_to_gray(msg), 'camera/goal_image')
        except ImageError as exc:
            reason = str(exc)
        if reason:
            self.goal_error = f'goal image from camera/goal_image refused: {reason}'
        return reason

    # -- frames ----------------------------------------------------------------------------------
    def _drop(self, kind: str, reason: str, gray=None, capture=None) -> FrameOutcome:
        self.dropped[kind] += 1
        self.last_drop = f'{kind}: {reason}'
        return FrameOutcome(None, (kind, reason), gray, self.tracker.goal_image, capture)

    def on_image(self, msg, capture: bool = False) -> FrameOutcome:
        """One camera image message: decode, check its size, track.

        With capture=True the image first becomes the goal (if it can), and the outcome's
        `capture` says how that went.
        """
        try:
            gray = msg_to_gray(msg)
        except ImageError as exc:
            return self._drop(exc.kind, str(exc))
        if self.camera_error:
            return self._drop('camera_info', self.camera_error, gray)
        problem = None if self.camera is None else self.camera.size_problem(gray, 'image')
        if problem:
            return self._drop('size', problem, gray)
        captured = self._capture(gray) if capture else None
        goal = self.tracker.goal_image
        if goal is not None and gray.shape != goal.shape:
            return self._drop('size', f'image is {gray.shape[1]}x{gray.shape[0]} but the goal image is '
                                      f'{goal.shape[1]}x{goal.shape[0]}', gray, captured)
        try:
            result = self.tracker.process(gray)
        except Exception as exc:  # noqa: BLE001 (no image may stop the node)
            return self._drop('processing', f'{type(exc).__name__}: {exc}', gray, captured)
        self.frames += 1
        if result.H is not None:
            self.frames_tracking += 1
        self.last_result = result
        return FrameOutcome(result, None, gray, goal, captured)

    def _capture(self, gray: np.ndarray) -> tuple[bool, str]:
        reason = self.set_goal(gray, 'capture_goal')
        if reason:
            self.goal_error = f'captured goal image refused: {reason}'
            return False, reason
        n_kp, n_c = self.tracker.n_goal_features
        return True, f'goal captured: {gray.shape[1]}x{gray.shape[0]}, {n_kp} keypoints, {n_c} corners'

    # -- status ---------------------------------------------------------------------------------
    def status(self, result: TrackResult | None, processing_ms: float | None = None,
               stale: str = '') -> Status:
        """tracker/status for a frame's result (or None), or a stale notice.

        processing_ms None leaves out the wall-clock timing fields (a replay's outputs are then
        a function of its input alone).
        """
        if stale:
            level, message = 'stale', stale
        elif self.camera_error:
            level, message = 'warn', self.camera_error
        elif result is None or result.state == 'no_goal':
            level = 'warn'
            message = 'no goal image' + (f' ({self.goal_error})' if self.goal_error else '')
        elif result.state == 'tracking':
            level, message = 'ok', 'tracking'
        else:
            level, message = 'warn', f'lost: {result.gate}: {result.reason}'
        none = result is None
        kv = {
            'state': 'no_goal' if none else result.state,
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
        kv.update({'frames': self.frames, 'frames_tracking': self.frames_tracking,
                   'dropped': sum(self.dropped.values())})
        kv.update({f'dropped_{k}': v for k, v in self.dropped.items()})
        n_kp, n_c = self.tracker.n_goal_features
        kv.update({
            'goal': self.goal_origin if self.tracker.has_goal else 'none',
            'goal_keypoints': n_kp,
            'goal_corners': n_c,
            'goal_error': self.goal_error,
            'intrinsics': 'camera_info' if self.camera is not None else 'parameters',
            'lens': 'pinhole' if self.camera is None else self.camera.lens.describe(),
            'camera_error': self.camera_error,
        })
        return Status(level, message, {k: str(v) for k, v in kv.items()})


def _level(settings: TrackerSettings) -> np.ndarray | None:
    """The level rotation of the settings' camera_mount, or None for a level mount."""
    mount = settings.camera_mount
    if mount.roll == 0.0 and mount.pitch == 0.0:
        return None
    return mount.level_rotation()
