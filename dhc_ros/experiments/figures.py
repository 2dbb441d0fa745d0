"""Figures: the analogue of the paper's Fig. 5 (paths in the world frame, psi over time).

One drawing for every figure of that kind: `dhc demo` (one run, or a fleet's runs) and
`dhc experiments` (C_D against C_H in one shared-noise run, with two more panels) both call
draw_fig5. matplotlib's object API only (no pyplot): no global state, safe in any thread.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ['draw_fig5', 'new_figure', 'save_whole', 'write_route_figure', 'write_run_figure']


def new_figure(size: tuple[float, float]):
    """A matplotlib Figure drawn by Agg through savefig (matplotlib is imported only here)."""
    from matplotlib.figure import Figure

    return Figure(figsize=size, dpi=110, layout='constrained')


def save_whole(fig, path: str | os.PathLike) -> None:
    """Save a figure as PNG through a temporary file beside it: a reader never sees half."""
    tmp = f'{path}.tmp.png'
    fig.savefig(tmp)
    os.replace(tmp, path)


def draw_fig5(ax_xy, ax_psi, runs: dict, starts, goals, wall, styles: dict | None = None) -> None:
    """Draw the paths on ax_xy and psi (degrees) over time on ax_psi.

    Args:
        runs: label -> (t, poses): times (K,) in seconds and poses (K, 3) of (x, y, psi).
        starts, goals: a pose (x, y, psi) or poses (one per run of a fleet).
        wall: ((x0, y0), (x1, y1)), the ends of the textured wall on the ground.
        styles: label -> matplotlib line keywords (default: matplotlib's colour cycle).
    """
    styles = styles or {}
    goals = np.atleast_2d(np.asarray(goals, dtype=float))
    starts = np.atleast_2d(np.asarray(starts, dtype=float))
    (wx0, wy0), (wx1, wy1) = wall
    ax_xy.plot([wx0, wx1], [wy0, wy1], color='0.3', lw=4, label='textured wall (target plane)')
    for label, (t, poses) in runs.items():
        poses = np.asarray(poses, dtype=float)
        ax_xy.plot(poses[:, 0], poses[:, 1], label=label, **styles.get(label, {'lw': 1.5}))
        ax_psi.plot(t, np.degrees(poses[:, 2]), label=label, **styles.get(label, {'lw': 1.2}))
    for poses, name, style in ((starts, 'start', 'bs'), (goals, 'goal', 'g*')):
        for k, pose in enumerate(poses):
            ax_xy.plot(pose[0], pose[1], style, ms=12, label=name if k == 0 else None)
            ax_xy.arrow(pose[0], pose[1], 0.8 * np.cos(pose[2]), 0.8 * np.sin(pose[2]), width=0.03,
                        color=style[0])
    for k, psi in enumerate(sorted(set(goals[:, 2]))):
        ax_psi.axhline(np.degrees(psi), color='g', ls='--', lw=1, label='goal psi' if k == 0 else None)
    xs = [*goals[:, 0], *starts[:, 0], wx0, wx1] + [v for _, p in runs.values() for v in np.asarray(p)[:, 0]]
    ys = [*goals[:, 1], *starts[:, 1], wy0, wy1] + [v for _, p in runs.values() for v in np.asarray(p)[:, 1]]
    pad = 1.0
    ax_xy.set(xlabel='x_W [m]', ylabel='y_W [m]', xlim=(min(xs) - pad, max(xs) + pad),
              ylim=(min(ys) - pad, max(ys) + pad), aspect='equal')
    ax_xy.legend(loc='upper left', fontsize=8)
    ax_xy.grid(alpha=0.3)
    ax_psi.set(xlabel='t [s]', ylabel='psi [deg]')
    ax_psi.legend(fontsize=8)
    ax_psi.grid(alpha=0.3)


def write_run_figure(path: str | os.PathLike, runs: dict[str, np.ndarray], goal, start, wall,
                     title: str = '') -> None:
    """Write the Fig. 5 PNG of closed-loop runs (`dhc demo`).

    Args:
        path: output PNG file, written whole or not at all.
        runs: label -> array (K, 4) of (t, x, y, psi).
        goal, start: poses (x, y, psi), or lists of poses (a fleet's, one per run).
        wall: ((x0, y0), (x1, y1)), the ends of the textured wall on the ground.
        title: figure title.
    """
    fig = new_figure((7, 8))
    ax_xy, ax_psi = fig.subplots(2, 1, height_ratios=[3, 2])
    draw_fig5(ax_xy, ax_psi, {k: (r[:, 0], r[:, 1:4]) for k, r in runs.items()}, start, goal, wall)
    if title:
        fig.suptitle(title)
    save_whole(fig, path)


def write_route_figure(path: str | os.PathLike, keys, runs: dict[str, np.ndarray], walls,
                       title: str = '') -> None:
    """Write the PNG of a taught route and its repeats (`dhc demo --route`, `dhc experiments route`).

    Args:
        path: output PNG file, written whole or not at all.
        keys: the route's key poses (N, 3), in route order: the taught path joins them.
        runs: label -> array (K, 3) of the repeated ground-truth poses (x, y, psi).
        walls: ((x0, y0), (x1, y1)) of each wall on the ground.
        title: figure title.
    """
    keys = np.asarray(keys, dtype=float).reshape(-1, 3)
    fig = new_figure((7, 7))
    ax = fig.subplots()
    for k, ((x0, y0), (x1, y1)) in enumerate(walls):
        ax.plot([x0, x1], [y0, y1], color='0.3', lw=4, label='walls' if k == 0 else None)
    ax.plot(keys[:, 0], keys[:, 1], color='k', lw=1, ls='--', label='taught path')
    ax.quiver(keys[:, 0], keys[:, 1], np.cos(keys[:, 2]), np.sin(keys[:, 2]), color='k', width=0.004,
              scale=25, label=f'{len(keys)} keys (camera heading)')
    for label, poses in runs.items():
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        ax.plot(poses[:, 0], poses[:, 1], lw=1.5, label=label)
    ax.set(xlabel='x_W [m]', ylabel='y_W [m]', aspect='equal', title=title)
    ax.legend(loc='best', fontsize=8)
    ax.grid(alpha=0.3)
    save_whole(fig, path)
