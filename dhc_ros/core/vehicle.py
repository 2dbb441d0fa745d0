"""Holonomic vehicle kinematics with actuator saturation, and the dynamics of a real base.

The command is a body-frame twist (vx forward, vy left, yaw rate about +z), the interface of
Eq. (8). Integration is exact for a twist held constant over the step, so the result does not
depend on the physics rate except through how often the command can change.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dhc_ros.core.homography import wrap_angle

__all__ = ['UNLIMITED_ACCEL', 'BaseDynamics', 'Limits', 'VelocityLoop', 'integrate_twist', 'saturate',
           'saturate_twist']


@dataclass(frozen=True)
class Limits:
    """Symmetric actuator limits: |vx| <= vx_max, |vy| <= vy_max, |yaw rate| <= wz_max."""

    vx_max: float = 0.5
    vy_max: float = 0.5
    wz_max: float = 0.5

    def __post_init__(self):
        for name in ('vx_max', 'vy_max', 'wz_max'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be finite and > 0, got {v}')

    def as_array(self) -> np.ndarray:
        """Limits as (vx_max, vy_max, wz_max)."""
        return np.array([self.vx_max, self.vy_max, self.wz_max])


def saturate_twist(vx: float, vy: float, wz: float, limits: Limits,
                   keep_direction: bool = False) -> tuple[float, float, float]:
    """Clip a command (vx, vy, wz) to the limits, in floats (the controller's hot path).

    With keep_direction, (vx, vy) are scaled together so that the translation keeps its
    direction, and never scaled up; the yaw rate is clipped on its own. Otherwise each axis is
    clipped separately. The inputs must be finite (saturate checks; the law's callers do).
    """
    if keep_direction:
        ratio = max(abs(vx) / limits.vx_max, abs(vy) / limits.vy_max, 1.0)
        vx, vy = vx / ratio, vy / ratio
    else:
        vx = min(max(vx, -limits.vx_max), limits.vx_max)
        vy = min(max(vy, -limits.vy_max), limits.vy_max)
    wz = min(max(wz, -limits.wz_max), limits.wz_max)
    return vx, vy, wz


def saturate(cmd, limits: Limits, keep_direction: bool = False) -> np.ndarray:
    """saturate_twist on an array command (vx, vy, wz), shape (3,).

    Returns:
        The saturated command, shape (3,). A non-finite input gives zeros: nothing unsafe is
        ever returned.
    """
    u = np.asarray(cmd, dtype=float)
    if u.shape != (3,):
        raise ValueError(f'a command is (vx, vy, wz), got shape {u.shape}')
    if not np.all(np.isfinite(u)):
        return np.zeros(3)
    return np.array(saturate_twist(float(u[0]), float(u[1]), float(u[2]), limits, keep_direction))


def integrate_twist(pose, twist, dt: float) -> np.ndarray:
    """Pose after holding the body twist (vx, vy, wz) for dt seconds (exact, SE(2)).

    Args:
        pose: (x, y, psi), shape (3,).
        twist: (vx, vy, wz) in the body frame, shape (3,).
        dt: duration in seconds, >= 0.

    Returns:
        The new pose (x, y, psi) with psi wrapped to [-pi, pi).
    """
    x, y, psi = np.asarray(pose, dtype=float)
    vx, vy, wz = np.asarray(twist, dtype=float)
    if dt < 0:
        raise ValueError(f'dt must be >= 0, got {dt}')
    th = wz * dt
    # Body-frame displacement of a constant twist: V(th) [vx, vy] dt, V the SE(2) left Jacobian.
    if abs(th) < 1e-9:
        a, b = 1.0 - th * th / 6.0, th / 2.0
    else:
        a, b = np.sin(th) / th, (1.0 - np.cos(th)) / th
    dx_b = (a * vx - b * vy) * dt
    dy_b = (b * vx + a * vy) * dt
    c, s = np.cos(psi), np.sin(psi)
    return np.array([
        x + c * dx_b - s * dy_b,
        y + s * dx_b + c * dy_b,
        float(wrap_angle(psi + th)),
    ])


# A max_accel element at least this large never binds (see BaseDynamics): it is the default,
# so that the ideal base is the one of the kinematic model above, bit for bit.
# 1e6 m/s^2 changes a velocity by 1 m/s in a microsecond: no limit in practice. The same value
# is controller_node's default max_accel and max_decel (core/ramp.py): one meaning per name.
UNLIMITED_ACCEL = 1e6


def _triple(name: str, value, low: float, high: float) -> tuple[float, float, float]:
    vals = tuple(float(v) for v in value)
    if len(vals) != 3 or not all(np.isfinite(v) and low <= v <= high for v in vals):
        raise ValueError(f'{name} must be three finite numbers in [{low}, {high}] ([x, y, yaw]), '
                         f'got {value!r}')
    return vals


@dataclass(frozen=True)
class BaseDynamics:
    """How the actual velocity of a base follows its command, per axis [x, y, yaw].

    The defaults are the ideal base: the velocity is the command, at once.

    Attributes:
        actuation_delay: a command takes effect this long after it arrives (s), a pure
            transport delay (driver, bus, motor controller).
        time_constant: first-order lag of the velocity loop (s): after a step of the target,
            the velocity covers 1 - 1/e (63 %) of it in one time constant; 0: no lag.
        max_accel: the largest |dv/dt| (m/s^2, m/s^2, rad/s^2), speeding up and slowing down
            alike; UNLIMITED_ACCEL (the default) or more never binds.
        velocity_noise: standard deviation of the velocity's random deviation from the
            response to its command (m/s, m/s, rad/s): a disturbance of the velocity loop, with
            the loop's time constant as its correlation time (white per physics step if 0),
            on the axes whose target is not zero (a base told to stand still stands still).
    """

    actuation_delay: float = 0.0
    time_constant: tuple[float, float, float] = (0.0, 0.0, 0.0)
    max_accel: tuple[float, float, float] = (UNLIMITED_ACCEL,) * 3
    velocity_noise: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self):
        d = float(self.actuation_delay)
        if not (np.isfinite(d) and d >= 0):
            raise ValueError(f'actuation_delay must be finite and >= 0 (s), got {self.actuation_delay!r}')
        object.__setattr__(self, 'actuation_delay', d)
        for name in ('time_constant', 'max_accel', 'velocity_noise'):
            object.__setattr__(self, name, _triple(name, getattr(self, name), 0.0, np.inf))


class VelocityLoop:
    """One physics step of BaseDynamics' velocity loop, for a fixed step dt.

    With target u held over the step, the lag is integrated exactly (v' = (u - v) / tau gives
    v + (u - v)(1 - exp(-dt/tau))), the noise w ~ N(0, 1) per axis enters with the standard
    deviation that keeps the deviation's stationary standard deviation at velocity_noise (an
    exact Ornstein-Uhlenbeck step: sigma sqrt(1 - exp(-2 dt/tau))), and then the change of
    the velocity is clipped to max_accel dt, so |dv/dt| <= max_accel holds for the velocity
    that moves the base, noise included. The delay is the caller's (it picks the target).
    """

    def __init__(self, dynamics: BaseDynamics, dt: float):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f'dt must be finite and > 0, got {dt}')
        tau = np.array(dynamics.time_constant)
        lagged = tau > 0
        # exp(-dt/tau) for tau > 0; 0 (the target at once) without lag.
        self._decay = np.where(lagged, np.exp(-dt / np.where(lagged, tau, 1.0)), 0.0)
        self._lagged = lagged
        sigma = np.array(dynamics.velocity_noise)
        self._noise_scale = sigma * np.sqrt(1.0 - self._decay ** 2)
        self.noisy = bool(np.any(sigma > 0))
        self._dv_max = np.array(dynamics.max_accel) * dt

    def step(self, v: np.ndarray, u: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
        """The velocity at the end of a step that starts at velocity v with target u.

        Args:
            v: velocity at the start of the step (vx, vy, wz).
            u: target velocity held over the step.
            w: standard normal draws, shape (3,), used when the loop is noisy.
        """
        # Without lag the target itself, not u + (v - u) * 0: the ideal base stays bit for bit.
        new = np.where(self._lagged, u + (v - u) * self._decay, u)
        if self.noisy:
            # Only where the base is driven: at a zero target, brakes, holding torque and static
            # friction keep a real wheel still, and the deviation decays through the lag.
            new = new + np.where(u != 0.0, self._noise_scale * w, 0.0)
        dv = new - v
        # Within the limit: the value itself (v + dv can differ from it in the last bit).
        return np.where(np.abs(dv) <= self._dv_max, new, v + np.sign(dv) * self._dv_max)
