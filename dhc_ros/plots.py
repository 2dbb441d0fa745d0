"""Figures: the analogue of the paper's Fig. 5 (path in the world frame, psi over time)."""

from __future__ import annotations

import os

import numpy as np


def plot_run(path: str | os.PathLike, runs: dict[str, np.ndarray], goal, start, wall,
             title: str = '') -> None:
    """Write a PNG: top, the paths in the world frame with start, goal and the wall; bottom, psi(t).

    Args:
        path: output PNG file.
        runs: label -> array (K, 4) of (t, x, y, psi).
        goal, start: poses (x, y, psi), or lists of poses (a fleet's, one per run).
        wall: ((x0, y0), (x1, y1)), the ends of the textured wall on the ground.
        title: figure title.
    """
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    goals = np.atleast_2d(np.asarray(goal, dtype=float))
    starts = np.atleast_2d(np.asarray(start, dtype=float))
    fig, (ax_xy, ax_psi) = plt.subplots(2, 1, figsize=(7, 8), gridspec_kw={'height_ratios': [3, 2]})
    (wx0, wy0), (wx1, wy1) = wall
    xs = [*goals[:, 0], *starts[:, 0], wx0, wx1] + [v for r in runs.values() for v in r[:, 1]]
    ys = [*goals[:, 1], *starts[:, 1], wy0, wy1] + [v for r in runs.values() for v in r[:, 2]]
    ax_xy.plot([wx0, wx1], [wy0, wy1], 'k-', lw=4, label='textured wall (target plane)')
    for label, r in runs.items():
        ax_xy.plot(r[:, 1], r[:, 2], lw=1.5, label=label)
        ax_psi.plot(r[:, 0], r[:, 3], lw=1.2, label=label)
    for poses, name, style in ((starts, 'start', 'bs'), (goals, 'goal', 'g*')):
        for k, pose in enumerate(poses):
            ax_xy.plot(pose[0], pose[1], style, ms=12, label=name if k == 0 else None)
            ax_xy.arrow(pose[0], pose[1], 0.8 * np.cos(pose[2]), 0.8 * np.sin(pose[2]), width=0.03,
                        color=style[0])
    for k, psi in enumerate(sorted(set(goals[:, 2]))):
        ax_psi.axhline(psi, color='g', ls='--', lw=1, label='goal psi' if k == 0 else None)
    pad = 1.0
    ax_xy.set(xlabel='x_W [m]', ylabel='y_W [m]', xlim=(min(xs) - pad, max(xs) + pad),
              ylim=(min(ys) - pad, max(ys) + pad), aspect='equal')
    ax_xy.legend(loc='upper left', fontsize=8)
    ax_xy.grid(alpha=0.3)
    ax_psi.set(xlabel='t [s]', ylabel='psi [rad]')
    ax_psi.legend(fontsize=8)
    ax_psi.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    tmp = f'{path}.tmp.png'
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
