"""controller_node's parameters: the one definition (docs/controller.md is generated from it).

The input checks are input_max_condition and input_max_planar_residual, not tracker_node's gate
names max_condition and max_planar_residual: the shipped files are `/**` sections, and a name
that two nodes declare must mean the same thing in both (test/params checks it).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.control import ALPHA_MODES, POLICIES, ControllerConfig
from dhc_ros.core.convergence import CONVERGENCE_LAWS, ConvergenceConfig
from dhc_ros.core.normal_estimate import EstimatorConfig
from dhc_ros.core.ramp import AccelLimits
from dhc_ros.core.vehicle import Limits
from dhc_ros.params.common import CAMERA_MOUNT
from dhc_ros.params.table import Param, ParamTable

__all__ = ['N_SOURCES', 'TABLE', 'ControllerSettings']

_LAW = ControllerConfig()
# 1e6 m/s^2 changes a command by 1 m/s in 1 microsecond: no limit in practice, today's behaviour.
# A real base wants its own figures (nav2's velocity_smoother ships 2.5 m/s^2 and 3.2 rad/s^2).
_NO_LIMIT = AccelLimits()
_EST = EstimatorConfig()
_CONV = ConvergenceConfig()
N_SOURCES = ('parameter', 'estimate')

TABLE = ParamTable('controller_node', (
    Param('c1', _LAW.c1, 'translation gain (1/s); < 0 (Theorem 1 with the corrected Eq. 8)', -100.0, -1e-6),
    Param('c2', _LAW.c2, 'rotation gain (1/s); < 0 (Theorem 1, Eq. 15)', -100.0, -1e-6),
    Param('n', _LAW.n, "plane normal (n1, n2, n3) in the goal camera's LEVEL optical frame (camera_mount's "
          'roll and pitch taken out), pointing toward the plane; n3 > 0; need not be unit length',
          length=3),
    Param('d', _LAW.d, "distance goal camera's optical centre -> plane (m); 1.0 if unknown (the law then "
          'works up to scale)', 1e-6, 1e6),
    CAMERA_MOUNT,
    Param('alpha_mode', _LAW.alpha_mode, 'alpha_s in Eq. (10): zero (the paper) or estimated from H and n',
          choices=ALPHA_MODES),
    Param('policy', _LAW.policy, 'solution of Eq. (10): auto (III/IV, Theorem 1), fused (mean of the '
          'usable ones) or one of I..IV', choices=POLICIES),
    Param('min_denominator', _LAW.min_denominator, 'a solution whose Eq. (10) denominators fall below '
          'this (in |n|) is not used', 0.001, 0.99),
    Param('vx_max', _LAW.limits.vx_max, 'saturation of the forward speed (m/s)', 0.001, 100.0),
    Param('vy_max', _LAW.limits.vy_max, 'saturation of the lateral speed (m/s)', 0.001, 100.0),
    Param('wz_max', _LAW.limits.wz_max, 'saturation of the yaw rate (rad/s)', 0.001, 100.0),
    Param('keep_direction', _LAW.keep_direction, 'saturate vx and vy together (the translation keeps '
          'its direction)'),
    Param('convergence_law', 'p', 'how the command closes in on the goal: p (the paper\'s P law, Eq. 10) or '
          'scheduled (the same direct law with its gain raised: convergence_gain_near near the goal, up to '
          'convergence_gain_far outside convergence_vicinity; '
          'docs/convergence.md)', choices=CONVERGENCE_LAWS),
    Param('convergence_gain_far', _CONV.gain_far, 'scheduled: gain (1/s) of the faster loop outside the '
          'vicinity; <= 1 / control period, 1.5 to 2 on a base with lag (the default rings there)',
          0.01, 1000.0),
    Param('convergence_vicinity', _CONV.vicinity, 'scheduled: radius in ||H - I||_F (the units of '
          'goal_tolerance) inside which the gain is convergence_gain_near; keep it above goal_tolerance',
          1e-6, 10.0),
    Param('convergence_gain_near', _CONV.gain_near, 'scheduled: gain (1/s) of the faster loop inside the '
          'vicinity; 0: the P law itself there (c1, c2)', 0.0, 1000.0),
    Param('convergence_same_path', _CONV.same_path_as_p, "scheduled: follow the P law's own path, only "
          'faster (slower than the default, converges exactly where P does)'),
    Param('goal_tolerance', 0.005, 'the goal is reached when ||H - I||_F stays below this ...', 1e-6, 10.0),
    Param('goal_consecutive', 5, '... for this many consecutive valid homographies', 1, 10000),
    Param('stop_at_goal', True, 'publish zero while the goal counts as reached'),
    Param('timeout', 0.5, 'zero velocity after this long without a valid homography (s)', 0.001, 60.0),
    Param('rate', 20.0, 'watchdog rate (Hz): ramps down and zero commands are published at this rate '
          'while stopped, and a ramp steps at most max_accel / rate per command', 0.1, 1000.0),
    Param('max_accel', _NO_LIMIT.accel, 'acceleration limits [x (m/s^2), y (m/s^2), yaw (rad/s^2)] while a '
          'speed grows; the default is no limit in practice', 0.001, 1e6, length=3),
    Param('max_decel', _NO_LIMIT.decel, 'deceleration limits [x, y, yaw] while a speed shrinks toward zero, '
          'positive (nav2 writes them negative); the e-stop alone ignores them', 0.001, 1e6, length=3),
    Param('zero_hold', 1.0, 'after a stop (timeout, disabled, goal, e-stop) zero is published this long (s), '
          'then nothing, so twist_mux or teleop can take over; -1.0: zero at rate for ever', -1.0, 3600.0),
    Param('start_enabled', True, 'servo from the start (and from each lifecycle activate); false: wait for '
          'the enable service', read_only=True),
    Param('autostart', True, 'configure and activate at start (a managed node that runs as a plain one); '
          'false: unconfigured until a lifecycle manager (nav2 lifecycle_manager, ros2 lifecycle set) '
          'brings it up', read_only=True),
    Param('input_max_condition', 1e4, 'drop homographies with a larger condition number', 1.0, 1e12),
    Param('input_max_planar_residual', 0.2, "drop H whose middle row is farther than this from [0, 1, 0]",
          1e-6, 10.0),
    Param('use_stamped_cmd_vel', False, 'publish geometry_msgs/TwistStamped instead of Twist (as Nav2 '
          'in Jazzy)', read_only=True),
    Param('cmd_frame_id', 'base_link', 'frame_id of TwistStamped commands', read_only=True),
    Param('n_source', 'parameter', 'where the law takes n from: parameter (n and d as set) or estimate '
          '(estimated online from the homographies, n is the initial guess; docs/normal-estimation.md)',
          choices=N_SOURCES),
    Param('use_odom', False, 'with n_source estimate: subscribe odom (nav_msgs/Odometry) and estimate d '
          'too (the camera is taken at the base origin)', read_only=True),
    Param('estimate_max_std_deg', _EST.max_std_deg, 'the estimated n is used only once its angular std '
          'is below this (deg)', 0.01, 90.0),
    Param('estimate_min_parallax', _EST.min_parallax, 'homographies with ||H^T H - I||_F below this '
          '(near the goal) do not update the estimate: it freezes', 1e-6, 10.0),
    Param('estimate_min_displacement', _EST.min_displacement, 'd is estimated once the odometry has '
          'moved the camera this far (m)', 0.001, 1000.0),
    Param('plane_normal_frame_id', 'goal_camera_optical_frame', 'frame_id of plane_normal: the GOAL '
          "camera's optical frame (x right, y down, z forward)", read_only=True),
), rules=(
    lambda p: None if p['cmd_frame_id'] else 'parameter cmd_frame_id must not be empty',
    lambda p: None if p['plane_normal_frame_id'] else 'parameter plane_normal_frame_id must not be empty',
))


# An acceleration limit at or above this (m/s^2, rad/s^2) bounds nothing a base can do.
EFFECTIVELY_UNLIMITED = 1e3


@dataclass(frozen=True)
class ControllerSettings:
    """Everything controller_node reads from its parameters (params/controller_node.py)."""

    law: ControllerConfig
    goal_tolerance: float
    goal_consecutive: int
    stop_at_goal: bool
    timeout: float
    rate: float
    input_max_condition: float
    input_max_planar_residual: float
    use_stamped_cmd_vel: bool = False
    cmd_frame_id: str = 'base_link'
    camera_mount: CameraMount = CameraMount()
    accel: AccelLimits = _NO_LIMIT
    zero_hold: float = 1.0
    start_enabled: bool = True
    n_source: str = 'parameter'
    use_odom: bool = False
    estimator: EstimatorConfig = EstimatorConfig()
    plane_normal_frame_id: str = 'goal_camera_optical_frame'
    autostart: bool = True
    convergence_law: str = 'p'
    convergence: ConvergenceConfig = _CONV

    @classmethod
    def from_parameters(cls, p: Mapping) -> ControllerSettings:
        """Build from a complete name -> value mapping; ValueError names the offending parameter."""
        p = TABLE.validate(p)
        law = ControllerConfig(
            c1=p['c1'], c2=p['c2'], n=tuple(p['n']), d=p['d'], alpha_mode=p['alpha_mode'],
            policy=p['policy'], limits=Limits(p['vx_max'], p['vy_max'], p['wz_max']),
            keep_direction=p['keep_direction'], min_denominator=p['min_denominator'])
        return cls(law, p['goal_tolerance'], p['goal_consecutive'], p['stop_at_goal'], p['timeout'],
                   p['rate'], p['input_max_condition'], p['input_max_planar_residual'],
                   p['use_stamped_cmd_vel'], p['cmd_frame_id'],
                   accel=AccelLimits(tuple(p['max_accel']), tuple(p['max_decel'])),
                   zero_hold=p['zero_hold'], start_enabled=p['start_enabled'],
                   camera_mount=CameraMount.from_sequence(p['camera_mount']),
                   n_source=p['n_source'], use_odom=p['use_odom'],
                   estimator=EstimatorConfig(max_std_deg=p['estimate_max_std_deg'],
                                             min_parallax=p['estimate_min_parallax'],
                                             min_displacement=p['estimate_min_displacement']),
                   plane_normal_frame_id=p['plane_normal_frame_id'], autostart=p['autostart'],
                   convergence_law=p['convergence_law'],
                   convergence=ConvergenceConfig(gain_far=p['convergence_gain_far'],
                                                 vicinity=p['convergence_vicinity'],
                                                 same_path_as_p=p['convergence_same_path'],
                                                 gain_near=p['convergence_gain_near']))

    def start_warnings(self) -> list[str]:
        """What a first run on a real base should not keep (controller_node logs each at start)."""
        out = []
        pairs = (('max_accel', self.accel.accel), ('max_decel', self.accel.decel))
        off = [f'{kind}[{axis}]' for kind, limits in pairs
               for axis, v in zip(('x', 'y', 'yaw'), limits, strict=True) if v >= EFFECTIVELY_UNLIMITED]
        if off:
            out.append(f'acceleration limits effectively off ({", ".join(off)} >= '
                       f"{EFFECTIVELY_UNLIMITED:g}): the base gets the law's steps; set the base's limits "
                       "(config/robot/controller.yaml has nav2's)")
        out.extend(self.convergence_warnings())
        return out

    def convergence_warnings(self) -> list[str]:
        """What makes convergence_law scheduled slower or rougher than it should be (empty for p)."""
        if self.convergence_law != 'scheduled':
            return []
        conv, law, out = self.convergence, self.law, []
        if conv.vicinity <= self.goal_tolerance:
            out.append(f'convergence_vicinity {conv.vicinity:g} <= goal_tolerance {self.goal_tolerance:g}: '
                       'the scheduled law keeps its high gain down to the goal test, so the noise of H '
                       'reaches cmd_vel amplified; keep it above (docs/convergence.md)')
        c = max(abs(law.c1), abs(law.c2))
        if conv.gain_far <= c and conv.gain_near <= c:
            out.append(f'convergence_gain_far {conv.gain_far:g} and convergence_gain_near {conv.gain_near:g} '
                       '<= max(|c1|, |c2|): the scheduled law is the P law')
        elif conv.gain_far < conv.gain_near:
            out.append(f'convergence_gain_far {conv.gain_far:g} < convergence_gain_near {conv.gain_near:g}: '
                       'gain_far has no effect, the scheduled law is the P law with gain_near everywhere')
        # Braking rule (docs/convergence.md): v^2 / (2 a) must fit in the linear zone v / gain_far.
        lim = law.limits
        speeds = (lim.vx_max, lim.vy_max, lim.wz_max)
        rules = [2.0 * a / v for a, v in zip(self.accel.decel, speeds, strict=True)
                 if a < EFFECTIVELY_UNLIMITED]
        name, fastest = max(('convergence_gain_far', conv.gain_far),
                            ('convergence_gain_near', conv.gain_near), key=lambda item: item[1])
        if rules and fastest > min(rules):
            out.append(f'{name} {fastest:g} > 2 max_decel / max speed = '
                       f'{min(rules):.3g}: the base cannot brake as late as the scheduled law asks and '
                       'overshoots; use 2 to 3 on a base with lag (docs/convergence.md)')
        return out
