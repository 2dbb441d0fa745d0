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

import math
import sys
from dataclasses import dataclass

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import Bool, Float64MultiArray

from dhc_ros.conversions import msg_to_homography
from dhc_ros.core.control import (
    ALPHA_MODES,
    POLICIES,
    ZERO,
    Command,
    ControllerConfig,
    GoalDetector,
    check_homography,
    direct_command,
    homography_error,
)
from dhc_ros.core.vehicle import Limits
from dhc_ros.nodes.params import declare, values

_SQ = math.sqrt(0.5)


@dataclass(frozen=True)
class NodeSettings:
    """Everything the node reads from its parameters, validated as a whole."""

    law: ControllerConfig
    goal_tolerance: float
    goal_consecutive: int
    stop_at_goal: bool
    timeout: float
    rate: float
    max_condition: float
    max_planar_residual: float

    @classmethod
    def from_parameters(cls, p: dict) -> NodeSettings:
        """Build from a name -> value mapping; ValueError names the offending parameter."""
        n = tuple(float(v) for v in p['n'])
        if len(n) != 3:
            raise ValueError(f'n must have 3 elements (n1, n2, n3), got {len(n)}')
        for name in ('vx_max', 'vy_max', 'wz_max', 'timeout', 'rate', 'goal_tolerance',
                     'max_condition', 'max_planar_residual'):
            v = p[name]
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be finite and > 0, got {v}')
        if p['goal_consecutive'] < 1:
            raise ValueError(f'goal_consecutive must be >= 1, got {p["goal_consecutive"]}')
        law = ControllerConfig(
            c1=p['c1'], c2=p['c2'], n=n, d=p['d'], alpha_mode=p['alpha_mode'], policy=p['policy'],
            limits=Limits(p['vx_max'], p['vy_max'], p['wz_max']),
            keep_direction=p['keep_direction'], min_denominator=p['min_denominator'])
        return cls(law, p['goal_tolerance'], p['goal_consecutive'], p['stop_at_goal'], p['timeout'],
                   p['rate'], p['max_condition'], p['max_planar_residual'])


class ControllerNode(Node):
    """The direct homography controller (Eq. 10) as a ROS 2 node."""

    def __init__(self, **kwargs):
        super().__init__('controller_node', **kwargs)
        self._declare_parameters()
        self._settings = NodeSettings.from_parameters(values(self, self._param_names))
        self._stamped = self.get_parameter('use_stamped_cmd_vel').value
        self._frame_id = self.get_parameter('cmd_frame_id').value
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)

        self._goal = GoalDetector(self._settings.goal_tolerance, self._settings.goal_consecutive)
        self._last_valid = None  # rclpy Time of the last valid homography
        self._timed_out = True  # nothing valid yet: the wheels stay at zero
        self._last_cmd = ZERO
        self._last_error = math.nan
        self.counts = {'received': 0, 'accepted': 0, 'dropped': 0, 'timeouts': 0}
        self.drop_reasons: dict[str, int] = {}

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
        candidate = values(self, self._param_names)
        for p in params:
            if p.name in candidate:
                candidate[p.name] = p.value
        try:
            NodeSettings.from_parameters(candidate)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, params) -> None:
        self._settings = NodeSettings.from_parameters(values(self, self._param_names))
        self._goal = GoalDetector(self._settings.goal_tolerance, self._settings.goal_consecutive)
        self._timer.timer_period_ns = int(1e9 / self._settings.rate)
        self.get_logger().info('parameters updated: ' + ', '.join(f'{p.name}={p.value}' for p in params))

    # -- data path ----------------------------------------------------------------------
    def _drop(self, reason: str) -> None:
        self.counts['dropped'] += 1
        key = reason.split(' (')[0]
        self.drop_reasons[key] = self.drop_reasons.get(key, 0) + 1
        self.get_logger().warn(f'dropped homography: {reason}', throttle_duration_sec=2.0)

    def _on_homography(self, msg: Float64MultiArray) -> None:
        self.counts['received'] += 1
        try:
            h = msg_to_homography(msg)
        except ValueError as exc:
            self._drop(str(exc))
            return
        s = self._settings
        reason = check_homography(h, s.max_condition, s.max_planar_residual)
        if reason is not None:
            self._drop(reason)
            return
        self.counts['accepted'] += 1
        self._last_valid = self.get_clock().now()
        if self._timed_out:
            self._timed_out = False
            self.get_logger().info('valid homographies again: control resumed')
        self._last_error = homography_error(h)
        reached = self._goal.update(h)
        cmd = ZERO if (reached and s.stop_at_goal) else direct_command(h, s.law)
        self._publish(cmd)
        self._goal_pub.publish(Bool(data=reached))

    def _on_timer(self) -> None:
        now = self.get_clock().now()
        stale = (self._last_valid is None
                 or (now - self._last_valid).nanoseconds * 1e-9 > self._settings.timeout)
        if not stale:
            return
        if not self._timed_out:
            self._timed_out = True
            self.counts['timeouts'] += 1
            self._goal.reset()
            self.get_logger().warn(f'no valid homography for {self._settings.timeout} s: '
                                   'publishing zero velocity')
        self._publish(ZERO)
        self._goal_pub.publish(Bool(data=False))

    def _publish(self, cmd: Command) -> None:
        self._last_cmd = cmd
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
        if self._timed_out:
            st.level, st.message = DiagnosticStatus.WARN, 'waiting for valid homography'
        elif self._goal.reached:
            st.level, st.message = DiagnosticStatus.OK, 'goal reached'
        else:
            st.level, st.message = DiagnosticStatus.OK, 'controlling'
        fields = dict(self.counts)
        fields.update({'h_error': f'{self._last_error:.6g}', 'solution': self._last_cmd.solution,
                       'saturated': str(self._last_cmd.saturated)})
        fields.update({f'dropped[{k}]': v for k, v in self.drop_reasons.items()})
        st.values = [KeyValue(key=k, value=str(v)) for k, v in fields.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(arr)


def main(args=None) -> int:
    """Run controller_node (``ros2 run dhc_ros controller_node``)."""
    rclpy.init(args=args)
    node = None
    try:
        node = ControllerNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, ParameterException) as exc:
        # A bad parameter at start: say which, and exit non-zero.
        print(f'controller_node: invalid parameter: {exc}', file=sys.stderr)
        return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
