"""tracker_node: camera images in, the Euclidean homography to the goal image out.

Subscribes `camera/image_raw` (sensor_msgs/Image, sensor-data QoS), `camera/camera_info`
(sensor-data QoS) and `camera/goal_image` (transient-local, like /tf_static). Publishes
`homography` (std_msgs/Float64MultiArray, H goal -> current, 3x3 row-major, reliable depth 10;
only for frames that pass every quality gate), `tracker/status` (diagnostic_msgs/
DiagnosticArray stamped with the source image's stamp: state, failed gate, inliers, RMS,
timings, dropped-image counters) and `tracker/debug_image` (goal and current image side by
side with the matches, reliable depth 1; computed only while someone subscribes). Service
`capture_goal` (std_srvs/Trigger): the next camera frame becomes the goal image.

The goal image comes from `goal_source`: 'topic' (camera/goal_image, the simulator publishes
it), 'file' (`goal_image_file`, read at start: the node exits naming the file if it is
missing, unreadable or has too few features) or 'capture' (only the service). The service
works with every source. Intrinsics come from camera/camera_info (K; the images are taken as
undistorted) and, until one arrives, from the `intrinsics` parameter.

The estimation is dhc_ros.core.tracking; this node only turns messages into arrays and back.
A malformed image (unsupported encoding, step or data length that does not match, zero size,
size different from the CameraInfo or the goal) is dropped, counted and warned about
(throttled); no image can stop the node.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.task import Future
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Float64MultiArray, Header
from std_srvs.srv import Trigger

from dhc_ros.conversions import ImageError, homography_to_msg, image_to_msg, msg_to_gray
from dhc_ros.core.debug_draw import draw_debug
from dhc_ros.core.homography import intrinsics_matrix
from dhc_ros.core.robust_fit import FIT_METHODS, FitParams
from dhc_ros.core.scenario import CAMERAS
from dhc_ros.core.tracking import (
    DETECTORS,
    MATCHERS,
    Tracker,
    TrackerParams,
    TrackResult,
    set_opencv_threads,
)
from dhc_ros.nodes.params import declare, proposed_values, run_node, values
from dhc_ros.qos import LATCHED

__all__ = ['DROP_KINDS', 'GOAL_SOURCES', 'TrackerNode', 'TrackerSettings', 'main']

GOAL_SOURCES = ('topic', 'file', 'capture')
# Why an image was dropped: the decoding checks of conversions.msg_to_gray, a size that does
# not match the CameraInfo or the goal image, and a failure inside the tracker.
DROP_KINDS = ImageError.KINDS + ('size', 'processing')
_LEVEL = {'tracking': DiagnosticStatus.OK, 'lost': DiagnosticStatus.WARN, 'no_goal': DiagnosticStatus.WARN}

# ROS parameter name -> TrackerParams field (the fit's fields carry a fit_ prefix).
_TRACKER_FIELDS = [
    'detector', 'n_features', 'goal_features', 'matcher', 'ratio', 'min_goal_features', 'goal_corners',
    'lk_window', 'lk_levels', 'lk_max_iters', 'lk_epsilon', 'fb_max_error', 'track_fb_check',
    'min_tracks', 'max_tracks', 'anchor_corners', 'anchor_interval', 'anchor_rms_px', 'min_contrast',
    'min_match_inliers', 'min_inliers', 'min_inlier_ratio', 'max_rms_px', 'max_condition',
    'max_planar_residual',
]
_FIT_FIELDS = ['method', 'reproj_threshold', 'max_iters', 'confidence', 'refine', 'seed']


@dataclass(frozen=True)
class TrackerSettings:
    """Everything the node reads from its parameters, validated as a whole."""

    tracker: TrackerParams
    goal_source: str
    goal_image_file: str
    intrinsics: tuple[float, float, float, float]
    capture_timeout: float
    warn_period: float
    debug_max_lines: int
    opencv_threads: int

    @classmethod
    def from_parameters(cls, p: dict) -> TrackerSettings:
        """Build from a name -> value mapping; ValueError names the offending parameter."""
        if p['goal_source'] not in GOAL_SOURCES:
            raise ValueError(f'goal_source must be one of {GOAL_SOURCES}, got {p["goal_source"]!r}')
        if p['goal_source'] == 'file' and not p['goal_image_file']:
            raise ValueError('goal_source is file but goal_image_file is empty')
        intr = tuple(float(v) for v in p['intrinsics'])
        if len(intr) != 4 or not all(math.isfinite(v) for v in intr) or intr[0] <= 0 or intr[1] <= 0:
            raise ValueError(f'intrinsics must be [fx, fy, cx, cy] with fx, fy > 0, '
                             f'got {list(p["intrinsics"])}')
        for name in ('capture_timeout', 'warn_period'):
            if not (math.isfinite(p[name]) and p[name] > 0):
                raise ValueError(f'{name} must be finite and > 0, got {p[name]}')
        if p['debug_max_lines'] < 0:
            raise ValueError(f'debug_max_lines must be >= 0, got {p["debug_max_lines"]}')
        if p['opencv_threads'] < 0:
            raise ValueError(f'opencv_threads must be >= 0, got {p["opencv_threads"]}')
        fit = FitParams(**{f: p['fit_' + f] for f in _FIT_FIELDS})
        tracker = TrackerParams(fit=fit, **{f: p[f] for f in _TRACKER_FIELDS})
        return cls(tracker, p['goal_source'], p['goal_image_file'], intr, p['capture_timeout'],
                   p['warn_period'], int(p['debug_max_lines']), int(p['opencv_threads']))


@dataclass(frozen=True)
class _CameraInfo:
    K: np.ndarray  # noqa: N815 (the usual symbol)
    width: int
    height: int


def _camera_info(msg: CameraInfo) -> _CameraInfo:
    """Intrinsics and size from a CameraInfo; ValueError if K is not a pinhole matrix."""
    k = np.asarray(msg.k, dtype=float)
    if k.size != 9:
        raise ValueError(f'K has {k.size} values, not 9')
    k = k.reshape(3, 3)
    if not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0 or not np.allclose(k[2], [0, 0, 1]):
        raise ValueError(f'K is not a pinhole matrix with fx, fy > 0: {k.reshape(-1).tolist()}')
    return _CameraInfo(k, int(msg.width), int(msg.height))


class TrackerNode(Node):
    """The feature tracker (images -> Euclidean homography) as a ROS 2 node."""

    NODE_NAME = 'tracker_node'

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        self._declare_parameters()
        self._settings = TrackerSettings.from_parameters(values(self, self._param_names))
        s = self._settings
        set_opencv_threads(s.opencv_threads)
        self._info: _CameraInfo | None = None
        self.tracker = Tracker(None, intrinsics_matrix(*s.intrinsics), s.tracker)
        self._goal_origin = 'none'
        self._goal_error = ''
        if s.goal_source == 'file':
            try:
                self._load_goal_file(s.goal_image_file)
            except ValueError:
                self.destroy_node()  # main() never gets the node to destroy
                raise
        self.dropped = dict.fromkeys(DROP_KINDS, 0)
        self.frames = 0
        self.frames_tracking = 0
        self._last_image_time = None  # monotonic time of the last image, processed or not
        self._last_status_time = None  # of the last image that was processed
        self._last_drop = ''
        self._pending_captures: list[Future] = []
        self._result: TrackResult | None = None

        self._h_pub = self.create_publisher(Float64MultiArray, 'homography', 10)
        self._status_pub = self.create_publisher(DiagnosticArray, 'tracker/status', 10)
        # Reliable, depth 1: matches both best-effort and reliable subscribers (image viewers
        # ask for reliable by default; a best-effort publisher would not serve them).
        self._debug_pub = self.create_publisher(Image, 'tracker/debug_image', 1)
        self.create_subscription(Image, 'camera/image_raw', self._on_image, qos_profile_sensor_data)
        self.create_subscription(CameraInfo, 'camera/camera_info', self._on_camera_info,
                                 qos_profile_sensor_data)
        self.create_subscription(Image, 'camera/goal_image', self._on_goal_image, LATCHED)
        # The capture waits (awaits) for the next image: in the default, mutually exclusive
        # group it would keep the image callback from ever running.
        self.create_service(Trigger, 'capture_goal', self._on_capture_goal,
                            callback_group=ReentrantCallbackGroup())
        self._timer = self.create_timer(1.0, self._on_timer)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        t = s.tracker
        self.get_logger().info(
            f'ready: goal from {s.goal_source} ({self._goal_origin}), {t.detector} x{t.n_features}, '
            f'{t.matcher} matching, fit {t.fit.method}, gates: inliers >= {t.min_inliers}, ratio >= '
            f'{t.min_inlier_ratio}, rms <= {t.max_rms_px} px, condition <= {t.max_condition}, '
            f'planar residual <= {t.max_planar_residual}')

    # -- parameters ---------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        t, f = TrackerParams(), FitParams()
        cam = CAMERAS['tum_freiburg1']
        big = 1e9
        # name, default, description, low, high, read_only, choices
        specs = [
            ('goal_source', 'topic', 'where the goal image comes from (capture_goal works with all)',
             None, None, True, GOAL_SOURCES),
            ('goal_image_file', '', 'goal image file (any format OpenCV reads) for goal_source file',
             None, None, True, None),
            ('intrinsics', [cam.fx, cam.fy, cam.cx, cam.cy],
             'fx, fy, cx, cy (px), used until a camera_info arrives', None, None, False, None),
            ('capture_timeout', 2.0, 'capture_goal fails if no camera image comes within this (s)',
             1e-3, 3600.0, False, None),
            ('warn_period', 5.0, 'throttle period of the warnings about dropped images (s)',
             1e-3, 3600.0, False, None),
            ('debug_max_lines', 80, 'most correspondence lines drawn in tracker/debug_image',
             0, 100000, False, None),
            ('opencv_threads', 1, 'OpenCV worker threads (0: OpenCV default, all cores)',
             0, 256, False, None),
            ('detector', t.detector, 'keypoint detector', None, None, False, DETECTORS),
            ('n_features', t.n_features, 'most keypoints per camera image', 10, 100000, False, None),
            ('goal_features', t.goal_features, 'most keypoints of the goal image', 10, 100000, False, None),
            ('matcher', t.matcher, 'ratio test or mutual nearest neighbours', None, None, False, MATCHERS),
            ('ratio', t.ratio, 'ratio test threshold', 0.0, 1.0, False, None),
            ('min_goal_features', t.min_goal_features,
             'a goal image with fewer keypoints or corners is refused', 4, 100000, False, None),
            ('goal_corners', t.goal_corners, 'most sub-pixel corners taken from the goal image',
             4, 100000, False, None),
            ('lk_window', t.lk_window, 'Lucas-Kanade window side (px, odd)', 5, 101, False, None),
            ('lk_levels', t.lk_levels, 'Lucas-Kanade pyramid levels above the image', 0, 8, False, None),
            ('lk_max_iters', t.lk_max_iters, 'Lucas-Kanade iterations per level', 1, 1000, False, None),
            ('lk_epsilon', t.lk_epsilon, 'Lucas-Kanade stop criterion (px)', 1e-6, 10.0, False, None),
            ('fb_max_error', t.fb_max_error,
             'forward-backward check when anchoring on the goal (px, 0: off)', 0.0, 100.0, False, None),
            ('track_fb_check', t.track_fb_check, 'forward-backward check of the frame-to-frame flow too',
             None, None, False, None),
            ('min_tracks', t.min_tracks, 'fewest tracks worth a tracking step or an anchoring',
             4, 100000, False, None),
            ('max_tracks', t.max_tracks, 'most tracks carried frame to frame (bounds the tracking cost)',
             4, 100000, False, None),
            ('anchor_corners', t.anchor_corners, 'most goal corners sought when anchoring',
             4, 100000, False, None),
            ('anchor_interval', t.anchor_interval,
             're-anchor the tracks on the goal every this many tracked frames (0: only when needed)',
             0, 100000, False, None),
            ('anchor_rms_px', t.anchor_rms_px, 're-anchor when a tracked fit has a larger RMS (px)',
             1e-6, 100.0, False, None),
            ('fit_method', f.method, 'robust homography fit', None, None, False, tuple(FIT_METHODS)),
            ('fit_reproj_threshold', f.reproj_threshold, 'inlier threshold of the robust fit (px)',
             1e-6, 100.0, False, None),
            ('fit_max_iters', f.max_iters, 'bound on the robust fit iterations', 1, 1000000, False, None),
            ('fit_confidence', f.confidence, 'confidence of the robust fit', 1e-6, 1.0 - 1e-9, False, None),
            ('fit_refine', f.refine, 'refine the fit on its inliers (Levenberg-Marquardt)',
             None, None, False, None),
            ('fit_seed', f.seed, 'RNG seed set before every fit (determinism)', 0, 2**31 - 1, False, None),
            ('min_contrast', t.min_contrast, 'gate: smallest grey-level spread (std) of the image',
             0.0, 255.0, False, None),
            ('min_match_inliers', t.min_match_inliers,
             'gate: fewest inliers of the coarse keypoint fit (detection)', 4, 100000, False, None),
            ('min_inliers', t.min_inliers, 'gate: fewest inliers', 4, 100000, False, None),
            ('min_inlier_ratio', t.min_inlier_ratio, 'gate: smallest inlier ratio', 0.0, 1.0, False, None),
            ('max_rms_px', t.max_rms_px, 'gate: largest inlier reprojection RMS (px)',
             1e-6, 100.0, False, None),
            ('max_condition', t.max_condition, 'gate: largest condition number of H', 1.0, big, False, None),
            ('max_planar_residual', t.max_planar_residual,
             "gate: largest distance of H's middle row from [0, 1, 0]", 1e-9, 100.0, False, None),
        ]
        self._param_names = [sp[0] for sp in specs]
        for name, default, text, low, high, ro, choices in specs:
            declare(self, name, default, text, low=low, high=high, read_only=ro, choices=choices)

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Validate the whole configuration, and the goal against it, before accepting."""
        candidate = proposed_values(self, self._param_names, params)
        try:
            new = TrackerSettings.from_parameters(candidate)
            if new.tracker != self._settings.tracker and self.tracker.has_goal:
                # The goal must still be accepted, e.g. after min_goal_features grew.
                Tracker(self.tracker.goal_image, self.tracker.K, new.tracker)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, params) -> None:
        old = self._settings
        self._settings = s = TrackerSettings.from_parameters(values(self, self._param_names))
        set_opencv_threads(s.opencv_threads)
        if s.tracker != old.tracker:
            goal = self.tracker.goal_image
            self.tracker = Tracker(goal, self.tracker.K, s.tracker)
        if self._info is None:
            self.tracker.set_intrinsics(intrinsics_matrix(*s.intrinsics))
        self.get_logger().info('parameters updated: ' + ', '.join(f'{p.name}={p.value}' for p in params))

    # -- the goal -----------------------------------------------------------------------
    def _load_goal_file(self, path: str) -> None:
        """Read the goal image file; ValueError naming the file if it cannot be the goal."""
        if not os.path.isfile(path):
            raise ValueError(f'goal image file {path!r} does not exist')
        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise ValueError(f'goal image file {path!r} cannot be read as an image')
        try:
            n_kp, n_c = self.tracker.set_goal(img)
        except ValueError as exc:
            raise ValueError(f'goal image file {path!r} is refused: {exc}') from exc
        self._goal_origin = f'file {path}'
        self.get_logger().info(f'goal image from {path}: {img.shape[1]}x{img.shape[0]}, '
                               f'{n_kp} keypoints, {n_c} corners')

    def _set_goal(self, gray: np.ndarray, origin: str) -> str | None:
        """Make gray the goal; the reason if refused (the previous goal stays)."""
        info = self._info
        if info is not None and info.width and gray.shape != (info.height, info.width):
            return (f'goal image is {gray.shape[1]}x{gray.shape[0]} but camera_info says '
                    f'{info.width}x{info.height}')
        try:
            n_kp, n_c = self.tracker.set_goal(gray)
        except ValueError as exc:
            return str(exc)
        self._goal_origin, self._goal_error = origin, ''
        self.get_logger().info(f'new goal image from {origin}: {n_kp} keypoints, {n_c} corners')
        return None

    def _on_goal_image(self, msg: Image) -> None:
        if self._settings.goal_source != 'topic':
            return
        try:
            reason = self._set_goal(msg_to_gray(msg), 'camera/goal_image')
        except ImageError as exc:
            reason = str(exc)
        if reason:
            self._goal_error = f'goal image from camera/goal_image refused: {reason}'
            self.get_logger().warn(self._goal_error)

    async def _on_capture_goal(self, request, response):
        """Trigger: the next camera image becomes the goal (fails with the reason if refused)."""
        fut = Future()
        self._pending_captures.append(fut)
        timeout = self._settings.capture_timeout

        def expire():
            if not fut.done():
                fut.set_result((False, f'no camera image arrived within {timeout} s'))

        timer = self.create_timer(timeout, expire)
        try:
            ok, message = await fut
        finally:
            self.destroy_timer(timer)
            if fut in self._pending_captures:
                self._pending_captures.remove(fut)
        response.success, response.message = ok, message
        # rclpy keys its log contexts by call site: one call, one severity.
        if ok:
            self.get_logger().info(f'capture_goal: {message}')
        else:
            self.get_logger().warn(f'capture_goal: {message}')
        return response

    def _capture(self, gray: np.ndarray) -> None:
        reason = self._set_goal(gray, 'capture_goal')
        if reason:
            self._goal_error = f'captured goal image refused: {reason}'
        n_kp, n_c = self.tracker.n_goal_features
        result = (False, reason) if reason else (
            True, f'goal captured: {gray.shape[1]}x{gray.shape[0]}, {n_kp} keypoints, {n_c} corners')
        for fut in self._pending_captures:
            if not fut.done():
                fut.set_result(result)
        self._pending_captures.clear()

    # -- camera -------------------------------------------------------------------------
    def _on_camera_info(self, msg: CameraInfo) -> None:
        try:
            info = _camera_info(msg)
        except ValueError as exc:
            self.get_logger().warn(f'ignored camera_info: {exc}',
                                   throttle_duration_sec=self._settings.warn_period)
            return
        if self._info is None or not np.array_equal(info.K, self._info.K):
            self.tracker.set_intrinsics(info.K)
            self.get_logger().info(f'intrinsics from camera_info: fx={info.K[0, 0]} fy={info.K[1, 1]} '
                                   f'cx={info.K[0, 2]} cy={info.K[1, 2]}, {info.width}x{info.height}')
        self._info = info

    def _drop(self, kind: str, reason: str) -> None:
        self.dropped[kind] += 1
        self._last_drop = f'{kind}: {reason}'
        self.get_logger().warn(f'dropped an image ({kind}): {reason}; dropped so far: '
                               f'{sum(self.dropped.values())}',
                               throttle_duration_sec=self._settings.warn_period)

    def _on_image(self, msg: Image) -> None:
        t0 = time.perf_counter()
        self._last_image_time = time.monotonic()
        try:
            gray = msg_to_gray(msg)
        except ImageError as exc:
            self._drop(exc.kind, str(exc))
            return
        info = self._info
        if info is not None and info.width and gray.shape != (info.height, info.width):
            self._drop('size', f'image is {gray.shape[1]}x{gray.shape[0]} but camera_info says '
                               f'{info.width}x{info.height}')
            return
        if self._pending_captures:
            self._capture(gray)
        goal = self.tracker.goal_image
        if goal is not None and gray.shape != goal.shape:
            self._drop('size', f'image is {gray.shape[1]}x{gray.shape[0]} but the goal image is '
                               f'{goal.shape[1]}x{goal.shape[0]}')
            return
        try:
            result = self.tracker.process(gray)
        except Exception as exc:  # noqa: BLE001 (no image may stop the node)
            self._drop('processing', f'{type(exc).__name__}: {exc}')
            return
        self.frames += 1
        if result.H is not None:
            self.frames_tracking += 1
            self._h_pub.publish(homography_to_msg(result.H))
        self._result = result
        elapsed = (time.perf_counter() - t0) * 1e3
        self._publish_status(msg.header, result, elapsed)
        self._last_status_time = time.monotonic()
        if self._debug_pub.get_subscription_count() > 0:
            canvas = draw_debug(goal, gray, result, self._settings.debug_max_lines)
            self._debug_pub.publish(image_to_msg(canvas, 'bgr8', msg.header.stamp, msg.header.frame_id))

    # -- status -------------------------------------------------------------------------
    def _publish_status(self, header, result: TrackResult | None, processing_ms: float,
                        stale: str = '') -> None:
        st = DiagnosticStatus(name='tracker_node', hardware_id=header.frame_id or 'camera')
        if stale:
            st.level, st.message = DiagnosticStatus.STALE, stale
        elif result is None or result.state == 'no_goal':
            st.level = DiagnosticStatus.WARN
            st.message = 'no goal image' + (f' ({self._goal_error})' if self._goal_error else '')
        else:
            st.level = _LEVEL[result.state]
            st.message = ('tracking' if result.state == 'tracking'
                          else f'lost: {result.gate}: {result.reason}')
        kv = {
            'state': 'no_goal' if result is None else result.state,
            'gate': '' if result is None else (result.gate or ''),
            'reason': '' if result is None else result.reason,
            'path': 'none' if result is None else result.path,
            'anchored': str(result is not None and result.anchored).lower(),
            'inliers': 0 if result is None else result.n_inliers,
            'correspondences': 0 if result is None else result.n_points,
            'inlier_ratio': f'{0.0 if result is None else result.inlier_ratio:.4f}',
            'rms_px': f'{math.nan if result is None else result.rms:.4f}',
            'condition': f'{math.nan if result is None else result.condition:.4g}',
            'planar_residual': f'{math.nan if result is None else result.planar_residual:.5f}',
            'processing_ms': f'{processing_ms:.3f}',
        }
        for step in ('track', 'anchor', 'detect'):
            kv[f'{step}_ms'] = f'{0.0 if result is None else result.timings[step]:.3f}'
        kv.update({
            'frames': self.frames,
            'frames_tracking': self.frames_tracking,
            'dropped': sum(self.dropped.values()),
        })
        kv.update({f'dropped_{k}': v for k, v in self.dropped.items()})
        n_kp, n_c = self.tracker.n_goal_features
        kv.update({
            'goal': self._goal_origin if self.tracker.has_goal else 'none',
            'goal_keypoints': n_kp,
            'goal_corners': n_c,
            'goal_error': self._goal_error,
            'intrinsics': 'camera_info' if self._info is not None else 'parameters',
        })
        st.values = [KeyValue(key=k, value=str(v)) for k, v in kv.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = header.stamp
        arr.header.frame_id = header.frame_id
        self._status_pub.publish(arr)

    def _on_timer(self) -> None:
        """Say so in the status when no image was processed for a second (none came, or all dropped)."""
        now = time.monotonic()
        last = self._last_status_time
        if last is not None and now - last < 1.0:
            return
        if self._last_image_time is not None and now - self._last_image_time < 1.0:
            what = f'every camera image dropped, last: {self._last_drop}'
        elif self._last_image_time is None:
            what = 'no camera image yet'
        else:
            what = f'no camera image for {now - self._last_image_time:.1f} s'
        result = self._result if self.tracker.has_goal else None
        self._publish_status(Header(stamp=self.get_clock().now().to_msg()), result, 0.0, stale=what)


def main(args=None) -> int:
    """Run tracker_node (``ros2 run dhc_ros tracker_node``)."""
    return run_node(TrackerNode, args)


if __name__ == '__main__':
    sys.exit(main())
