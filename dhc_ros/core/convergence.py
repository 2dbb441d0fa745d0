"""A faster direct law: the P law of control.py, with its gain raised, most outside a vicinity of the goal.

The paper's conclusion: "If the vehicle is controlled by a standard P controller, the
convergence is asymptotic. A better solution is to use a non-linear controller until the robot
is located in certain vicinity to the target". This module is that controller (issue 25;
docs/convergence.md has the derivation, the stability argument and the measurements).

The law stays direct. It reads the same four entries of H through control.law_twist (Eq. 10
with the corrected Eq. 8, the same solution selection and alpha_s), multiplies the P twist by
one positive scalar s(r), and saturates the result with the same function and limits as
control.direct_command (vehicle.saturate_twist, ControllerConfig.limits and keep_direction):

    (vx, vy, wz)_P = law_twist(H) = (-c1 t3c, c1 t1c, c2 w)    e = (t1c, t3c, w): the law's error
    r = sqrt(|n|^2 (t1c^2 + t3c^2) / d^2 + 2 w^2)               (~ ||H - I||_F near the goal)
    s(r) = s_near                                       for r <= vicinity,  s_near = max(1, gain_near / c)
    s(r) = s_near + (s_max - s_near) (1 - vicinity / r) for r > vicinity,   s_max = max(s_near, gain_far / c)
    u = saturate(s(r) (vx, vy, wz)_P)                                       c = max(|c1|, |c2|)

Inside the vicinity the law is the P law times the constant s_near (the P law itself, bit for
bit, with gain_near 0 or <= c): the P law's linearization at the goal times s_near, so Theorem
1's sign conditions and condition (17) hold unchanged and every rate there is s_near times P's
(so is the response to the noise of H). Outside, the command grows from there with slope
gain_far on the loop with the larger |c| (per unit of the error) and saturates soon: the vehicle
runs at the limits until close to the vicinity, brakes with time constant 1 / gain_far, and
closes the vicinity at gain_near's rate. s is continuous, s >= 1 and s <= s_max, so the command
keeps the sign of the P command on every axis (Theorem 1's sign conditions) and is never slower
than P's.

With ConvergenceConfig.same_path_as_p the saturation differs: where the P twist fits the
limits, u = k (vx, vy, wz)_P with k = min(s, the largest factor that keeps it within them);
where it does not, u is direct_command's. The command is then parallel to the P law's own
command at every state: the closed loop has the P law's paths, traversed faster.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.control import ZERO, Command, ControllerConfig, law_twist, mounted_command
from dhc_ros.core.vehicle import Limits, saturate_twist

__all__ = ['CONVERGENCE_LAWS', 'ConvergenceConfig', 'convergence_command', 'error_radius', 'gain_factor',
           'law_command', 'minimum_time_bound', 'mounted_convergence_command']

_SQRT2 = math.sqrt(2.0)
# The controller's `convergence_law` values: 'p', the paper's P law (control.mounted_command), and
# 'scheduled', this module's law. (`law` names the C_D / C_H choice elsewhere.)
CONVERGENCE_LAWS = ('p', 'scheduled')


@dataclass(frozen=True)
class ConvergenceConfig:
    """Parameters of the scheduled law (gains c1, c2, n, d, limits stay in ControllerConfig).

    Attributes:
        gain_far: the gain (1/s) of the loop with the larger |c| outside the vicinity, per
            unit of the error beyond it; above max(|c1|, |c2|) and gain_near to have an effect
            (below both, the law is the P law; below gain_near, P with gain_near everywhere).
            Keep it <= 1 / (control period): above, the sampled loop overshoots while it
            brakes (unstable above 2 / period); on a base with lag, delay or acceleration
            limits also below about 2 max_accel / v_max and 0.5 / (delay + time constant):
            1.5 to 2 for params/presets.REALISTIC_BASE
            (docs/convergence.md, 'Choosing the parameters'). The default suits the ideal
            base of the simulator and the experiments at 30 Hz.
        vicinity: radius in r (the law's estimate of ||H - I||_F, the goal test's quantity)
            inside which the gain is gain_near's. 0.008 = goal_tolerance exp(|c| 1 s) for the
            controller's defaults (0.005 e^0.5): with gain_near 0, P's own rate takes about the
            last second before the goal test fires. Keep it above goal_tolerance and above 3
            times the RMS of r at the goal.
        gain_near: the gain (1/s) of the loop with the larger |c| inside the vicinity and at the
            goal; 0 (or <= max(|c1|, |c2|)): the P law's own gains there, bit for bit. The
            default 2 (4 x the P law's default gains) reaches goal_reached about a second sooner
            than P's gains there, at 8-13 x P's command noise at the goal (about a third of that
            of the P law at gain 20; docs/convergence.md). Keep it <= 1 / control period, and on a base
            with lag T (delay plus time constant) below about 0.5 / T (1.5 for
            params/presets.REALISTIC_BASE).
        same_path_as_p: False (the default): s times the P twist, saturated as direct_command
            saturates it. True: the vehicle follows the P law's own path, only faster: where
            the P twist fits the limits it is scaled uniformly (all three axes together) by
            s, or less if that reaches a limit; where it does not fit, the command is the P
            law's saturated command itself. Slower than the default (the P law's slow turn
            is kept), but it converges exactly where the P law converges (also near the
            limits of (17) with strong errors of n, and with the same features in view).
    """

    gain_far: float = 10.0
    vicinity: float = 0.008
    same_path_as_p: bool = False
    gain_near: float = 2.0

    def __post_init__(self):
        problem = self.problem()
        if problem:
            raise ValueError(problem)

    def problem(self) -> str | None:
        """Why this configuration is invalid (naming the parameter), or None if it is valid."""
        # gain_near may be 0 (the P law inside the vicinity); the others must be positive.
        for name, zero_ok in (('gain_far', False), ('vicinity', False), ('gain_near', True)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                return f'{name} must be a number, got {v!r}'
            if not math.isfinite(v) or v < 0 or (v == 0 and not zero_ok):
                return f'{name} must be finite and {">= 0" if zero_ok else "> 0"}, got {v}'
        if not isinstance(self.same_path_as_p, bool):
            return f'same_path_as_p must be True or False, got {self.same_path_as_p!r}'
        return None


def gain_factor(r: float, cfg: ControllerConfig, conv: ConvergenceConfig) -> float:
    """The factor s(r) in [1, s_max] on the P twist (the module docstring's schedule).

    s = s_near inside the vicinity (and for r = nan); outside, s = s_near + (s_max - s_near)
    (1 - vicinity / r): s r grows continuously from r = vicinity with slope s_max, so the command
    of the loop with the larger |c| grows with slope gain_far.
    """
    c = max(abs(cfg.c1), abs(cfg.c2))
    s_near = max(1.0, conv.gain_near / c)
    if not r > conv.vicinity:
        return s_near
    s_max = max(s_near, conv.gain_far / c)
    return s_near + (s_max - s_near) * (1.0 - conv.vicinity / r)


def error_radius(raw: tuple[float, float, float], cfg: ControllerConfig) -> float:
    """The radius r of the module docstring from law_twist's P twist `raw` (about ||H - I||_F).

    The P twist is (-c1 t3c, c1 t1c, c2 w) (control.law_twist): the law's error e is read back
    from it, so it is computed once, by control.py. |n| / d turns the translation error back
    into H's units (t n^T / d), which makes r independent of the scale of n and of d (d = 1
    works up to scale); 2 w^2 is ||R - I||_F^2 to second order in the yaw error.
    """
    t3c = -raw[0] / cfg.c1
    t1c = raw[1] / cfg.c1
    w = raw[2] / cfg.c2
    n = cfg.n
    k = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) / cfg.d
    return math.hypot(k * t1c, k * t3c, _SQRT2 * w)  # hypot: no overflow for large finite errors


def convergence_command(h, cfg: ControllerConfig, conv: ConvergenceConfig | None = None,
                        alpha_s: float | None = None) -> Command:
    """The saturated command of the scheduled law for H (control.direct_command's signature + conv).

    Args:
        h: Euclidean homography goal -> current, shape (3, 3), normalized (homography.py).
        cfg: the direct law's configuration (c1, c2 < 0, n, d, alpha_mode, policy, limits,
            keep_direction), used exactly as direct_command uses it.
        conv: the schedule; None: ConvergenceConfig().
        alpha_s: alpha used in the law; None takes cfg.alpha_mode.

    Returns:
        The command; ZERO (solution 'none') when H is not a finite 3x3 array, no solution of
        Eq. (10) is usable, or anything else is not finite, so nothing unsafe leaves here.
    """
    return mounted_convergence_command(h, cfg, None, conv, alpha_s)


def mounted_convergence_command(h, cfg: ControllerConfig, mount: CameraMount | None,
                                conv: ConvergenceConfig | None = None,
                                alpha_s: float | None = None) -> Command:
    """The saturated BASE command of the scheduled law, with the camera on `mount` (control.mounted_command).

    As control.mounted_command does for the P law: the schedule scales the level camera's twist,
    the mount's yaw and lever arm map it to the base (a linear map, so the command stays a
    positive multiple of the P law's, and parallel to it with same_path_as_p), and only then is
    it saturated with the base's limits. With the identity mount (or None) this is
    convergence_command, bit for bit.
    """
    conv = ConvergenceConfig() if conv is None else conv
    try:
        a = np.asarray(h, dtype=float)
    except (TypeError, ValueError):
        return ZERO  # not an array of numbers
    if a.shape != (3, 3) or not np.isfinite(a).all():
        return ZERO  # also an Inf or NaN in an entry the selected solution does not read
    law = law_twist(a, cfg, alpha_s)
    if law is None:
        return ZERO
    cam, solution = law
    s = gain_factor(error_radius(cam, cfg), cfg, conv)
    raw = cam if mount is None or mount.is_identity else tuple(mount.camera_twist_to_base(cam).tolist())
    if not (math.isfinite(raw[0]) and math.isfinite(raw[1]) and math.isfinite(raw[2])):
        return ZERO
    if conv.same_path_as_p:
        lim = cfg.limits
        # The P twist's largest axis in units of its limit: <= 1 where the P law does not saturate.
        m = max(abs(raw[0]) / lim.vx_max, abs(raw[1]) / lim.vy_max, abs(raw[2]) / lim.wz_max)
        if m <= 1.0:
            k = s if m * s <= 1.0 else 1.0 / m
            # saturate_twist only guards against a last-bit excess of k * raw here.
            vx, vy, wz = saturate_twist(k * raw[0], k * raw[1], k * raw[2], lim, cfg.keep_direction)
            return Command(vx, vy, wz, solution, k < s)
        s = 1.0  # the P law saturates: its own command
    scaled = (s * raw[0], s * raw[1], s * raw[2])
    if not (math.isfinite(scaled[0]) and math.isfinite(scaled[1]) and math.isfinite(scaled[2])):
        scaled = raw  # s * raw overflowed (raw near the float limit): saturate the P twist itself
    vx, vy, wz = saturate_twist(scaled[0], scaled[1], scaled[2], cfg.limits, cfg.keep_direction)
    return Command(vx, vy, wz, solution, (vx, vy, wz) != scaled)


def law_command(convergence_law: str, h, cfg: ControllerConfig, mount: CameraMount | None = None,
                conv: ConvergenceConfig | None = None, alpha_s: float | None = None) -> Command:
    """The base command of the chosen convergence law: the one entry point of every driver.

    controller_node (through behavior.supervisor), `dhc bag process`, `dhc demo` and `dhc
    experiments convergence` all call this, so a law is the same code everywhere.

    Args:
        convergence_law: one of CONVERGENCE_LAWS: 'p' (control.mounted_command, the paper's P
            law) or 'scheduled' (mounted_convergence_command with conv).
        h, cfg, mount, alpha_s: as control.mounted_command takes them.
        conv: the schedule of 'scheduled' (None: ConvergenceConfig()); ignored by 'p'.

    Raises:
        ValueError: for a convergence_law not in CONVERGENCE_LAWS.
    """
    if convergence_law == 'p':
        return mounted_command(h, cfg, mount, alpha_s)
    if convergence_law == 'scheduled':
        return mounted_convergence_command(h, cfg, mount, conv, alpha_s)
    raise ValueError(f'convergence_law must be one of {CONVERGENCE_LAWS}, got {convergence_law!r}')


def minimum_time_bound(start, goal, limits: Limits, remaining: float = 0.0) -> float:
    """A proven lower bound (s) on the time from start to within `remaining` m of goal, any law.

    Poses are (x, y, psi); limits |vx| <= vx_max, |vy| <= vy_max, |wz| <= wz_max with vx_max =
    vy_max = v (docs/convergence.md, 'The minimum time'). The larger of two bounds:
    - translation: the speed along the start -> goal direction u is at most
      v (|cos th| + |sin th|) = sqrt(2) v cos(delta), th the angle of u in the body frame and
      delta the distance from the heading to the nearest heading that puts u on a body diagonal;
      delta shrinks at most at wz_max, so covering D - remaining takes at least the time this
      best case needs;
    - rotation: the yaw error |psi - psi_goal| (wrapped) at wz_max (to the goal itself only,
      remaining = 0: near it the yaw need not be closed).

    Raises:
        ValueError: if vx_max != vy_max (the translation bound is written for equal limits).
    """
    if limits.vx_max != limits.vy_max:
        raise ValueError(f'the bound needs vx_max == vy_max, got {limits.vx_max}, {limits.vy_max}')
    v, w = limits.vx_max, limits.wz_max
    dx, dy = goal[0] - start[0], goal[1] - start[1]
    dist = max(0.0, math.hypot(dx, dy) - remaining)
    quarter = math.pi / 2
    off = (start[2] - math.atan2(dy, dx) + math.pi / 4) % quarter
    delta0 = min(off, quarter - off)
    top = _SQRT2 * v
    near = top * math.sin(delta0) / w  # the most distance covered while delta closes to 0
    if dist <= near:
        # sqrt(2) v (sin(delta0) - sin(delta0 - w T)) / w = dist, solved for T.
        t_trans = (delta0 - math.asin(max(-1.0, math.sin(delta0) - dist * w / top))) / w
    else:
        t_trans = delta0 / w + (dist - near) / top
    yaw = abs(math.remainder(start[2] - goal[2], 2.0 * math.pi))
    return max(t_trans, yaw / w if remaining == 0.0 else 0.0)
