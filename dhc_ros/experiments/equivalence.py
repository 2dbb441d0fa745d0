"""Why C_D and C_H differ with no noise (the paper: "absolutely equal"), measured.

Section IV-C says that without noise both controllers "behave absolutely equally". They do
not: with exact n and no pixel noise their paths differ. Two measurements say where the
difference comes from (docs/experiments.md, "C_D and C_H without noise"):

- noise_free_paths: the compete scenario with exact n and no noise, C_D with alpha_s = 0 (the
  law of Table II), C_D with alpha_s = alpha (measured) and C_H, each with the default
  saturation and with none; the largest distance between the paths at equal times.
- command_gap_near_goal: at poses on the segment from the goal to the start, scaled by s, the
  relative difference |u_D - u_H| / |u_H| of the unsaturated commands from the exact H. Eq.
  (10) inverts the Jacobian (9) of H at the goal and applies it to the finite Delta h, while
  C_H reads (t, alpha) exactly from the decomposition: the two commands agree to first order
  in the distance to the goal and differ at second order, so the gap shrinks in proportion
  to s.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from dhc_ros.core.control import ControllerConfig, direct_command
from dhc_ros.core.decomposition import decomposition_command
from dhc_ros.core.homography import plane_in_camera, relative_pose
from dhc_ros.core.scenario import Scenario
from dhc_ros.core.vehicle import Limits
from dhc_ros.experiments.feature_loop import FeatureCamera, FeatureLoopOptions, LawSpec, simulate

__all__ = ['NO_SATURATION', 'SCALES', 'command_gap_near_goal', 'noise_free_paths', 'path_gap']

# Limits so large that no command of the scenario reaches them.
NO_SATURATION = Limits(1e6, 1e6, 1e6)
# The scale factors s of command_gap_near_goal.
SCALES = (1.0, 0.3, 0.1, 0.03, 0.01)
_DIRECT_LAWS = ('direct', 'direct_alpha0')


def path_gap(a: dict, b: dict) -> dict:
    """Largest |delta (x, y)| and |delta psi| of two traces (Trace.arrays) at equal times."""
    ta, tb = a['t'], b['t']
    k = 0
    while k < min(len(ta), len(tb)) and ta[k] == tb[k]:
        k += 1
    dp = a['poses'][:k] - b['poses'][:k]
    dpsi = (dp[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
    return {'max_dxy_m': float(np.hypot(dp[:, 0], dp[:, 1]).max()) if k else 0.0,
            'max_dpsi_rad': float(np.abs(dpsi).max()) if k else 0.0, 'compared_steps': k}


def noise_free_paths(camera: FeatureCamera, settings: FeatureLoopOptions) -> list[dict]:
    """C_D (alpha_s = 0 and alpha_s = alpha) against C_H, exact n and d, no pixel noise.

    Returns one entry per (saturation, direct law): its arrival, C_H's, and the path gap.
    """
    sc = camera.scenario
    n, d = sc.goal_normal()
    settings = dataclasses.replace(settings, feature_factors=None)  # no noise of any kind
    out = []
    for saturated in (True, False):
        s = settings if saturated else dataclasses.replace(settings, limits=NO_SATURATION)
        laws = _DIRECT_LAWS + ('decomposition',)
        outs = simulate(camera, [LawSpec(law, record=True) for law in laws], np.asarray(n), (0.0, 0.0),
                        np.random.default_rng(0), s, d_hat=d)
        traces = {law: o.trace.arrays() for law, o in zip(laws, outs, strict=True)}
        for law, o in zip(_DIRECT_LAWS, outs, strict=False):
            out.append({'saturation': saturated, 'direct_law': law,
                        'direct_end': o.end, 'direct_time_s': o.time,
                        'ch_end': outs[-1].end, 'ch_time_s': outs[-1].time,
                        **path_gap(traces[law], traces['decomposition'])})
    return out


def command_gap_near_goal(scenario: Scenario, scales=SCALES) -> list[dict]:
    """|u_D - u_H| / |u_H| of the unsaturated commands from the exact H at goal + s (start - goal)."""
    goal, start = np.asarray(scenario.goal, dtype=float), np.asarray(scenario.start, dtype=float)
    n, d = plane_in_camera(scenario.plane, scenario.goal)
    cfg = ControllerConfig(n=tuple(float(v) for v in n), d=d, limits=NO_SATURATION)
    out = []
    for s in scales:
        pose = goal + s * (start - goal)
        rot, t = relative_pose(goal, pose)
        h = rot + np.outer(t, np.asarray(n) / d)  # Eq. (3)
        alpha = float(pose[2] - goal[2])
        ch = decomposition_command(h, cfg)
        u_h = np.array([ch.vx, ch.vy, ch.wz])
        row = {'scale': s, 'ch_command': u_h.tolist()}
        for law, a_s in (('direct', 0.0), ('direct_alpha0', alpha)):
            c = direct_command(h, cfg, alpha_s=a_s)
            u = np.array([c.vx, c.vy, c.wz])
            row[f'{law}_command'] = u.tolist()
            row[f'{law}_relative_gap'] = float(np.linalg.norm(u - u_h) / np.linalg.norm(u_h))
        out.append(row)
    return out
