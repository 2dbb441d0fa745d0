"""The direct homography control law: Eq. (10) I-IV, solution selection, saturation, goal test.

Sign convention (see PAPER-NOTES and README "Conventions"). With t the goal camera's origin
seen from the current camera (homography.py), a body twist (vx, vy, wz) changes t as

    dt1/dt = +vy + wz t3,   dt3/dt = -vx - wz t1,   dalpha/dt = wz.

The paper's Eq. (8) reads dt1/dt = -vy, dt3/dt = vx: the translation signs are flipped, and
the wz t terms are dropped (they vanish at the goal, so dropping them is the linearization
the paper makes anyway). dhc_ros keeps the paper's Jacobian entries (Eq. 9) and its analytic
inverses (Eq. 10) in terms of (dt1/dt, dt3/dt, dalpha/dt), and maps them to the vehicle with
the corrected Eq. (8): vx = -dt3/dt, vy = dt1/dt, wz = dalpha/dt. With that, the gains of
Theorem 1 keep the paper's signs: c1 < 0 (translation) and c2 < 0 (rotation), and the closed
loop dh/dt = C dh converges. (Eq. 10 implemented verbatim on top of the standard H would
need c1 > 0 instead; the tests show both facts.)

Selection: solutions I and II divide by n1 cos(alpha_s) + n3 sin(alpha_s) = cos(gamma - alpha_s),
III and IV by n3 cos(alpha_s) - n1 sin(alpha_s) = sin(gamma - alpha_s) (Eq. 18). Only the
III/IV family is covered by Theorem 1: its rotation-loop gain is
sin(gamma - alpha) / sin(gamma - alpha_s), positive everywhere inside the visibility
condition (17). The I/II family's gain cos(gamma - alpha) / cos(gamma - alpha_s) changes sign
where the current camera faces the wall squarely (gamma - alpha = pi/2), which is inside the
visible region. The 'auto' policy therefore takes III or IV (whichever divides by the larger
of |n1|, |n3|; IV, the paper's Eq. (11) choice, on a tie) and falls back to I/II only when the
III/IV denominator is near zero.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.homography import alpha_estimate
from dhc_ros.core.vehicle import Limits, saturate_twist

__all__ = [
    'ALPHA_MODES',
    'POLICIES',
    'SOLUTIONS',
    'ControllerConfig',
    'GoalDetector',
    'check_homography',
    'direct_command',
    'homography_error',
    'law_twist',
    'mounted_command',
    'select_solution',
    'solutions',
]

SOLUTIONS = ('I', 'II', 'III', 'IV')
POLICIES = ('auto', 'fused') + SOLUTIONS
ALPHA_MODES = ('zero', 'estimated')
_SQRT_HALF = math.sqrt(0.5)


@dataclass(frozen=True)
class ControllerConfig:
    """Parameters of the direct law (and of the C_H baseline, which shares them).

    Attributes:
        c1: translation gain, < 0 for stability (Theorem 1, Eq. 14), unit 1/s.
        c2: rotation gain, < 0 for stability (Theorem 1, Eq. 15), unit 1/s.
        n: plane normal in the goal camera frame (toward the plane), need not be unit.
        d: distance goal camera -> plane in metres; with d = 1 the law works up to scale.
        alpha_mode: 'zero' (alpha_s = 0, the paper's choice) or 'estimated' (alpha read from
            H and n, see homography.alpha_estimate). Callers may also pass alpha_s directly.
        policy: 'auto', 'fused' or one of 'I', 'II', 'III', 'IV'.
        limits: saturation of vx, vy, wz.
        keep_direction: scale vx and vy together when saturating.
        min_denominator: a solution whose denominators (Eq. 10) fall below this, in units of
            |n|, is not used.
    """

    c1: float = -0.5
    c2: float = -0.5
    n: tuple[float, float, float] = (-_SQRT_HALF, 0.0, _SQRT_HALF)
    d: float = math.sqrt(18.0)
    alpha_mode: str = 'zero'
    policy: str = 'auto'
    limits: Limits = field(default_factory=Limits)
    keep_direction: bool = False
    min_denominator: float = 0.05

    def __post_init__(self):
        # A hashable tuple of floats: the cached solution selection keys on it.
        try:
            object.__setattr__(self, 'n', tuple(float(v) for v in self.n))
        except (TypeError, ValueError):
            raise ValueError(f'n must be three finite numbers, got {self.n!r}') from None
        problem = self.problem()
        if problem:
            raise ValueError(problem)

    def problem(self) -> str | None:
        """Why this configuration is invalid (naming the parameter), or None if it is valid."""
        for name in ('c1', 'c2', 'd', 'min_denominator'):
            if not math.isfinite(getattr(self, name)):
                return f'{name} must be finite, got {getattr(self, name)}'
        if self.c1 >= 0:
            return (f'c1 must be < 0 (Theorem 1: the translation loop has a double root at c1), '
                    f'got {self.c1}')
        if self.c2 >= 0:
            return f'c2 must be < 0 (Theorem 1, Eq. 15), got {self.c2}'
        if self.d <= 0:
            return f'd must be > 0 (distance of the goal camera to the plane), got {self.d}'
        if len(self.n) != 3 or not all(math.isfinite(v) for v in self.n):
            return f'n must be three finite numbers, got {self.n}'
        norm = math.sqrt(sum(v * v for v in self.n))
        if norm == 0.0:
            return 'n must not be the zero vector'
        if self.n[2] <= 0:
            return (f'n[2] must be > 0: the goal camera sees the plane only for gamma in ]0, pi[ '
                    f'(Eq. 16), got n = {self.n}')
        if self.alpha_mode not in ALPHA_MODES:
            return f'alpha_mode must be one of {ALPHA_MODES}, got {self.alpha_mode!r}'
        if self.policy not in POLICIES:
            return f'policy must be one of {POLICIES}, got {self.policy!r}'
        if not 0.0 < self.min_denominator < 1.0:
            return f'min_denominator must be in ]0, 1[, got {self.min_denominator}'
        dens = _denominators(self.n, 0.0)
        usable = [s for s in SOLUTIONS if min(abs(v) for v in dens[s]) >= self.min_denominator * norm]
        if not usable:
            return (f'n = {self.n} makes the denominators of all four solutions of Eq. (10) '
                    f'vanish (n1 and n3 both near zero)')
        if self.policy in SOLUTIONS and self.policy not in usable:
            return (f'policy {self.policy!r} divides by a near-zero denominator for n = {self.n}; '
                    f'usable: {usable}')
        return None


def _denominators(n, alpha_s: float) -> dict[str, tuple[float, float]]:
    n1, n3 = n[0], n[2]
    ca, sa = math.cos(alpha_s), math.sin(alpha_s)
    den_a = n1 * ca + n3 * sa  # I, II (Eq. 10)
    den_b = n3 * ca - n1 * sa  # III, IV (Eq. 10)
    return {'I': (den_a, n3), 'II': (den_a, n1), 'III': (den_b, n1), 'IV': (den_b, n3)}


def _solve(name: str, d11: float, d13: float, d31: float, d33: float, n1: float, n3: float,
           d: float, ca: float, sa: float) -> tuple[float, float, float] | None:
    """One solution of Eq. (10) as (dt1/dt, dt3/dt, dalpha/dt); None on a zero denominator."""
    if name in ('I', 'II'):
        den_a = n1 * ca + n3 * sa
        if den_a == 0.0:
            return None
        w = (n1 * d13 - n3 * d11) / den_a  # dalpha from h11, h13
        t1 = d * (d11 * ca + d13 * sa) / den_a  # dt1 from h11, h13
        if name == 'I':
            return None if n3 == 0.0 else (t1, d * (d33 + sa * w) / n3, w)  # dt3 from h33
        return None if n1 == 0.0 else (t1, d * (d31 + ca * w) / n1, w)  # dt3 from h31
    den_b = n3 * ca - n1 * sa
    if den_b == 0.0:
        return None
    w = (n1 * d33 - n3 * d31) / den_b  # dalpha from h31, h33
    t3 = d * (d33 * ca - d31 * sa) / den_b  # dt3 from h31, h33
    if name == 'III':
        return None if n1 == 0.0 else (d * (d11 + sa * w) / n1, t3, w)  # dt1 from h11
    return None if n3 == 0.0 else (d * (d13 - ca * w) / n3, t3, w)  # dt1 from h13


def _delta(h) -> tuple[float, float, float, float]:
    # Plain floats: faster than numpy scalars here, and inf/nan propagate without warnings.
    return float(h[0, 0]) - 1.0, float(h[0, 2]), float(h[2, 0]), float(h[2, 2]) - 1.0


def solutions(h, n, d: float, alpha_s: float) -> dict[str, tuple[float, float, float] | None]:
    """The four analytic inverses of the reduced Jacobian, Eq. (10) I-IV.

    Each maps Delta h = h - vec(I) to (dt1/dt, dt3/dt, dalpha/dt) with J of Eq. (9). The
    expressions are the paper's, regrouped (the tests check them against the printed ones):
    the paper's v_y is -dt1/dt and its v_x is dt3/dt.

    Args:
        h: Euclidean homography, shape (3, 3).
        n: plane normal (n1, n2, n3); n2 is not used (the law assumes n2 = 0).
        d: distance to the plane (scale of the translation).
        alpha_s: the alpha used inside the law (0, or a measurement).

    Returns:
        Solution name -> (dt1, dt3, dalpha), or None where a denominator is exactly zero.
    """
    dh = _delta(h)
    ca, sa = math.cos(alpha_s), math.sin(alpha_s)
    return {s: _solve(s, *dh, float(n[0]), float(n[2]), d, ca, sa) for s in SOLUTIONS}


def select_solution(n, alpha_s: float, policy: str, min_denominator: float) -> tuple[str, ...]:
    """Names of the solutions the policy uses at alpha_s (empty if none is usable).

    'auto' prefers the III/IV family (covered by Theorem 1, see the module docstring), then
    I/II; within a family the one dividing by the larger of |n1|, |n3|. 'fused' returns every
    usable solution. A named solution is returned only while it is usable. Cached: with
    alpha_s = 0 the choice is the same at every update.
    """
    return _select(tuple(float(v) for v in n), float(alpha_s), policy, float(min_denominator))


@functools.lru_cache(maxsize=512)
def _select(n: tuple[float, float, float], alpha_s: float, policy: str,
            min_denominator: float) -> tuple[str, ...]:
    dens = _denominators(n, alpha_s)
    floor = min_denominator * math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    usable = [s for s in SOLUTIONS if min(abs(dens[s][0]), abs(dens[s][1])) >= floor]
    if policy == 'fused':
        return tuple(usable)
    if policy in SOLUTIONS:
        return (policy,) if policy in usable else ()
    prefer_n1 = abs(n[0]) > abs(n[2])
    order = ('III', 'IV', 'II', 'I') if prefer_n1 else ('IV', 'III', 'I', 'II')
    for s in order:
        if s in usable:
            return (s,)
    return ()


class Command(NamedTuple):
    """A saturated body twist and how it was made (a tuple: cheap on the hot path)."""

    vx: float
    vy: float
    wz: float
    solution: str  # the solution(s) used, e.g. 'IV' or 'I+II+III+IV'
    saturated: bool

    def as_array(self) -> np.ndarray:
        """(vx, vy, wz) as an array."""
        return np.array([self.vx, self.vy, self.wz])


ZERO = Command(0.0, 0.0, 0.0, 'none', False)


def law_twist(h, cfg: ControllerConfig, alpha_s: float | None = None
              ) -> tuple[tuple[float, float, float], str] | None:
    """The camera's body twist (vx, vy, wz) of Eq. (10) for H, before saturation, and its solution.

    Args:
        h: Euclidean homography goal -> current, shape (3, 3), normalized (homography.py).
        cfg: controller configuration.
        alpha_s: alpha used in the law; None takes cfg.alpha_mode.

    Returns:
        ((vx, vy, wz), solution name(s)), finite; None when no solution is usable or the
        twist is not finite.
    """
    if alpha_s is None:
        alpha_s = 0.0 if cfg.alpha_mode == 'zero' else alpha_estimate(h, cfg.n)
    n = cfg.n
    names = _select(n, float(alpha_s), cfg.policy, cfg.min_denominator)
    if not names:
        return None
    dh = _delta(h)
    ca, sa = math.cos(alpha_s), math.sin(alpha_s)
    if len(names) == 1:
        sol = _solve(names[0], *dh, n[0], n[2], cfg.d, ca, sa)
        if sol is None:
            return None
        t1, t3, w = sol
    else:
        picked = [p for p in (_solve(s, *dh, n[0], n[2], cfg.d, ca, sa) for s in names) if p is not None]
        if not picked:
            return None
        k = len(picked)
        t1 = sum(p[0] for p in picked) / k
        t3 = sum(p[1] for p in picked) / k
        w = sum(p[2] for p in picked) / k
    # Corrected Eq. (8): vx = -dt3/dt, vy = dt1/dt, wz = dalpha/dt; C = diag(c1, c1, c2).
    raw = (-cfg.c1 * t3, cfg.c1 * t1, cfg.c2 * w)
    if not (math.isfinite(raw[0]) and math.isfinite(raw[1]) and math.isfinite(raw[2])):
        return None
    return raw, '+'.join(names)


def _saturated(raw: tuple[float, float, float], solution: str, cfg: ControllerConfig) -> Command:
    vx, vy, wz = saturate_twist(raw[0], raw[1], raw[2], cfg.limits, cfg.keep_direction)
    return Command(vx, vy, wz, solution, (vx, vy, wz) != raw)


def direct_command(h, cfg: ControllerConfig, alpha_s: float | None = None) -> Command:
    """The saturated direct-homography command for H (Eq. 10 with the corrected Eq. 8).

    The camera is taken to be the base (the identity mount); mounted_command maps the twist
    of a camera mounted elsewhere first.

    Returns:
        The command; ZERO (solution 'none') when no solution is usable or the result is not
        finite, so nothing unsafe leaves this function.
    """
    law = law_twist(h, cfg, alpha_s)
    if law is None:
        return ZERO
    return _saturated(law[0], law[1], cfg)


def mounted_command(h, cfg: ControllerConfig, mount: CameraMount | None,
                    alpha_s: float | None = None) -> Command:
    """The saturated BASE command for the level camera's H, with the camera on `mount`.

    The law gives the level camera's body twist; the mount's yaw and lever arm map it to the
    base twist that moves the camera so (CameraMount.camera_twist_to_base, docs/camera-mount.md),
    and only then is it saturated: the limits are the base's. With the identity mount (or
    None) this is direct_command, bit for bit.
    """
    if mount is None or mount.is_identity:
        return direct_command(h, cfg, alpha_s)
    law = law_twist(h, cfg, alpha_s)
    if law is None:
        return ZERO
    vx, vy, wz = mount.camera_twist_to_base(law[0]).tolist()
    if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(wz)):
        return ZERO
    return _saturated((vx, vy, wz), law[1], cfg)


def homography_error(h) -> float:
    """Frobenius norm of H - I, the image-space distance to the goal."""
    a = np.asarray(h, dtype=float)
    return float(np.linalg.norm(a - np.eye(3)))


def check_homography(h, max_condition: float = 1e4, max_planar_residual: float = 0.2) -> str | None:
    """Why H must not reach the law, or None if it may.

    Rejects a wrong shape, NaN or Inf, a singular or ill-conditioned matrix, and one grossly
    inconsistent with planar motion (middle row far from [0, 1, 0], Eq. 7).
    """
    a = np.asarray(h, dtype=float)
    if a.shape != (3, 3):
        return f'homography must be 3x3, got shape {a.shape}'
    if not np.all(np.isfinite(a)):
        return 'homography contains NaN or Inf'
    sv = np.linalg.svd(a, compute_uv=False)
    if sv[-1] <= 0.0 or sv[0] / sv[-1] > max_condition:
        cond = math.inf if sv[-1] <= 0.0 else sv[0] / sv[-1]
        return f'homography is singular or ill-conditioned (condition {cond:.3g} > {max_condition:g})'
    residual = float(np.linalg.norm(a[1] / sv[1] - np.array([0.0, 1.0, 0.0])))
    if residual > max_planar_residual:
        return (f'homography is inconsistent with planar motion (middle row off [0, 1, 0] by '
                f'{residual:.3g} > {max_planar_residual:g})')
    return None


class GoalDetector:
    """Image-space goal test: ||H - I||_F below a tolerance for several consecutive updates.

    A real vehicle has no ground truth, so this is what the controller node reports.
    """

    def __init__(self, tolerance: float = 0.02, consecutive: int = 5):
        if not (math.isfinite(tolerance) and tolerance > 0):
            raise ValueError(f'goal tolerance must be finite and > 0, got {tolerance}')
        if consecutive < 1:
            raise ValueError(f'goal consecutive count must be >= 1, got {consecutive}')
        self.tolerance = tolerance
        self.consecutive = consecutive
        self._count = 0

    def update(self, h) -> bool:
        """Feed one valid H; True while the goal counts as reached."""
        if homography_error(h) < self.tolerance:
            self._count = min(self._count + 1, self.consecutive)
        else:
            self._count = 0
        return self._count >= self.consecutive

    def reset(self) -> None:
        """Forget the streak (CommandSupervisor does so after a timeout).

        A dropped H (invalid input) neither counts toward the streak nor breaks it: only valid
        homographies are fed to update(), and the watchdog's timeout bounds how long a streak
        can survive without one.
        """
        self._count = 0

    @property
    def reached(self) -> bool:
        """Whether the last updates satisfied the test."""
        return self._count >= self.consecutive
