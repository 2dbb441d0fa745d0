"""The decomposition baseline C_H of Section IV-C: decompose H, then a position-based law.

OpenCV's decomposeHomographyMat (Malis & Vargas, the standard analytic decomposition; Ma et
al. Section 5.3.3 is equivalent) returns up to four (R, t/d, n) with H = R + (t/d) n^T, in the
same convention as homography.py (verified by the tests). Two solutions put the plane behind
the goal camera (n3 <= 0, so its optical-axis point would have negative depth) and are dropped;
of the other two the one whose normal is closest to the known normal is kept, as the paper
suggests ("by e.g. estimating the real normal vector", [12]).

For some exactly planar H (middle row [0, 1, 0] to within rounding, as a fit of noise-free
points gives) OpenCV returns NaN for all four solutions; then the SVD construction of Ma et
al., Algorithm 5.2, is used instead. Non-finite solutions are never picked.

The law uses the same gains, d and saturation as the direct law, and is its Cartesian twin:
with alpha = atan2(R13, R11) and t = d (t/d), u = (-c1 t3, c1 t1, c2 alpha). The direct law
gives the same command to first order in the distance to the goal, not exactly: far from the
goal the two differ at second order (29 % at the paper's start pose), so their noise-free paths
differ too (measured by experiments/equivalence.py, docs/experiments.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from dhc_ros.core.control import ZERO, Command, ControllerConfig
from dhc_ros.core.vehicle import saturate_twist

__all__ = ['Decomposition', 'decompose', 'decomposition_command']

_EYE = np.eye(3)


@dataclass(frozen=True)
class Decomposition:
    """One physically plausible solution of the decomposition.

    Attributes:
        R: rotation goal -> current, shape (3, 3).
        t_over_d: translation scaled by 1/d, shape (3,).
        n: plane normal in the goal camera frame, shape (3,).
        alpha: yaw about the camera y axis read from R (alpha = psi_cur - psi_goal).
    """

    R: np.ndarray
    t_over_d: np.ndarray
    n: np.ndarray
    alpha: float


def decompose(h, n_known) -> Decomposition | None:
    """Decompose a Euclidean homography and pick the solution that matches n_known.

    Args:
        h: Euclidean homography goal -> current, shape (3, 3).
        n_known: the known (estimated) plane normal, shape (3,).

    Returns:
        The chosen solution, or None if OpenCV returns no solution with the plane in front.
    """
    a = np.asarray(h, dtype=float)
    if a.shape != (3, 3):
        raise ValueError(f'homography must have shape (3, 3), got {a.shape}')
    nk = np.asarray(n_known, dtype=float)
    _, rots, ts, normals = cv2.decomposeHomographyMat(a, _EYE)
    best = _pick(rots, ts, normals, nk)
    if best is None and np.all(np.isfinite(a)):
        sols = _decompose_svd(a)
        best = _pick([s[0] for s in sols], [s[1] for s in sols], [s[2] for s in sols], nk)
    if best is None:
        return None
    rot, t, n = best
    return Decomposition(rot, t, n, math.atan2(rot[0, 2], rot[0, 0]))


def _pick(rots, ts, normals, nk: np.ndarray):
    """The solution with the plane in front (n3 > 0) whose normal is nearest nk, or None.

    A NaN normal compares false everywhere, so it is never picked; the chosen solution is
    checked for finiteness once (cheap on the hot path of the benchmark and experiments).
    """
    best, best_score = None, -math.inf
    for i, n in enumerate(normals):
        n = n.ravel()
        if not n[2] > 0.0:  # plane behind the goal camera (negative depth), or NaN
            continue
        score = float(n @ nk)
        if score > best_score:
            best, best_score = i, score
    if best is None:
        return None
    rot, t, n = rots[best], np.ravel(ts[best]), np.ravel(normals[best])
    if not (np.isfinite(rot).all() and np.isfinite(t).all()):
        return None
    return rot, t, n


def _decompose_svd(h: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The four (R, t/d, n) of Ma et al., Algorithm 5.2 (SVD of H^T H), for H with sigma_2 = 1."""
    sv = np.linalg.svd(h, compute_uv=False)
    if sv[1] <= 0.0:
        return []
    h = h / sv[1]
    w, v = np.linalg.eigh(h.T @ h)  # ascending: sigma_3^2 <= sigma_2^2 = 1 <= sigma_1^2
    s3, s1 = w[0], w[2]
    v1, v2, v3 = v[:, 2], v[:, 1], v[:, 0]
    if s1 - s3 < 1e-12:  # no translation: H is a rotation, the normal is unobservable
        u, _, vt = np.linalg.svd(h)
        return [(u @ vt, np.zeros(3), n) for n in (np.array([0.0, 0.0, 1.0]),)]
    a, b = math.sqrt(max(1.0 - s3, 0.0)), math.sqrt(max(s1 - 1.0, 0.0))
    out = []
    for u in ((a * v1 + b * v3), (a * v1 - b * v3)):
        u = u / math.sqrt(s1 - s3)
        big_u = np.column_stack([v2, u, np.cross(v2, u)])
        hv2, hu = h @ v2, h @ u
        big_w = np.column_stack([hv2, hu, np.cross(hv2, hu)])
        rot = big_w @ big_u.T
        n = np.cross(v2, u)
        t = (h - rot) @ n
        out += [(rot, t, n), (rot, -t, -n)]
    return out


def decomposition_command(h, cfg: ControllerConfig) -> Command:
    """The saturated C_H command: decomposition, then u = (-c1 t3, c1 t1, c2 alpha).

    Returns ZERO when the decomposition has no plausible solution or gives non-finite values.
    """
    sol = decompose(h, cfg.n)
    if sol is None:
        return ZERO
    t1, t3 = cfg.d * sol.t_over_d[0], cfg.d * sol.t_over_d[2]
    raw = (-cfg.c1 * t3, cfg.c1 * t1, cfg.c2 * sol.alpha)
    if not all(math.isfinite(v) for v in raw):
        return ZERO
    vx, vy, wz = saturate_twist(*raw, cfg.limits, cfg.keep_direction)
    return Command(vx, vy, wz, 'C_H', (vx, vy, wz) != raw)
