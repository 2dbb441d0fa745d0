"""Acceleration limits on a body twist, per axis, as nav2's velocity_smoother names them.

`max_accel` applies while a speed grows away from zero, `max_decel` while it shrinks toward
zero (nav2's convention); both are positive magnitudes here (nav2 writes max_decel negative).
A step that reverses an axis first decelerates to zero and then accelerates with the time that
is left (nav2 applies max_decel to the whole step), so no part of it exceeds either limit.
min_transition_time is the exact inverse: the least time a change needs, which the tests
compare with the true elapsed time between two commands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dhc_ros.core.vehicle import UNLIMITED_ACCEL

__all__ = ['AccelLimits', 'min_transition_time', 'ramp_axis', 'ramp_toward']


@dataclass(frozen=True)
class AccelLimits:
    """Per-axis acceleration (speed growing) and deceleration (speed shrinking) magnitudes.

    Attributes:
        accel: (x m/s^2, y m/s^2, yaw rad/s^2), each > 0.
        decel: same axes and units, each > 0.
    """

    accel: tuple[float, float, float] = (UNLIMITED_ACCEL,) * 3
    decel: tuple[float, float, float] = (UNLIMITED_ACCEL,) * 3

    def __post_init__(self):
        for name in ('accel', 'decel'):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != 3 or not all(math.isfinite(x) and x > 0 for x in v):
                raise ValueError(f'max_{name} must be three finite numbers > 0 ([x, y, yaw]), got {list(v)}')
            object.__setattr__(self, name, v)


def ramp_axis(prev: float, want: float, accel: float, decel: float, dt: float) -> float:
    """The value closest to `want` that one axis can reach from `prev` in dt seconds."""
    if dt <= 0.0:
        return prev
    new = _reach(prev, want, accel, decel, dt)
    # Rounding: 0.5 - 10 x 0.05 leaves 3e-17 m/s, which would take one more period to clear.
    # A residue below a billionth of the step is the target.
    if abs(want - new) <= 1e-9 * min(accel, decel) * dt:
        return want
    return new


def _reach(prev: float, want: float, accel: float, decel: float, dt: float) -> float:
    if prev == 0.0 or want == 0.0 or (prev > 0.0) == (want > 0.0):
        # Same side of zero (or from or to zero): accelerate or decelerate toward want.
        if abs(want) >= abs(prev):
            return math.copysign(abs(prev) + min(abs(want) - abs(prev), accel * dt), want or prev)
        return math.copysign(abs(prev) - min(abs(prev) - abs(want), decel * dt), prev)
    # Opposite sides: decelerate to zero, then accelerate with what is left of dt.
    t_zero = abs(prev) / decel
    if t_zero >= dt:
        return math.copysign(abs(prev) - decel * dt, prev)
    return math.copysign(min(abs(want), accel * (dt - t_zero)), want)


def ramp_toward(prev, want, limits: AccelLimits, dt: float) -> tuple[float, float, float]:
    """(vx, vy, wz) one step from `prev` toward `want` within the limits (each axis on its own)."""
    return tuple(ramp_axis(float(p), float(w), a, d, dt)
                 for p, w, a, d in zip(prev, want, limits.accel, limits.decel, strict=True))


def min_transition_time(prev: float, new: float, accel: float, decel: float) -> float:
    """The least time (s) in which one axis can go from prev to new within the limits."""
    if prev == 0.0 or new == 0.0 or (prev > 0.0) == (new > 0.0):
        if abs(new) >= abs(prev):
            return (abs(new) - abs(prev)) / accel
        return (abs(prev) - abs(new)) / decel
    return abs(prev) / decel + abs(new) / accel
