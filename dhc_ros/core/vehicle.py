"""Holonomic vehicle kinematics with actuator saturation (the paper's control interface).

The command is a body-frame twist (vx forward, vy left, yaw rate about +z), the interface of
Eq. (8). Integration is exact for a twist held constant over the step, so the result does not
depend on the physics rate except through how often the command can change.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dhc_ros.core.homography import wrap_angle

__all__ = ['Limits', 'integrate_twist', 'saturate']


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


def saturate(cmd, limits: Limits, keep_direction: bool = False) -> np.ndarray:
    """Clip a command (vx, vy, wz) to the limits.

    Args:
        cmd: (vx, vy, wz), shape (3,).
        limits: actuator limits.
        keep_direction: scale (vx, vy) together so that the translation keeps its direction
            (the yaw rate is clipped on its own); otherwise each axis is clipped separately.

    Returns:
        The saturated command, shape (3,). A non-finite input gives zeros: nothing unsafe is
        ever returned.
    """
    u = np.asarray(cmd, dtype=float)
    if u.shape != (3,):
        raise ValueError(f'a command is (vx, vy, wz), got shape {u.shape}')
    if not np.all(np.isfinite(u)):
        return np.zeros(3)
    lim = limits.as_array()
    out = np.clip(u, -lim, lim)
    if keep_direction:
        ratio = max(abs(u[0]) / lim[0], abs(u[1]) / lim[1], 1.0)
        out[:2] = u[:2] / ratio
    return out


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
