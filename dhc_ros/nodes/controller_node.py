"""controller_node: Euclidean homography in, saturated body twist out (direct homography control).

Subscribes `homography` (std_msgs/Float64MultiArray, 3x3 row-major, see msgs/homography.py) and
`estop` (std_msgs/Bool, reliable, transient-local: a latched e-stop is honoured); publishes
`cmd_vel` (geometry_msgs/Twist, or TwistStamped with use_stamped_cmd_vel), `goal_reached`
(std_msgs/Bool) and `controller/status` (diagnostic_msgs/DiagnosticArray, 1 Hz); serves
`enable` (std_srvs/SetBool).
With n_source estimate it also publishes `plane_normal` (geometry_msgs/Vector3Stamped, the
estimated unit normal in the goal camera's level optical frame, with every valid homography once
a fit exists) and, with use_odom, subscribes `odom` (nav_msgs/Odometry) to estimate d.
A homography tagged with a route key (tracker_node with goal_source route; docs/route.md) drives
the law with that key's n and d instead of the parameters', and only the route's last key can
set goal_reached: the controller needs no route file, the plane travels with each H.

A managed (lifecycle) node: configure validates the parameters and creates every publisher
(cmd_vel, goal_reached, goal_pose_estimate, plane_marker and plane_normal as lifecycle
publishers; controller/status and /diagnostics keep reporting while inactive), subscription,
service and timer; activate starts servoing as at start-up (disabled unless start_enabled);
deactivate ramps the command to zero within max_decel, holds zero for min(zero_hold, 1 s) and
falls silent before it returns; cleanup and shutdown destroy what configure created. With
`autostart` (default) the constructor configures and activates, so the node runs as a plain one.

The behaviour is behavior.supervisor.CommandSupervisor's (input checks, law, acceleration limits,
watchdog, enable, e-stop, zero hold then silence, the deactivation's ramp); this shell turns
messages, the timer, the service and the transitions into its calls and publishes what it returns.
"""

from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from std_msgs.msg import Bool, Float64MultiArray
from std_srvs.srv import SetBool
from visualization_msgs.msg import Marker

from dhc_ros.behavior.supervisor import CommandSupervisor, Update
from dhc_ros.core.control import Command
from dhc_ros.core.goal_estimate import estimate_goal
from dhc_ros.msgs.homography_msg import msg_to_homography, msg_to_route_tag
from dhc_ros.msgs.odometry import odometry_pose
from dhc_ros.msgs.stamps import set_stamp
from dhc_ros.msgs.visual import goal_pose_msg, plane_marker_msg
from dhc_ros.nodes.diagnostics import DiagnosticsPublisher
from dhc_ros.nodes.qos import LATCHED
from dhc_ros.nodes.ros_params import CreatedInterfaces, NodeParameters, autostart, run_node
from dhc_ros.params.controller_params import TABLE, ControllerSettings

__all__ = ['ControllerNode', 'main']

_LEVELS = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN}
_SUCCESS, _FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE

# s: the longest sleep of the deactivation between two looks at the e-stop subscriptions.
_ESTOP_POLL = 0.005


class ControllerNode(LifecycleNode):
    """The direct homography controller (Eq. 10) as a ROS 2 managed node.

    Attributes:
        supervisor: the CommandSupervisor (from configure; None while unconfigured).
        counts, drop_reasons: the supervisor's (those of the last configure after a cleanup).
        configure_error: why the last configure was refused (None if it was not).
    """

    NODE_NAME = TABLE.node

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        # Declared now (`ros2 param` works in every state), read and validated by configure.
        self._params = NodeParameters(self, TABLE, ControllerSettings.from_parameters,
                                      on_change=self._on_settings, build_now=False)
        self._settings: ControllerSettings | None = None
        self._sup = self.supervisor = None
        self.counts: dict = {}
        self.drop_reasons: dict = {}
        self.configure_error: Exception | None = None
        self._estop_latch = (False, False)  # the e-stop outlives a cleanup
        self._interfaces = CreatedInterfaces(self)
        autostart(self)

    # -- lifecycle --------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Validate the parameters, build the supervisor, create every interface (inactive)."""
        try:
            s = self._params.configure()
        except ValueError as exc:
            self.configure_error = exc
            self.get_logger().error(f'configure refused: {exc}')
            return _FAILURE
        self.configure_error = None
        self._settings = s
        for warning in s.start_warnings():
            self.get_logger().warning(warning)
        # Nothing valid yet: the supervisor starts timed out, so the wheels stay at zero; inactive
        # until activate (the e-stop latch of a configure before a cleanup is kept).
        self._sup = self.supervisor = CommandSupervisor(s, active=False)
        self._sup.restore_estop_latch(self._estop_latch)
        self.counts = self._sup.counts
        self.drop_reasons = self._sup.drop_reasons
        with self._interfaces:
            self._create_interfaces(s)
        law = s.law
        self.get_logger().info(
            f'ready: c1={law.c1} c2={law.c2} n={law.n} d={law.d} policy={law.policy} '
            f'alpha_mode={law.alpha_mode} limits=({law.limits.vx_max}, {law.limits.vy_max}, '
            f'{law.limits.wz_max}) max_accel={list(s.accel.accel)} max_decel={list(s.accel.decel)} '
            f'timeout={s.timeout}s zero_hold={s.zero_hold}s n_source={s.n_source} '
            f'convergence_law={s.convergence_law} '
            f'{"enabled" if s.start_enabled else "disabled until enable(true)"} '
            f'cmd_vel={"TwistStamped" if s.use_stamped_cmd_vel else "Twist"}')
        return _SUCCESS

    def _create_interfaces(self, s: ControllerSettings) -> None:
        self._cmd_pub = self.create_lifecycle_publisher(TwistStamped if s.use_stamped_cmd_vel else Twist,
                                                        'cmd_vel', 10)
        self._goal_pub = self.create_lifecycle_publisher(Bool, 'goal_reached', 10)
        # Plain publishers: the status says 'inactive' while the node is.
        self._status_pub = self.create_publisher(DiagnosticArray, 'controller/status', 10)
        self._goal_pose_pub = self.create_lifecycle_publisher(PoseStamped, 'goal_pose_estimate', 10)
        self._marker_pub = self.create_lifecycle_publisher(Marker, 'plane_marker', 10)
        self._diagnostics = DiagnosticsPublisher(self)
        self._diagnostics_level = None
        self.create_subscription(Float64MultiArray, 'homography', self._on_homography, 10)
        # Two e-stop subscriptions, both reliable: a transient-local one (LATCHED) receives the
        # last sample of a latched publisher that was there first, but DDS does not match it
        # with a volatile publisher (`ros2 topic pub` by default); the volatile one matches
        # every publisher. A latched publisher's messages then come twice: on_estop is
        # idempotent, and a late duplicate of a false cannot restart servoing (only enable can).
        self._estop_subs = (self.create_subscription(Bool, 'estop', self._on_estop, LATCHED),
                            self.create_subscription(Bool, 'estop', self._on_estop, 10))
        self.create_service(SetBool, 'enable', self._on_enable)
        self._normal_pub = self.create_lifecycle_publisher(Vector3Stamped, 'plane_normal', 10)
        if s.use_odom:
            self.create_subscription(Odometry, 'odom', self._on_odom, 10)
        self._timer = self.create_timer(1.0 / s.rate, self._on_timer)
        self._status_timer = self.create_timer(1.0, self._on_status_timer)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Servo as at start-up: timed out until a valid H, disabled unless start_enabled."""
        self._sup.activate()
        ret = super().on_activate(state)  # the lifecycle publishers publish from now on
        self.get_logger().info('active: ' + ('servoing on valid homographies' if self._sup.enabled else
                                             'disabled until enable(true)' + (
                                                 ' (after the e-stop)' if self._sup.estop_latch[1] else '')))
        self._diagnose_level_change()
        return ret

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Ramp to zero within max_decel, zero for min(zero_hold, 1 s), then silence; then inactive."""
        self._ramp_down()
        ret = super().on_deactivate(state)
        self._diagnose_level_change()
        return ret

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Destroy what configure created; the parameters are read again at the next configure."""
        self._release()
        self.get_logger().info('cleaned up: unconfigured')
        return _SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """From active the base is stopped first, as by deactivate; then as cleanup."""
        if state.label == 'active':
            self._ramp_down()
            super().on_deactivate(state)
        self._release()
        self.get_logger().info('shut down (finalized)')
        return _SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition raised: release everything and go back to unconfigured."""
        self.get_logger().error(f'lifecycle error in a transition from {state.label}: releasing everything')
        self._release()
        return _SUCCESS

    def _release(self) -> None:
        if self._sup is not None:
            self._estop_latch = self._sup.estop_latch
        self._interfaces.destroy()
        self._params.cleanup()
        self._settings = None
        self._sup = self.supervisor = None

    def _ramp_down(self) -> None:
        """Publish the supervisor's ramp-down at rate, synchronously, in the transition callback.

        The lifecycle publisher would drop anything published after deactivate, so the ramp
        happens before the transition returns. The executor is busy meanwhile (this runs in
        it): the e-stop subscriptions are read directly between the commands, so an e-stop
        still gives zero at once. Bounded by CommandSupervisor.ramp_down_bound().
        """
        sup = self._sup
        if sup is None or not sup.active:
            return
        period = 1.0 / self._settings.rate
        bound = sup.ramp_down_bound()
        start = time.monotonic()
        ramp = sup.ramp_down(self._now())
        n, t_ns = 0, None
        while True:
            if n:  # the wait before the next command is computed: an e-stop in it counts
                self._wait_polling_estop(start + n * period, t_ns, period)
            step = next(ramp, None)
            if step is None:
                break
            t_ns, cmd = step
            self._publish(cmd, t_ns)
            n += 1
        took = time.monotonic() - start
        self.get_logger().info(f'deactivated: {n} commands to zero and zero_hold (at most {bound:.3g} s) '
                               f'in {took:.3g} s; cmd_vel silent until activated')

    def _wait_polling_estop(self, deadline: float, t_prev_ns: int, period: float) -> None:
        """Sleep until `deadline` (monotonic), taking e-stop messages as they come."""
        t_wall0 = deadline - period
        while True:
            for sub in self._estop_subs:
                while True:
                    with sub.handle:
                        taken = sub.handle.take_message(sub.msg_type, sub.raw)
                    if taken is None:
                        break
                    # The e-stop's time on the command grid: after the last command, before the next.
                    late = min(max(time.monotonic() - t_wall0, 0.0), 0.999 * period)
                    self._estop(bool(taken[0].data), t_prev_ns + round(late * 1e9))
            left = deadline - time.monotonic()
            if left <= 0:
                return
            time.sleep(min(left, _ESTOP_POLL))

    def _on_settings(self, _old: ControllerSettings, new: ControllerSettings) -> None:
        self._settings = new
        self._sup.configure(new)
        self._timer.timer_period_ns = int(1e9 / new.rate)

    # -- data path ----------------------------------------------------------------------
    def _warn_drop(self, reason: str) -> None:
        self.get_logger().warn(f'dropped homography: {reason}', throttle_duration_sec=2.0)

    def _now(self) -> int:
        return self.get_clock().now().nanoseconds

    def _on_homography(self, msg: Float64MultiArray) -> None:
        now = self._now()
        try:
            h = msg_to_homography(msg)
            tag = msg_to_route_tag(msg)
        except ValueError as exc:
            update = self._sup.on_invalid(str(exc))
        else:
            update = self._sup.on_homography(h, now, route=tag)
            if update.dropped is None:
                self._show_goal(h, now)
        self._apply(update, now)

    def _on_odom(self, msg: Odometry) -> None:
        try:
            pose = odometry_pose(msg)
        except ValueError as exc:
            self.get_logger().warn(f'ignored odometry: {exc}', throttle_duration_sec=2.0)
            return
        self._sup.on_odometry(pose, self._now())

    def _on_timer(self) -> None:
        now = self._now()
        self._apply(self._sup.on_tick(now), now)

    def _on_estop(self, msg: Bool) -> None:
        self._estop(bool(msg.data), self._now())

    def _estop(self, active: bool, now: int) -> None:
        # One severity per call site: rclpy refuses to change it between calls.
        if active and not self._sup.estop:
            self.get_logger().error('e-stop: zero velocity, servoing off')
        elif not active and self._sup.estop:
            self.get_logger().warn('e-stop cleared: servoing stays off until enable(true)')
        self._apply(self._sup.on_estop(active, now), now)

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        response.success, response.message = self._sup.set_enabled(bool(request.data))
        if response.success:
            self.get_logger().info(f'enable({bool(request.data)}): {response.message}')
        else:
            self.get_logger().warn(f'enable({bool(request.data)}) refused: {response.message}')
        return response

    def _apply(self, update: Update, t_ns: int) -> None:
        """Publish what the supervisor returned for the event at t_ns, and log what changed."""
        log = self.get_logger()
        if update.dropped is not None:
            self._warn_drop(update.dropped)
        if update.resumed:
            log.info('valid homographies: control running')
        if update.timed_out:
            log.warn(f'no valid homography for {self._settings.timeout} s: ramping to zero velocity')
        if update.silenced:
            log.info(f'zero held for {self._settings.zero_hold} s: cmd_vel silent until servoing resumes')
        if update.command is not None:
            self._publish(update.command, t_ns)
        self._diagnose_level_change()
        if update.goal_reached is not None:
            self._goal_pub.publish(Bool(data=update.goal_reached))
        est = update.estimate
        if est is not None and est.n is not None:
            msg = Vector3Stamped()
            set_stamp(msg.header.stamp, t_ns)
            msg.header.frame_id = self._settings.plane_normal_frame_id
            msg.vector.x, msg.vector.y, msg.vector.z = est.n
            self._normal_pub.publish(msg)

    def _show_goal(self, h, t_ns: int) -> None:
        """goal_pose_estimate and plane_marker for RViz: only with a known d and a subscriber."""
        if not (self._goal_pose_pub.get_subscription_count() or self._marker_pub.get_subscription_count()):
            return  # the decomposition costs more than the law: not for nobody
        if not self._sup.scale_known():
            return
        law = self._sup.law_config()
        est = estimate_goal(h, law.n, law.d, self._settings.camera_mount)
        if est is None:
            return
        frame = self._settings.cmd_frame_id
        self._goal_pose_pub.publish(goal_pose_msg(est, frame, t_ns))
        self._marker_pub.publish(plane_marker_msg(est, frame, t_ns))

    def _publish(self, cmd: Command, t_ns: int) -> None:
        twist = Twist()
        twist.linear.x, twist.linear.y, twist.angular.z = cmd.vx, cmd.vy, cmd.wz
        if self._settings.use_stamped_cmd_vel:
            out = TwistStamped()
            # The event's time, which the acceleration limits were applied for (as `dhc bag
            # process` stamps it).
            set_stamp(out.header.stamp, t_ns)
            out.header.frame_id = self._settings.cmd_frame_id
            out.twist = twist
            self._cmd_pub.publish(out)
        else:
            self._cmd_pub.publish(twist)

    def _on_status_timer(self) -> None:
        st = DiagnosticStatus(name='controller_node', hardware_id=self._settings.cmd_frame_id)
        sup = self._sup
        level, state, st.message = sup.status()
        st.level = _LEVELS[level]
        fields = {'state': state, 'cmd_vel': sup.output, 'enabled': str(sup.enabled),
                  'estop': str(sup.estop), 'convergence_law': sup.convergence_law, **sup.counts}
        fields.update({'h_error': f'{sup.last_error:.6g}', 'solution': sup.last_cmd.solution,
                       'saturated': str(sup.last_cmd.saturated)})
        fields.update({f'dropped[{k}]': v for k, v in sup.drop_reasons.items()})
        fields.update(estimate_fields(sup))
        if sup.route is not None:
            fields.update({'route_key': sup.route.key, 'route_final': str(sup.route.final).lower()})
        st.values = [KeyValue(key=k, value=str(v)) for k, v in fields.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(arr)
        self._diagnostics.update(st.level, st.message, st.hardware_id, fields, arr.header.stamp)

    def _diagnose_level_change(self) -> None:
        # /diagnostics at once when the level changes (the timer sends it every second anyway).
        level = _LEVELS[self._sup.status()[0]]
        if level != self._diagnostics_level:
            self._diagnostics_level = level
            self._on_status_timer()


def estimate_fields(sup: CommandSupervisor) -> dict:
    """Status fields of the normal estimate (empty with n_source parameter)."""
    if sup.estimator is None:
        return {'n_source': 'parameter'}
    est = sup.estimator.estimate
    law = sup.law_config()
    return {
        'n_source': 'estimate',
        'n_estimate': '' if est.n is None else ' '.join(f'{v:.6g}' for v in est.n),
        'n_std_deg': f'{est.n_std_deg:.4g}',
        'd_estimate': '' if est.d is None else f'{est.d:.6g}',
        'd_rel_std': f'{est.d_rel_std:.4g}',
        'trustworthy': str(est.trustworthy),
        'd_trustworthy': str(est.d_trustworthy),
        'estimate_frames': est.frames,
        'estimate_frozen': str(est.frozen),
        'estimate_reason': est.reason,
        'n_used': ' '.join(f'{v:.6g}' for v in law.n),
        'd_used': f'{law.d:.6g}',
    }


def main(args=None) -> int:
    """Run controller_node (``ros2 run dhc_ros controller_node``)."""
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    sys.exit(main())
