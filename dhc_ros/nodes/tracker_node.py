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
works with every source. The lens comes from camera/camera_info (K and D: plumb_bob,
rational_polynomial or equidistant, the feature points are undistorted; with `rectified`, P's
left 3x3 and no distortion) and, until one arrives, from the `intrinsics` parameter. A
camera_info the tracker cannot use (an unknown distortion model, say) is named in the status
and every image is dropped until a usable one comes. With `camera_mount`'s roll and pitch the
published H is the level camera's (docs/camera-mount.md).

The estimation is dhc_ros.core.tracking; this node only turns messages into arrays and back.
The node's behaviour is core.tracker_pipeline.TrackerPipeline (which `dhc bag process` drives
too); this shell turns messages into calls and results into messages. A malformed image
(unsupported encoding, step or data length that does not match, zero size, size different from
the CameraInfo or the goal) is dropped, counted and warned about (throttled); no image can stop
the node.
"""

from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.task import Future
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Float64MultiArray, Header
from std_srvs.srv import Trigger

from dhc_ros.conversions import homography_to_msg, image_to_msg
from dhc_ros.core.debug_draw import draw_debug
from dhc_ros.core.tracker_pipeline import TrackerPipeline
from dhc_ros.core.tracking import set_opencv_threads
from dhc_ros.nodes.ros_params import NodeParameters, run_node
from dhc_ros.params.tracker_node import TABLE, TrackerSettings
from dhc_ros.qos import LATCHED

__all__ = ['TrackerNode', 'main']

_LEVEL = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN, 'stale': DiagnosticStatus.STALE}


class TrackerNode(Node):
    """The feature tracker (images -> Euclidean homography) as a ROS 2 node."""

    NODE_NAME = TABLE.node

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        self._params = NodeParameters(self, TABLE, TrackerSettings.from_parameters,
                                      on_change=self._on_settings, check=lambda new: self.pipeline.check(new))
        s = self._params.settings
        set_opencv_threads(s.opencv_threads)
        self.pipeline = TrackerPipeline(s)
        if s.goal_source == 'file':
            try:
                self.pipeline.load_goal_file(s.goal_image_file)
            except ValueError:
                self.destroy_node()  # main() never gets the node to destroy
                raise
            self._log_goal()
        self._last_image_time = None  # monotonic time of the last image, processed or not
        self._last_status_time = None  # of the last image that was processed
        self._pending_captures: list[Future] = []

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
        t = s.tracker
        self.get_logger().info(
            f'ready: goal from {s.goal_source} ({self.pipeline.goal_origin}), {t.detector} x{t.n_features}, '
            f'{t.matcher} matching, fit {t.fit.method}, gates: inliers >= {t.min_inliers}, ratio >= '
            f'{t.min_inlier_ratio}, rms <= {t.max_rms_px} px, condition <= {t.max_condition}, '
            f'planar residual <= {t.max_planar_residual}')

    @property
    def dropped(self) -> dict[str, int]:
        """Dropped images by kind (core.tracker_pipeline.DROP_KINDS)."""
        return self.pipeline.dropped

    def _on_settings(self, _old: TrackerSettings, new: TrackerSettings) -> None:
        set_opencv_threads(new.opencv_threads)
        self.pipeline.configure(new)

    def _log_goal(self) -> None:
        n_kp, n_c = self.pipeline.tracker.n_goal_features
        self.get_logger().info(f'new goal image from {self.pipeline.goal_origin}: {n_kp} keypoints, '
                               f'{n_c} corners')

    # -- the goal -----------------------------------------------------------------------
    def _on_goal_image(self, msg: Image) -> None:
        if self.pipeline.settings.goal_source != 'topic':
            return
        if self.pipeline.on_goal_image(msg):
            self.get_logger().warn(self.pipeline.goal_error)
        else:
            self._log_goal()

    async def _on_capture_goal(self, request, response):
        """Trigger: the next camera image becomes the goal (fails with the reason if refused)."""
        fut = Future()
        self._pending_captures.append(fut)
        timeout = self.pipeline.settings.capture_timeout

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

    # -- camera -------------------------------------------------------------------------
    def _on_camera_info(self, msg: CameraInfo) -> None:
        try:
            changed = self.pipeline.on_camera_info(msg)
        except ValueError as exc:
            self.get_logger().warn(f'refused camera_info (images are dropped until a usable one '
                                   f'comes): {exc}',
                                   throttle_duration_sec=self.pipeline.settings.warn_period)
            return
        if changed:
            k, cam = self.pipeline.camera.K, self.pipeline.camera
            self.get_logger().info(f'intrinsics from camera_info: fx={k[0, 0]} fy={k[1, 1]} '
                                   f'cx={k[0, 2]} cy={k[1, 2]}, {cam.width}x{cam.height}, '
                                   f'lens {cam.lens.describe()}')

    def _on_image(self, msg: Image) -> None:
        t0 = time.perf_counter()
        self._last_image_time = time.monotonic()
        out = self.pipeline.on_image(msg, capture=bool(self._pending_captures))
        if out.capture is not None:
            if out.capture[0]:
                self._log_goal()
            for fut in self._pending_captures:
                if not fut.done():
                    fut.set_result(out.capture)
            self._pending_captures.clear()
        if out.dropped is not None:
            self.get_logger().warn(f'dropped an image ({out.dropped[0]}): {out.dropped[1]}; dropped so far: '
                                   f'{sum(self.pipeline.dropped.values())}',
                                   throttle_duration_sec=self.pipeline.settings.warn_period)
            return
        if out.H is not None:
            self._h_pub.publish(homography_to_msg(out.H))
        elapsed = (time.perf_counter() - t0) * 1e3
        self._publish_status(msg.header, out.result, elapsed)
        self._last_status_time = time.monotonic()
        if self._debug_pub.get_subscription_count() > 0:
            canvas = draw_debug(out.goal, out.gray, out.result, self.pipeline.settings.debug_max_lines)
            self._debug_pub.publish(image_to_msg(canvas, 'bgr8', msg.header.stamp, msg.header.frame_id))

    # -- status -------------------------------------------------------------------------
    def _publish_status(self, header, result, processing_ms: float, stale: str = '') -> None:
        status = self.pipeline.status(result, processing_ms, stale)
        st = DiagnosticStatus(name=TABLE.node, hardware_id=header.frame_id or 'camera',
                              level=_LEVEL[status.level], message=status.message)
        st.values = [KeyValue(key=k, value=v) for k, v in status.fields.items()]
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
            what = f'every camera image dropped, last: {self.pipeline.last_drop}'
        elif self._last_image_time is None:
            what = 'no camera image yet'
        else:
            what = f'no camera image for {now - self._last_image_time:.1f} s'
        result = self.pipeline.last_result if self.pipeline.tracker.has_goal else None
        self._publish_status(Header(stamp=self.get_clock().now().to_msg()), result, 0.0, stale=what)


def main(args=None) -> int:
    """Run tracker_node (``ros2 run dhc_ros tracker_node``)."""
    return run_node(TrackerNode, args)


if __name__ == '__main__':
    sys.exit(main())
