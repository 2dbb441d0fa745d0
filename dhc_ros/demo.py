"""Drive the vehicle of the paper's scenario to the goal and print what the controller commands.

This version closes the loop on the kinematic model with analytic homographies (the law alone,
no images, no DDS): every 1/30 s the true H of the current pose goes through the direct law
with saturation, and the vehicle integrates the command.
"""

from __future__ import annotations

import argparse
import math


def _pose(text: str) -> tuple[float, float, float]:
    try:
        vals = tuple(float(v) for v in text.split(','))
    except ValueError:
        raise argparse.ArgumentTypeError(f'pose must be x,y,psi (numbers), got {text!r}') from None
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f'pose must be three finite numbers x,y,psi, got {text!r}')
    return vals


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `dhc demo`."""
    parser.add_argument('--start', type=_pose, default=None, metavar='X,Y,PSI',
                        help='start pose (default: the paper\'s -4,-4,0.785)')
    parser.add_argument('--c1', type=float, default=-0.5, help='translation gain (< 0)')
    parser.add_argument('--c2', type=float, default=-0.5, help='rotation gain (< 0)')
    parser.add_argument('--policy', default='auto', help='solution of Eq. (10): auto, fused, I..IV')
    parser.add_argument('--t-max', type=float, default=90.0, help='time limit (s)')
    parser.add_argument('--every', type=float, default=1.0, help='print a line every this many seconds')


def run(args: argparse.Namespace) -> int:
    """Run the demo; exit status 0 only if the goal was reached."""
    import numpy as np

    from dhc_ros.core.control import ControllerConfig
    from dhc_ros.core.loop import L_E, run_analytic
    from dhc_ros.core.scenario import paper_scenario

    sc = paper_scenario()
    n, d = sc.goal_normal()
    cfg = ControllerConfig(c1=args.c1, c2=args.c2, n=tuple(n), d=d, policy=args.policy)
    start = args.start or sc.start
    dt = 1.0 / 30.0
    res = run_analytic(sc.goal, start, sc.plane, cfg, dt=dt, t_max=args.t_max)
    print(f'paper scenario: goal {sc.goal}, start {tuple(round(v, 3) for v in start)}, '
          f'wall {sc.plane_coefficients}; n = {np.round(n, 4)}, d = {d:.4f}')
    print(f'{"t [s]":>6} {"x":>7} {"y":>7} {"psi":>7} {"vx":>7} {"vy":>7} {"wz":>7}')
    stride = max(1, int(round(args.every / dt)))
    for k in range(0, len(res.commands), stride):
        (x, y, psi), (vx, vy, wz) = res.poses[k], res.commands[k]
        print(f'{k * dt:6.2f} {x:7.3f} {y:7.3f} {psi:7.3f} {vx:7.3f} {vy:7.3f} {wz:7.3f}')
    e = res.final_error
    verdict = 'reached' if res.reached else 'NOT reached'
    print(f'goal {verdict} after {res.time:.2f} s: error x {e[0]:+.4f}, y {e[1]:+.4f}, '
          f'psi {e[2]:+.4f} (tolerance {L_E})')
    return 0 if res.reached else 1
