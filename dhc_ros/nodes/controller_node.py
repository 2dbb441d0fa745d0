"""controller_node: Euclidean homography in, saturated body twist out (direct homography control).

Subscribes `homography` (std_msgs/Float64MultiArray, 3x3 row-major, see conversions.py) and
publishes `cmd_vel` (geometry_msgs/Twist, or TwistStamped with use_stamped_cmd_vel),
`goal_reached` (std_msgs/Bool) and `controller/status` (diagnostic_msgs/DiagnosticArray, 1 Hz).

Safety: a homography that is malformed, non-finite, singular, ill-conditioned or inconsistent
with planar motion is dropped and counted; no NaN or Inf is ever published; when no valid
homography has arrived for `timeout` seconds the node publishes zero velocity at `rate` Hz
until valid input returns.
"""

from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_msgs.msg import Bool, Float64MultiArray

from dhc_ros.conversions import msg_to_homography
from dhc_ros.core.control import ALPHA_MODES, POLICIES, Command, ControllerConfig
from dhc_ros.core.supervisor import CommandSupervisor, NodeSettings
from dhc_ros.nodes.params import declare, proposed_values, run_node, values

__all__ = ['ControllerNode', 'NodeSettings', 'main']


class ControllerNode(Node):
    """The direct homography controller (Eq. 10) as a ROS 2 node."""

    NODE_NAME = 'controller_node'

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        self._declare_parameters()
        self._settings = NodeSettings.from_parameters(values(self, self._param_names))
        self._stamped = self.get_parameter('use_stamped_cmd_vel').value
        self._frame_id = self.get_parameter('cmd_frame_id').value
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)

        # Nothing valid yet: the supervisor starts timed out, so the wheels stay at zero.
        self._sup = CommandSupervisor(self._settings)
        self.counts = self._sup.counts
        self.drop_reasons = self._sup.drop_reasons

        self._cmd_pub = self.create_publisher(TwistStamped if self._stamped else Twist, 'cmd_vel', 10)
        self._goal_pub = self.create_publisher(Bool, 'goal_reached', 10)
        self._status_pub = self.create_publisher(DiagnosticArray, 'controller/status', 10)
        self.create_subscription(Float64MultiArray, 'homography', self._on_homography, 10)
        self._timer = self.create_timer(1.0 / self._settings.rate, self._on_timer)
        self._status_timer = self.create_timer(1.0, self._on_status_timer)
        law = self._settings.law
        self.get_logger().info(
            f'ready: c1={law.c1} c2={law.c2} n={law.n} d={law.d} policy={law.policy} '
            f'alpha_mode={law.alpha_mode} limits=({law.limits.vx_max}, {law.limits.vy_max}, '
            f'{law.limits.wz_max}) timeout={self._settings.timeout}s '
            f'cmd_vel={"TwistStamped" if self._stamped else "Twist"}')

    # -- parameters ---------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        d = ControllerConfig()
        specs = [
            ('c1', d.c1, 'translation gain (1/s); must be < 0 (Theorem 1, corrected Eq. 8)', -100.0, 0.0),
            ('c2', d.c2, 'rotation gain (1/s); must be < 0 (Theorem 1, Eq. 15)', -100.0, 0.0),
            ('n', list(d.n), 'plane normal (n1, n2, n3) in the goal camera optical frame, toward '
                             'the plane; n3 > 0', None, None),
            ('d', d.d, 'distance goal camera -> plane (m); 1.0 if unknown (up to scale)', 0.0, 1e6),
            ('alpha_mode', d.alpha_mode, 'alpha_s in Eq. (10): zero (paper) or estimated from H and n',
             None, None),
            ('policy', d.policy, 'solution of Eq. (10): auto, fused, I, II, III, IV', None, None),
            ('vx_max', d.limits.vx_max, 'saturation of forward speed (m/s)', 0.0, 100.0),
            ('vy_max', d.limits.vy_max, 'saturation of lateral speed (m/s)', 0.0, 100.0),
            ('wz_max', d.limits.wz_max, 'saturation of yaw rate (rad/s)', 0.0, 100.0),
            ('keep_direction', d.keep_direction, 'saturate vx, vy together (keep direction)', None, None),
            ('min_denominator', d.min_denominator, 'smallest usable Eq. (10) denominator, in |n|', 0.0, 1.0),
            ('goal_tolerance', 0.005, 'goal reached when ||H - I||_F stays below this', 0.0, 10.0),
            ('goal_consecutive', 5, 'for this many consecutive valid homographies', 1, 10000),
            ('stop_at_goal', True, 'publish zero while the goal counts as reached', None, None),
            ('timeout', 0.5, 'zero velocity after this long without a valid homography (s)', 0.0, 60.0),
            ('rate', 20.0, 'watchdog rate (Hz): zero commands are repeated at this rate', 0.0, 1000.0),
            ('max_condition', 1e4, 'drop homographies with a larger condition number', 1.0, 1e12),
            ('max_planar_residual', 0.2, "drop H whose middle row is farther than this from [0, 1, 0]",
             0.0, 10.0),
        ]
        self._param_names = [s[0] for s in specs]
        choices = {'alpha_mode': ALPHA_MODES, 'policy': POLICIES}
        for name, default, text, low, high in specs:
            declare(self, name, default, text, low=low, high=high, choices=choices.get(name))
        declare(self, 'use_stamped_cmd_vel', False, 'publish TwistStamped instead of Twist', read_only=True)
        declare(self, 'cmd_frame_id', 'base_link', 'frame_id of TwistStamped commands', read_only=True)

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Validate the whole configuration with the new values before accepting them."""
        candidate = proposed_values(self, self._param_names, params)
        try:
            NodeSettings.from_parameters(candidate)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, params) -> None:
        self._settings = NodeSettings.from_parameters(values(self, self._param_names))
        self._sup.configure(self._settings)
        self._timer.timer_period_ns = int(1e9 / self._settings.rate)
        self.get_logger().info('parameters updated: ' + ', '.join(f'{p.name}={p.value}' for p in params))

    # -- data path ----------------------------------------------------------------------
    def _warn_drop(self, reason: str) -> None:
        self.get_logger().warn(f'dropped homography: {reason}', throttle_duration_sec=2.0)

    def _on_homography(self, msg: Float64MultiArray) -> None:
        try:
            h = msg_to_homography(msg)
        except ValueError as exc:
            update = self._sup.on_invalid(str(exc))
        else:
            update = self._sup.on_homography(h, self.get_clock().now().nanoseconds)
        if update.command is None:
            self._warn_drop(update.dropped)
            return
        if update.resumed:
            self.get_logger().info('valid homographies: control running')
        self._publish(update.command)
        self._goal_pub.publish(Bool(data=update.goal_reached))

    def _on_timer(self) -> None:
        out = self._sup.on_tick(self.get_clock().now().nanoseconds)
        if out is None:
            return
        cmd, newly = out
        if newly:
            self.get_logger().warn(f'no valid homography for {self._settings.timeout} s: '
                                   'publishing zero velocity')
        self._publish(cmd)
        self._goal_pub.publish(Bool(data=False))

    def _publish(self, cmd: Command) -> None:
        twist = Twist()
        twist.linear.x, twist.linear.y, twist.angular.z = cmd.vx, cmd.vy, cmd.wz
        if self._stamped:
            out = TwistStamped()
            out.header.stamp = self.get_clock().now().to_msg()
            out.header.frame_id = self._frame_id
            out.twist = twist
            self._cmd_pub.publish(out)
        else:
            self._cmd_pub.publish(twist)

    def _on_status_timer(self) -> None:
        st = DiagnosticStatus(name='controller_node', hardware_id='dhc_ros')
        sup = self._sup
        if sup.timed_out:
            st.level, st.message = DiagnosticStatus.WARN, 'waiting for valid homography'
        elif sup.goal.reached:
            st.level, st.message = DiagnosticStatus.OK, 'goal reached'
        else:
            st.level, st.message = DiagnosticStatus.OK, 'controlling'
        fields = dict(sup.counts)
        fields.update({'h_error': f'{sup.last_error:.6g}', 'solution': sup.last_cmd.solution,
                       'saturated': str(sup.last_cmd.saturated)})
        fields.update({f'dropped[{k}]': v for k, v in sup.drop_reasons.items()})
        st.values = [KeyValue(key=k, value=str(v)) for k, v in fields.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(arr)


def main(args=None) -> int:
    """Run controller_node (``ros2 run dhc_ros controller_node``)."""
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    sys.exit(main())
