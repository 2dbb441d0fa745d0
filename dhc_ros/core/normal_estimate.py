"""Online estimate of the plane normal n (and, with odometry, of d) from the received homographies.

The derivation is in docs/normal-estimation.md; test/core/test_normal_estimate.py checks it
numerically. In short, for planar motion in front of a vertical plane (n2 = 0, R about the
camera y axis, t in the x-z plane, Eq. 7) the homography's x-z block is

    A = [[h11, h13], [h31, h33]] = R2(alpha) + tau n^T,   tau = t / d,  n = (cos g, sin g),

and the vector v = (-sin g, cos g) orthogonal to n satisfies A v = R2 v, so |A v| = 1:

    f(g) = v^T (A^T A - I) v = p + b . w = 0,   w = (cos 2g, sin 2g),            (N1)

with p = (M11 + M33) / 2, b = ((M33 - M11) / 2, -M13), M = A^T A - I. One frame gives one
line p + b . w = 0 in the plane of w; it cuts the unit circle at the two normals the
decomposition of H cannot tell apart (Malis & Vargas). The true w lies on the line of every
frame; the false one moves with the camera's position. So the frames' lines, fitted together
by linear least squares (N2), meet at the true w once the camera has translated (not along
the normal: rotation in place changes nothing, since M depends only on the camera's position
in the goal frame, docs (N3)).

Near the goal H tends to a rotation, M to 0 and a frame carries no information on n: such
frames (parallax ||H^T H - I||_F below min_parallax) are not used, so the estimate freezes.

d: H gives the camera's position in the goal frame in units of d, c = -R^T t / d (N4); the
odometry gives its metric displacement. d is the least-squares ratio of the metric to the
unit-d positions (a 2D similarity: the goal and odometry frames differ by a rotation and an
offset, N5).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

__all__ = [
    'EstimatorConfig',
    'NormalEstimate',
    'NormalEstimator',
    'camera_position',
    'camera_positions',
    'false_normal',
    'frame_line',
]

# Odometry frames nearer than this (m) to the last kept one are not kept for the d fit.
_KEEP_STEP = 0.01
# Grid over theta = 2 gamma for the minima of J, and the largest Newton step (rad).
_GRID = 720
_STEP_MAX = 0.05


@dataclass(frozen=True)
class EstimatorConfig:
    """When the estimate counts as trustworthy, and when it freezes.

    Attributes:
        min_frames: fewest frames with parallax before the estimate may be trusted.
        max_std_deg: the estimate is trusted only while its angular standard deviation (the
            worst direction of the fit's covariance, docs (N2)) is below this, degrees.
        min_parallax: frames with ||H^T H - I||_F below this (H close to a rotation, e.g.
            near the goal) are not used: the estimate freezes.
        min_ambiguity_ratio: the decomposition's second normal (the other minimum of the fit's
            cost J, N2) must cost this many times more than the best one, (J2 - J1) / J1: the
            view has changed enough to tell them apart. A ratio, not a chi-square test: the
            noise's variance differs between the two candidates, and with many frames of one
            view a chi-square test would resolve the ambiguity from that difference alone.
        min_n3: an estimate with n3 below this is refused (the goal camera looks along the
            plane; the law's Eq. (10) denominators may vanish).
        residual_floor: the residual standard deviation used for the covariance is at least
            this (units of f in N1), so that a few noise-free frames do not claim certainty.
        min_displacement: d is estimated only once the odometry has moved the camera this far
            from the first frame with odometry, metres.
        max_d_rel_std: d is trusted only while its relative standard deviation is below this.
        window: frames kept for the d fit (the n fit keeps sums over all frames).
    """

    min_frames: int = 10
    max_std_deg: float = 2.0
    min_parallax: float = 0.05
    min_ambiguity_ratio: float = 10.0
    min_n3: float = 0.05
    residual_floor: float = 1e-4
    min_displacement: float = 0.5
    max_d_rel_std: float = 0.05
    window: int = 2000

    def __post_init__(self):
        for name in ('max_std_deg', 'min_parallax', 'min_ambiguity_ratio', 'min_n3', 'residual_floor',
                     'min_displacement', 'max_d_rel_std'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be finite and > 0, got {v}')
        if self.min_frames < 3:
            raise ValueError(f'min_frames must be >= 3 (the fit has 2 unknowns), got {self.min_frames}')
        if self.window < 2:
            raise ValueError(f'window must be >= 2, got {self.window}')


@dataclass(frozen=True)
class NormalEstimate:
    """The estimate after an update.

    Attributes:
        n: unit normal (n1, 0, n3) in the goal camera frame, n3 >= 0; None before any fit.
        n_std_deg: angular standard deviation of n (worst direction of the covariance), deg;
            inf before the fit is determined.
        trustworthy: whether the law may use n (see NormalEstimator.update).
        d: distance goal camera -> plane in metres (odometry only), or None.
        d_rel_std: relative standard deviation of d (inf without d).
        d_trustworthy: whether the law may use d.
        frames: frames used by the n fit.
        frozen: the last H had too little parallax and was not used.
        reason: why the estimate is not trustworthy ('' when it is).
        ambiguity_ratio: (J2 - J1) / J1 of the fit's two minima (inf with one minimum).
    """

    n: tuple[float, float, float] | None
    n_std_deg: float
    trustworthy: bool
    d: float | None
    d_rel_std: float
    d_trustworthy: bool
    frames: int
    frozen: bool
    reason: str
    ambiguity_ratio: float = math.inf


def _circ(a: float, b: float) -> float:
    """Distance of two angles on the circle, in [0, pi]."""
    return abs((a - b + math.pi) % (2.0 * math.pi) - math.pi)


def _block(h) -> np.ndarray:
    a = np.asarray(h, dtype=float)
    if a.shape != (3, 3):
        raise ValueError(f'homography must have shape (3, 3), got {a.shape}')
    if not np.all(np.isfinite(a)):
        raise ValueError('homography must be finite')
    return np.array([[a[0, 0], a[0, 2]], [a[2, 0], a[2, 2]]])


def frame_line(h) -> tuple[float, np.ndarray, float]:
    """One frame's constraint (N1): p, b with p + b . w = 0, and its parallax ||A^T A - I||_F.

    Args:
        h: Euclidean homography goal -> current (normalized, Lemma 5.18), shape (3, 3).
    """
    a = _block(h)
    m = a.T @ a - np.eye(2)
    p = 0.5 * (m[0, 0] + m[1, 1])
    b = np.array([0.5 * (m[1, 1] - m[0, 0]), -m[0, 1]])
    return float(p), b, float(np.linalg.norm(m))


def false_normal(n, c, d: float) -> np.ndarray:
    """The decomposition's second normal for a camera at c (goal frame, x-z plane), docs (N3).

    n' is parallel to 2 d c / |c|^2 - n; returned with unit length and n'3 >= 0 (the sign of
    a normal in the x-z plane is fixed by the plane being in front of the goal camera).
    """
    n2 = np.array([n[0], n[2]], dtype=float)
    c = np.asarray(c, dtype=float)
    v = 2.0 * d * c / float(c @ c) - n2
    v = v / np.linalg.norm(v)
    if v[1] < 0:
        v = -v
    return np.array([v[0], 0.0, v[1]])


def camera_position(h, n) -> np.ndarray | None:
    """The current camera's position in the goal frame's x-z plane in units of d (N4).

    With v orthogonal to n, R2 v = A v (N1) fixes R2; tau = (A - R2) n and c = -R2^T tau.
    None when |A v| is too far from 1 for R2 to exist (H inconsistent with n).
    """
    c = camera_positions(_block(h)[None], n)[0]
    return None if not np.all(np.isfinite(c)) else c


def camera_positions(blocks: np.ndarray, n) -> np.ndarray:
    """Camera positions (N4) for a stack of x-z blocks A, shape (K, 2, 2) -> (K, 2).

    Rows are NaN where |A v| is outside ]0.5, 2[ (no rotation R2 fits).
    """
    n2 = np.array([n[0], n[2]], dtype=float)
    n2 = n2 / np.linalg.norm(n2)
    v = np.array([-n2[1], n2[0]])
    av = blocks @ v  # (K, 2)
    norm = np.linalg.norm(av, axis=1)
    ok = (norm > 0.5) & (norm < 2.0)
    av = av / np.where(ok, norm, 1.0)[:, None]
    # R2 = [[cos, sin], [-sin, cos]] maps v to av: cos = v . av, sin = v x av (z-component).
    ca = v[0] * av[:, 0] + v[1] * av[:, 1]
    sa = v[0] * av[:, 1] - v[1] * av[:, 0]
    sa = -sa  # R2 rotates by -angle in this layout: [[c, s], [-s, c]] v = av
    r2 = np.stack([np.stack([ca, sa], axis=1), np.stack([-sa, ca], axis=1)], axis=1)  # (K, 2, 2)
    tau = (blocks - r2) @ n2  # (K, 2)
    c = -np.einsum('kji,kj->ki', r2, tau)  # -R2^T tau
    c[~ok] = np.nan
    return c


class NormalEstimator:
    """Estimates n (and d with odometry) from the homographies the controller accepts.

    ROS-free: CommandSupervisor feeds it every valid H with its time, and optionally the
    odometry pose of the base at that time.
    """

    def __init__(self, config: EstimatorConfig | None = None):
        self.config = config or EstimatorConfig()
        self.reset()

    def reset(self) -> None:
        """Forget every frame."""
        self._sbb = np.zeros((2, 2))
        self._sbp = np.zeros(2)
        self._spp = 0.0
        self._k = 0
        # Frames with odometry for the d fit: x-z blocks of H and the base's (x, y).
        self._blocks: deque = deque(maxlen=self.config.window)
        self._xy: deque = deque(maxlen=self.config.window)
        self._first_xy: np.ndarray | None = None
        self._last_xy: np.ndarray | None = None
        self.last_ns: int | None = None
        self._locked: float | None = None  # theta = 2 gamma once the ambiguity was resolved
        self.estimate = NormalEstimate(None, math.inf, False, None, math.inf, False, 0, False,
                                       'no homography yet')

    def update(self, h, t_ns: int, odom=None) -> NormalEstimate:
        """Add one homography (and the base's odometry pose at its time); the new estimate.

        Args:
            h: Euclidean homography goal -> current, shape (3, 3), normalized (middle singular
                value 1, positive depth) as the controller receives it.
            t_ns: its time, nanoseconds.
            odom: optional (x, y, yaw) of the base in the odometry frame at t_ns; the camera is
                taken to be at the base origin (its displacement is the base's).

        Returns:
            The estimate. `trustworthy` is True only with at least min_frames frames of
            parallax, the decomposition's false normal excluded (min_ambiguity_ratio), an
            angular std below max_std_deg and n3 above min_n3.
        """
        cfg = self.config
        p, b, parallax = frame_line(h)
        o = None
        if odom is not None:
            o = np.asarray(odom, dtype=float)
            if o.shape != (3,) or not np.all(np.isfinite(o)):
                raise ValueError(f'odometry pose must be three finite numbers (x, y, yaw), got {odom!r}')
        self.last_ns = int(t_ns)
        frozen = parallax < cfg.min_parallax
        if not frozen:
            self._sbb += np.outer(b, b)
            self._sbp += b * p
            self._spp += p * p
            self._k += 1
        if o is not None:
            # Frames closer than _KEEP_STEP to the last kept one add nothing but work.
            if not frozen and (self._last_xy is None
                               or np.linalg.norm(o[:2] - self._last_xy) >= _KEEP_STEP):
                self._last_xy = o[:2].copy()
                self._blocks.append(_block(h))
                self._xy.append(o[:2].copy())
                if self._first_xy is None:
                    self._first_xy = o[:2].copy()
        self.estimate = self._solve(frozen)
        return self.estimate

    def _cost(self, theta):
        """J(theta) = sum_k (p_k + b_k . w(theta))^2 and its first two derivatives (N2)."""
        c, s_ = np.cos(theta), np.sin(theta)
        sbb, sbp = self._sbb, self._sbp
        j = self._spp + 2.0 * (sbp[0] * c + sbp[1] * s_) + sbb[0, 0] * c * c \
            + 2.0 * sbb[0, 1] * c * s_ + sbb[1, 1] * s_ * s_
        # With w' = (-s, c) and w'' = -w: J' = 2 g . w' and J'' = 2 (w'^T Sbb w' - g . w),
        # g = sbp + Sbb w.
        gx, gy = sbp[0] + sbb[0, 0] * c + sbb[0, 1] * s_, sbp[1] + sbb[0, 1] * c + sbb[1, 1] * s_
        j1 = 2.0 * (-gx * s_ + gy * c)
        j2 = 2.0 * (sbb[0, 0] * s_ * s_ - 2.0 * sbb[0, 1] * s_ * c + sbb[1, 1] * c * c - (gx * c + gy * s_))
        return j, j1, j2

    def _minima(self) -> list[tuple[float, float, float]]:
        """The local minima (theta, J, J'') of J on the circle, best first.

        J is a trigonometric polynomial of degree 2 in theta = 2 gamma: at most two minima, the
        true normal and the decomposition's false one (docs N2). Grid, then Newton.
        """
        grid = np.linspace(0.0, 2.0 * math.pi, _GRID, endpoint=False)
        j = self._cost(grid)[0]
        idx = np.nonzero((j <= np.roll(j, 1)) & (j < np.roll(j, -1)))[0]
        out = []
        for i in idx:
            th = float(grid[i])
            for _ in range(20):
                _, d1, d2 = self._cost(th)
                if d2 <= 0.0:
                    break
                step = d1 / d2
                th -= max(min(step, _STEP_MAX), -_STEP_MAX)
                if abs(step) < 1e-12:
                    break
            jv, _, d2 = self._cost(th)
            out.append((th % (2.0 * math.pi), float(jv), float(d2)))
        out.sort(key=lambda m: m[1])
        return out

    def _solve(self, frozen: bool) -> NormalEstimate:
        cfg = self.config
        k = self._k
        if k < 2:
            return NormalEstimate(None, math.inf, False, None, math.inf, False, k, frozen,
                                  f'{k} frames with parallax (need {cfg.min_frames})')
        minima = self._minima()
        if not minima:  # pragma: no cover (J is continuous on a circle: it has a minimum)
            return NormalEstimate(None, math.inf, False, None, math.inf, False, k, frozen, 'no fit')
        best = 0
        if self._locked is not None:
            # Resolved once: follow the minimum nearest the resolved one (no jump to the other).
            best = min(range(len(minima)), key=lambda i: _circ(minima[i][0], self._locked))
        th, j1, curv = minima[best]
        other = [m for i, m in enumerate(minima) if i != best]
        g = 0.5 * th  # gamma in [0, pi[
        n = (math.cos(g), 0.0, math.sin(g))
        # Residual variance of f (N1), floored; Gauss-Newton: var(theta) = 2 s^2 / J''.
        s2 = max(j1 / max(k - 1, 1), cfg.residual_floor ** 2)
        std_deg = math.degrees(0.5 * math.sqrt(2.0 * s2 / curv)) if curv > 0 else math.inf
        floor = k * s2
        ratio = math.inf if not other else (other[0][1] - j1) / max(j1, floor)
        ambiguous = self._locked is None and ratio < cfg.min_ambiguity_ratio
        if ambiguous:
            # Two normals still fit: the estimate is at least as uncertain as half their
            # separation. Close candidates (near the normal line) are then usable as they are.
            sep_deg = math.degrees(0.5 * _circ(th, other[0][0]))
            std_deg = max(std_deg, 0.5 * sep_deg)
        reason = ''
        if k < cfg.min_frames:
            reason = f'{k} frames with parallax (need {cfg.min_frames})'
        elif ambiguous and std_deg > cfg.max_std_deg:
            g2 = math.degrees(0.5 * other[0][0])
            reason = (f'two normals fit (gamma {math.degrees(g):.1f} and {g2:.1f} deg, cost ratio '
                      f'{ratio:.3g} < {cfg.min_ambiguity_ratio:g}): translate to change the view')
        elif std_deg > cfg.max_std_deg:
            reason = f'angular std {std_deg:.3g} deg > {cfg.max_std_deg:g}: more parallax needed'
        elif n[2] < cfg.min_n3:
            reason = f'n3 = {n[2]:.3g} < {cfg.min_n3:g}: the plane would be seen edge-on'
        if not reason:
            self._locked = th
        ok = not reason
        d, d_rel, d_ok = self._solve_d(n) if ok else (None, math.inf, False)
        return NormalEstimate(n, std_deg, ok, d, d_rel, d_ok, k, frozen, reason, ratio)

    def _solve_d(self, n) -> tuple[float | None, float, bool]:
        """The distance d from the odometry (N5): the scale of the similarity odom (x, y) ~ d Q c + t.

        Both the goal frame and the odometry frame are fixed, so the camera's positions c_k
        (units of d, N4) and its odometry positions p_k differ by one rotation Q, one offset
        and the scale d. In complex numbers, with centred z_p and z_c:
        d e^(i theta) = sum z_p conj(z_c) / sum |z_c|^2.
        """
        cfg = self.config
        if self._first_xy is None or len(self._xy) < cfg.min_frames:
            return None, math.inf, False
        xy = np.array(self._xy)
        if float(np.max(np.linalg.norm(xy - self._first_xy, axis=1))) < cfg.min_displacement:
            return None, math.inf, False
        c = camera_positions(np.array(self._blocks), n)
        ok = np.all(np.isfinite(c), axis=1)
        if np.count_nonzero(ok) < cfg.min_frames:
            return None, math.inf, False
        zp = xy[ok, 0] + 1j * xy[ok, 1]
        zc = c[ok, 0] + 1j * c[ok, 1]
        zp, zc = zp - zp.mean(), zc - zc.mean()
        sxx = float(np.sum(np.abs(zc) ** 2))
        if sxx <= 0.0:
            return None, math.inf, False
        q = complex(np.sum(zp * np.conj(zc))) / sxx
        d = abs(q)
        if not (math.isfinite(d) and d > 0):
            return None, math.inf, False
        res = zp - q * zc
        # Two real residuals per frame, four parameters (scale, angle, offset).
        dof = max(2 * zp.size - 4, 1)
        rel = math.sqrt(float(np.sum(np.abs(res) ** 2)) / dof / sxx) / d
        return d, rel, rel <= cfg.max_d_rel_std
