"""tracker_node: camera images in, the Euclidean homography to the goal image out.

Subscribes `camera/image_raw` (sensor_msgs/Image; with image_transport compressed,
sensor_msgs/CompressedImage on the resolved name of camera/image_raw + '/compressed', as
image_transport names it; best effort, keep last 1), `camera/camera_info` (sensor-data QoS) and
`camera/goal_image` (sensor_msgs/Image, raw whatever image_transport says; transient-local,
like /tf_static). Publishes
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
left 3x3 and no distortion). Until one arrives of the image's size nothing is tracked (the
status says so, WARN) unless the `intrinsics` parameter is set, an explicit fallback warned of
at start. A camera_info the tracker cannot use (an unknown distortion model, say) is named in
the status and every image is dropped until a usable one comes. With `camera_mount`'s roll and pitch the
published H is the level camera's (docs/camera-mount.md).

The newest frame only: the image callback stores the message and returns; a worker thread
processes the stored message, so the executor keeps receiving while a frame is processed. An
image that arrives while another is still waiting replaces it and is counted in the status as
`skipped` (frames the node received but never processed). The subscription keeps one sample,
so a slow step never processes a backlog; samples that DDS itself overwrote in that queue, or
that a best-effort transport lost, never reach the node and are not counted.

A managed (lifecycle) node: configure validates the parameters, builds the pipeline (loading the
goal file), creates the publishers (`homography` and `tracker/debug_image` as lifecycle
publishers; `tracker/status` and /diagnostics keep reporting while inactive), subscriptions,
the `capture_goal` service, the heartbeat timer and the frame worker; activate starts
processing images; deactivate stops (the frame in progress finishes unpublished; a capture in
progress ends first) and the node publishes no homography while inactive; camera_info and goal
images are taken in every configured state. cleanup and shutdown destroy what configure
created. With `autostart` (default) the constructor configures and activates.

The node's behaviour is behavior.tracker_pipeline.TrackerPipeline (the estimation itself is
core.feature_tracker), which `dhc bag process` drives too; this shell turns messages into calls
and results into messages. A malformed image (unsupported encoding, step or data length that
does not match, zero size, size different from the CameraInfo or the goal) is dropped, counted
and warned about (throttled); no image can stop the node.
"""

from __future__ import annotations

import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import Float64MultiArray, Header
from std_srvs.srv import Trigger

from dhc_ros.behavior.tracker_pipeline import TrackerPipeline
from dhc_ros.core.debug_draw import draw_debug
from dhc_ros.core.tracker_config import set_opencv_threads
from dhc_ros.msgs.homography_msg import homography_to_msg
from dhc_ros.msgs.images import image_to_msg
from dhc_ros.msgs.odometry import odometry_pose
from dhc_ros.msgs.stamps import set_stamp, stamp_ns
from dhc_ros.nodes.diagnostics import DiagnosticsPublisher
from dhc_ros.nodes.qos import LATCHED
from dhc_ros.nodes.ros_params import CreatedInterfaces, NodeParameters, autostart, run_node
from dhc_ros.params.tracker_params import TABLE, TrackerSettings

__all__ = ['TrackerNode', 'main']

# Camera images: best effort like qos_profile_sensor_data (which a reliable publisher also
# serves), but keep last 1 instead of 5: the newest frame, never a backlog of older ones.
IMAGE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)

_LEVEL = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN, 'stale': DiagnosticStatus.STALE}


# s: how long a frame that comes before any calibration waits for its camera_info.
CALIBRATION_WAIT = 0.1
# s: the sleep between two looks at the image subscription while capture_goal waits for an image.
_CAPTURE_POLL = 0.005

_SUCCESS, _FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE
INACTIVE_CAPTURE = ('tracker_node is inactive (lifecycle): activate it first; capture_goal takes the next '
                    'camera image, and an inactive node processes none')


class TrackerNode(LifecycleNode):
    """The feature tracker (images -> Euclidean homography) as a ROS 2 managed node.

    Attributes:
        pipeline: the TrackerPipeline (from configure; None while unconfigured).
        active: the lifecycle state is active (images are processed).
        configure_error: why the last configure was refused (None if it was not).
    """

    NODE_NAME = TABLE.node

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        # The pipeline is used by the worker thread (frames) and by the executor's callbacks
        # (camera info, goal, parameters, capture, heartbeat): one at a time.
        self._lock = threading.RLock()
        self._frame_ready = threading.Condition()
        self._latest = None  # the newest image message not yet processed
        self._calibrated = threading.Condition()  # notified when a camera_info is taken
        self._stopping = False
        self._worker = None
        self._camera_warning = ''
        self.pipeline: TrackerPipeline | None = None
        self.active = False
        self.configure_error: Exception | None = None
        self._interfaces = CreatedInterfaces(self)

        def check(new):
            with self._lock:
                if self.pipeline is not None:
                    self.pipeline.check(new)

        # Declared now (`ros2 param` works in every state), read and validated by configure.
        self._params = NodeParameters(self, TABLE, TrackerSettings.from_parameters,
                                      on_change=self._on_settings, check=check, build_now=False)
        autostart(self)

    # -- lifecycle --------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Validate the parameters, build the pipeline, create the interfaces and the frame worker."""
        try:
            s = self._params.configure()
            pipeline = TrackerPipeline(s)
            if s.goal_source == 'file':
                pipeline.load_goal_file(s.goal_image_file)
            elif s.goal_source == 'route':
                pipeline.load_route(s.route_folder, s.follow, s.route_reverse, s.route_autostart)
            elif s.goal_source == 'teach':
                pipeline.start_teach(s.route_folder, s.teach)
        except (ValueError, OSError) as exc:
            self._params.cleanup()
            self.configure_error = exc
            self.get_logger().error(f'configure refused: {exc}')
            return _FAILURE
        self.configure_error = None
        set_opencv_threads(s.opencv_threads)
        with self._lock:
            self.pipeline = pipeline
        if s.intrinsics is not None:
            self.get_logger().warning(
                f'intrinsics parameter set {list(s.intrinsics)}: used until a camera_info arrives; '
                'a homography from intrinsics that are not the camera\'s drives the base wrong')
        if s.goal_source == 'file':
            self._log_goal()
        elif s.goal_source == 'teach':
            t = s.teach
            self.get_logger().info(
                f'teaching a route into {s.route_folder}: drive it, then call route/finish; keys at '
                f'||H - I|| >= {t["config"]["key_error"]:g}, every {t["config"]["key_distance"]:g} m or '
                f'{t["config"]["key_angle"]:g} rad at most; planes from {t["plane"]} (n {list(t["n"])}, '
                f'd {t["d"]:g} m); no homography is published')
        elif s.goal_source == 'route':
            route = pipeline.route
            begin = 'starts with the first image' if s.route_autostart else 'waits for route/start'
            self.get_logger().info(
                f'route {s.route_folder}: {len(route.route.keys)} keys, '
                f'{"reversed (homing)" if route.reverse else "forwards"}, switch at ||H - I|| < '
                f'{s.route_switch_tolerance:g} and d ||H - I|| < {s.route_switch_distance:g} m; {begin}')
        self._last_image_time = None  # monotonic time of the last image, processed or not
        self._last_status_time = None  # of the last image that was processed
        self._last_status = None  # (level, state, monotonic time) of the last tracker/status sent
        self._camera_warning = ''
        with self._interfaces:
            self._create_interfaces(s)
        self._latest, self._stopping = None, False
        self._worker = threading.Thread(target=self._work, name='tracker_frames', daemon=True)
        self._worker.start()
        t = s.tracker
        self.get_logger().info(
            f'ready: images on {self.image_topic} ({s.image_transport}'
            f'{f", processed at width {s.process_width}" if s.process_width else ""}), '
            f'goal from {s.goal_source} ({self.pipeline.goal_origin}), {t.detector} x{t.n_features}, '
            f'{t.matcher} matching, fit {t.fit.method}, gates: inliers >= {t.min_inliers}, ratio >= '
            f'{t.min_inlier_ratio}, rms <= {t.max_rms_px} px, condition <= {t.max_condition}, '
            f'planar residual <= {t.max_planar_residual}')
        return _SUCCESS

    def _create_interfaces(self, s: TrackerSettings) -> None:
        self._h_pub = self.create_lifecycle_publisher(Float64MultiArray, 'homography', 10)
        # Plain publishers: the status says 'inactive' while the node is.
        self._status_pub = self.create_publisher(DiagnosticArray, 'tracker/status', 10)
        self._diagnostics = DiagnosticsPublisher(self)
        # Reliable, depth 1: matches both best-effort and reliable subscribers (image viewers
        # ask for reliable by default; a best-effort publisher would not serve them).
        self._debug_pub = self.create_lifecycle_publisher(Image, 'tracker/debug_image', 1)
        # Before the image subscription: when a frame and its camera_info are both waiting, the
        # executor takes them in creation order, so the calibration is in place for the frame.
        self.create_subscription(CameraInfo, 'camera/camera_info', self._on_camera_info,
                                 qos_profile_sensor_data)
        if s.image_transport == 'compressed':
            # image_transport's naming: the compressed stream of base topic T is T/compressed,
            # after remapping (-r camera/image_raw:=/front/image_raw -> /front/image_raw/compressed).
            self.image_topic = self.resolve_topic_name('camera/image_raw') + '/compressed'
            self._image_sub = self.create_subscription(CompressedImage, self.image_topic, self._on_image,
                                                       IMAGE_QOS)
        else:
            self.image_topic = self.resolve_topic_name('camera/image_raw')
            # Raw: the serialized bytes, read in place by the pipeline (msgs/cdr.py); rclpy would
            # copy the pixels into a message first.
            self._image_sub = self.create_subscription(Image, 'camera/image_raw', self._on_image, IMAGE_QOS,
                                                       raw=True)
        self.create_subscription(Image, 'camera/goal_image', self._on_goal_image, LATCHED)
        self.create_service(Trigger, 'capture_goal', self._on_capture_goal)
        if s.goal_source in ('route', 'teach'):
            self._route_pub = self.create_publisher(DiagnosticArray, 'route/status', 10)
        if s.goal_source == 'route':
            for name in ('start', 'pause', 'stop'):
                self.create_service(Trigger, f'route/{name}', self._route_service(name))
        if s.goal_source == 'teach':
            self.create_subscription(Odometry, 'odom', self._on_odom, 10)
            self.create_service(Trigger, 'route/finish', self._on_finish_teach)
        self._timer = self.create_timer(1.0, self._on_timer)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Process camera images (and publish their homographies) from now on."""
        ret = super().on_activate(state)  # the lifecycle publishers first: a frame may follow at once
        with self._frame_ready:
            self.active = True
        self.get_logger().info(f'active: tracking images on {self.image_topic}')
        return ret

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop: no image is taken, the frame in progress finishes unpublished, captures fail."""
        self._stop_tracking()
        self.get_logger().info('inactive: no image processed, no homography published until activated')
        return _SUCCESS

    def _stop_tracking(self) -> None:
        with self._frame_ready:
            self.active = False
            self._latest = None
        with self._lock:  # the worker holds it for a whole frame: none is half done after this
            super().on_deactivate(None)  # the lifecycle publishers stop

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop the frame worker and destroy what configure created."""
        self._release()
        self.get_logger().info('cleaned up: unconfigured')
        return _SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """As deactivate (when active) then cleanup."""
        if state.label == 'active':
            self._stop_tracking()
        self._release()
        self.get_logger().info('shut down (finalized)')
        return _SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition raised: release everything and go back to unconfigured."""
        self.get_logger().error(f'lifecycle error in a transition from {state.label}: releasing everything')
        with self._frame_ready:
            self.active = False
        self._release()
        return _SUCCESS

    def _release(self) -> None:
        self._stop_worker()
        self._finish_pending_teach('cleaned up')
        self._interfaces.destroy()
        self._params.cleanup()
        with self._lock:
            self.pipeline = None

    def _stop_worker(self) -> None:
        """Stop the frame worker (after the frame it is processing)."""
        with self._frame_ready:
            self._stopping = True
            self._frame_ready.notify_all()
        with self._calibrated:
            self._calibrated.notify_all()
        if self._worker is not None and self._worker is not threading.current_thread():
            self._worker.join(timeout=10.0)
        self._worker = None

    @property
    def dropped(self) -> dict[str, int]:
        """Dropped images by kind (behavior.tracker_pipeline.DROP_KINDS); empty while unconfigured."""
        return self.pipeline.dropped if self.pipeline is not None else {}

    def destroy_node(self):
        """Stop the frame worker (after the frame it is processing), then destroy the node."""
        self._stop_worker()
        self._finish_pending_teach('stopped')
        return super().destroy_node()

    def _on_settings(self, _old: TrackerSettings, new: TrackerSettings) -> None:
        with self._lock:
            set_opencv_threads(new.opencv_threads)
            self.pipeline.configure(new)

    def _log_goal(self) -> None:
        n_kp, n_c = self.pipeline.tracker.n_goal_features
        # Throttled like every line a message can trigger: a goal topic may be republished often.
        self.get_logger().info(f'new goal image from {self.pipeline.goal_origin}: {n_kp} keypoints, '
                               f'{n_c} corners', throttle_duration_sec=self.pipeline.settings.warn_period)

    # -- the goal -----------------------------------------------------------------------
    def _on_goal_image(self, msg: Image) -> None:
        if self.pipeline.settings.goal_source != 'topic':
            return
        with self._lock:
            refused = self.pipeline.on_goal_image(msg)
        if refused:
            self.get_logger().warn(self.pipeline.goal_error,
                                   throttle_duration_sec=self.pipeline.settings.warn_period)
        else:
            self._log_goal()

    def _on_capture_goal(self, request, response):
        """Trigger: the next camera image becomes the goal (fails with the reason if refused).

        Synchronous: the executor (rclpy's EventsExecutor runs no coroutine callbacks) is busy
        with this call until it returns, so the next image is taken here, straight from the
        subscription, and processed with the capture as the worker would process it. Other
        callbacks (camera_info, parameters, lifecycle transitions) wait at most capture_timeout.
        """
        with self._lock:
            if not self.active:
                response.success, response.message = False, INACTIVE_CAPTURE
                self.get_logger().warn(f'capture_goal: {INACTIVE_CAPTURE}')
                return response
        timeout = self.pipeline.settings.capture_timeout
        with self._frame_ready:
            self._latest = None  # a frame that came before the request is not the next one
        ok, message = self._capture_next(time.monotonic() + timeout)
        if ok is None:
            why = f': the last was dropped ({message})' if message else ''
            ok, message = False, (f'no usable camera image within {timeout} s{why}' if message
                                  else f'no camera image arrived within {timeout} s')
        response.success, response.message = ok, message
        # rclpy keys its log contexts by call site: one call, one severity.
        if ok:
            self.get_logger().info(f'capture_goal: {message}')
        else:
            self.get_logger().warn(f'capture_goal: {message}')
        return response

    def _capture_next(self, deadline: float) -> tuple[bool | None, str]:
        """Images from the subscription until one is captured: (success, message); (None, why) at deadline."""
        sub, dropped = self._image_sub, ''
        while True:
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is not None:
                self._last_image_time = time.monotonic()
                with self._lock:
                    out = self._process(taken[0], capture=True)
                if out.capture is not None:
                    return out.capture
                dropped = f'{out.dropped[0]}: {out.dropped[1]}'
                continue
            if time.monotonic() >= deadline:
                return None, dropped
            time.sleep(_CAPTURE_POLL)

    # -- camera -------------------------------------------------------------------------
    def _on_camera_info(self, msg: CameraInfo) -> None:
        try:
            with self._lock:
                changed = self.pipeline.on_camera_info(msg)
                problem = self.pipeline.goal_camera_problem() or ''
        except ValueError as exc:
            self.get_logger().warn(f'refused camera_info (images are dropped until a usable one '
                                   f'comes): {exc}',
                                   throttle_duration_sec=self.pipeline.settings.warn_period)
            return
        with self._calibrated:
            self._calibrated.notify_all()
        if problem and problem != self._camera_warning:
            self.get_logger().warn(f'goal file {self.pipeline.settings.goal_image_file}: {problem}',
                                   throttle_duration_sec=self.pipeline.settings.warn_period)
        self._camera_warning = problem
        if changed:
            # On change, and throttled: a publisher that alternates sizes changes it every message.
            k, cam = self.pipeline.camera.K, self.pipeline.camera
            self.get_logger().info(f'intrinsics from camera_info: fx={k[0, 0]} fy={k[1, 1]} '
                                   f'cx={k[0, 2]} cy={k[1, 2]}, {cam.width}x{cam.height}, '
                                   f'lens {cam.lens.describe()}',
                                   throttle_duration_sec=self.pipeline.settings.warn_period)

    def _on_image(self, msg) -> None:
        """Keep the newest image for the worker; one still waiting is replaced and counted as skipped.

        Inactive, images are not taken (not counted either).
        """
        with self._frame_ready:
            if not self.active:
                return
            self._last_image_time = time.monotonic()
            if self._latest is not None:
                self.pipeline.skipped += 1
            self._latest = msg
            self._frame_ready.notify()

    def _work(self) -> None:
        """The worker thread: process the newest image whenever there is one, until destroy_node."""
        while True:
            with self._frame_ready:
                while self._latest is None and not self._stopping:
                    self._frame_ready.wait()
                if self._stopping:
                    return
                msg, self._latest = self._latest, None
            self._wait_for_calibration()
            try:
                with self._lock:
                    if not self.active:  # deactivated since the frame was taken: not processed
                        continue
                    self._process(msg)
            except Exception as exc:  # noqa: BLE001 (a failure to publish, e.g. at shutdown, is no crash)
                if self._stopping or not self.context.ok():
                    return
                self.get_logger().error(f'frame not processed: {type(exc).__name__}: {exc}',
                                        throttle_duration_sec=self.pipeline.settings.warn_period)

    def _wait_for_calibration(self) -> None:
        # A camera publishes a frame and its camera_info together, in either order, on two
        # topics: before the first calibration, a frame waits briefly for it rather than being
        # dropped (the pipeline drops it if none comes). Once calibrated, no wait at all.
        if not self.pipeline.has_intrinsics:
            with self._calibrated:
                self._calibrated.wait_for(lambda: self.pipeline.has_intrinsics or self._stopping,
                                          timeout=CALIBRATION_WAIT)

    def _process(self, msg, capture: bool = False):
        """One image through the pipeline, its homography, status and debug image out; the outcome."""
        t0 = time.perf_counter()
        out = self.pipeline.on_image(msg, capture=capture)
        if out.capture is not None and out.capture[0]:
            self._log_goal()
        if out.dropped is not None:
            self.get_logger().warn(f'dropped an image ({out.dropped[0]}): {out.dropped[1]}; dropped so far: '
                                   f'{sum(self.pipeline.dropped.values())}',
                                   throttle_duration_sec=self.pipeline.settings.warn_period)
            return out
        if out.H is not None:
            self._h_pub.publish(homography_to_msg(out.H, out.route_tag))
        if out.route is not None and out.route.events:
            self._route_events(out.route.events, ros_header(out.header))
        elapsed = (time.perf_counter() - t0) * 1e3
        header = ros_header(out.header)
        self._publish_status(header, out.result, elapsed)
        self._last_status_time = time.monotonic()
        # Nothing tracked (a teach, a stopped or paused route): no matches to draw.
        if out.result is not None and self._debug_pub.get_subscription_count() > 0:
            canvas = draw_debug(out.goal, out.gray, out.result, self.pipeline.settings.debug_max_lines)
            self._debug_pub.publish(image_to_msg(canvas, 'bgr8', header.stamp, header.frame_id))
        return out

    # -- the route ----------------------------------------------------------------------
    def _route_service(self, name: str):
        def call(request, response):
            with self._lock:
                if not self.active:
                    response.success, response.message = False, (
                        f'tracker_node is inactive (lifecycle): route/{name} needs it active')
                else:
                    response.success, response.message = getattr(self.pipeline.route, name)()
            return self._route_answer(name, response)
        return call

    def _route_answer(self, name: str, response):
        """A route service's answer: an event on route/status when it did something, else a warning."""
        if response.success:
            self._route_events((f'route/{name}: {response.message}',),
                               Header(stamp=self.get_clock().now().to_msg()))
        else:
            self.get_logger().warn(f'route/{name} refused: {response.message}')
        return response

    def _route_events(self, events, header) -> None:
        """Log what changed on the route and publish route/status at once."""
        for event in events:
            self.get_logger().info(f'route: {event}')
        self._publish_route_status(header, ' | '.join(events), event=True)

    def _publish_route_status(self, header, message: str = '', event: bool = False) -> None:
        """route/status: the state, key and progress; `event` the events it was published for ('': 1 Hz)."""
        route, teach = self.pipeline.route, self.pipeline.teach
        if teach is not None:
            fields = teach.fields()
            level = DiagnosticStatus.WARN if teach.state == 'failed' else DiagnosticStatus.OK
            message = message or f'teach {teach.state}: {fields["teach_keys"]} keys'
        else:
            state = route.state
            level = DiagnosticStatus.WARN if state in ('lost', 'searching') else DiagnosticStatus.OK
            passed, total = route.progress
            message = message or f'{state}: key {route.follower.key} ({passed} of {total} passed)'
            fields = route.fields()
        st = DiagnosticStatus(name=f'{TABLE.node}: route', hardware_id=header.frame_id or 'camera',
                              level=level, message=message)
        fields = {**fields, 'event': message if event else ''}
        st.values = [KeyValue(key=k, value=v) for k, v in fields.items()]
        arr = DiagnosticArray(status=[st])
        arr.header = header
        self._route_pub.publish(arr)

    def _on_odom(self, msg: Odometry) -> None:
        try:
            pose = odometry_pose(msg)
        except ValueError as exc:
            self.get_logger().warn(f'ignored odometry: {exc}', throttle_duration_sec=2.0)
            return
        with self._lock:
            self.pipeline.on_odometry(pose, stamp_ns(msg.header.stamp) * 1e-9)

    def _on_finish_teach(self, request, response):
        """Trigger: the last frame becomes a key and the route folder is written."""
        with self._lock:
            response.success, response.message = self.pipeline.finish_teach()
        return self._route_answer('finish', response)

    def _finish_pending_teach(self, why: str) -> None:
        """A teach with keys that nobody finished is written anyway (the drive is not lost)."""
        teach = None if self.pipeline is None else self.pipeline.teach
        if teach is None or teach.state != 'teaching' or teach.teacher is None:
            return
        with self._lock:
            ok, message = self.pipeline.finish_teach()
        log = self.get_logger()
        if ok:
            log.warn(f'{why} before route/finish: {message}')
        else:
            log.error(f'{why} before route/finish: {message}')

    # -- status -------------------------------------------------------------------------
    def _publish_status(self, header, result, processing_ms: float, stale: str = '') -> None:
        status = self.pipeline.status(result, processing_ms, stale)
        level, hardware_id = _LEVEL[status.level], header.frame_id or 'camera'
        if (self.pipeline.settings.status_every_frame or stale
                or self._status_due(level, status.fields['state'])):
            self._last_status = (level, status.fields['state'], time.monotonic())
            st = DiagnosticStatus(name=TABLE.node, hardware_id=hardware_id, level=level,
                                  message=status.message)
            st.values = [KeyValue(key=k, value=v) for k, v in status.fields.items()]
            arr = DiagnosticArray(status=[st])
            arr.header.stamp = header.stamp
            arr.header.frame_id = header.frame_id
            self._status_pub.publish(arr)
        self._diagnostics.update(level, status.message, hardware_id, status.fields, header.stamp)

    def _status_due(self, level: int, state: str) -> bool:
        """With status_every_frame false: a status is due on a new level or state, or after 1 s."""
        last = self._last_status
        return last is None or last[:2] != (level, state) or time.monotonic() - last[2] >= 1.0

    def _on_timer(self) -> None:
        """Say so in the status when no image was processed for 1 s (none came, all dropped, inactive).

        Repeating a route, route/status once a second too (and the lost timeout without frames).
        """
        if self.pipeline.route is not None or self.pipeline.teach is not None:
            header = Header(stamp=self.get_clock().now().to_msg())
            with self._lock:
                route = self.pipeline.route
                events = route.on_tick(stamp_ns(header.stamp) * 1e-9) if route is not None else ()
                if events:
                    self._route_events(events, header)
                else:
                    self._publish_route_status(header)
        now = time.monotonic()
        last = self._last_status_time
        if not self.active:
            what = 'inactive (lifecycle): no camera image is processed until the node is activated'
        elif last is not None and now - last < 1.0:
            return
        elif self._last_image_time is not None and now - self._last_image_time < 1.0:
            what = f'every camera image dropped, last: {self.pipeline.last_drop}'
        elif self._last_image_time is None:
            what = 'no camera image yet'
        else:
            what = f'no camera image for {now - self._last_image_time:.1f} s'
        with self._lock:
            result = self.pipeline.last_result if self.pipeline.tracker.has_goal else None
            self._publish_status(Header(stamp=self.get_clock().now().to_msg()), result, 0.0, stale=what)


def ros_header(header) -> Header:
    """A std_msgs/Header of an image's header: rclpy's as it is, a raw image's (msgs/cdr.py) copied."""
    if isinstance(header, Header):
        return header
    out = Header(frame_id=header.frame_id)
    set_stamp(out.stamp, stamp_ns(header.stamp))
    return out


def main(args=None) -> int:
    """Run tracker_node (``ros2 run dhc_ros tracker_node``)."""
    return run_node(TrackerNode, args)


if __name__ == '__main__':
    sys.exit(main())
