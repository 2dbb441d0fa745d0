"""controller_node's data path on the kinematic vehicle with analytic homographies, to goal_reached.

core.law_sim.run_analytic closes the loop on the law alone and stops within l_e of the goal
(the paper's arrival). A user waits for something else: the controller's `goal_reached`, its
goal test on the measured H (||H - I||_F < goal_tolerance for goal_consecutive frames), after
which stop_at_goal holds the base still. run_supervised closes the same loop through the
CommandSupervisor that controller_node runs (the convergence law, the goal test, the ramps), at
the camera's rate, without images or DDS: what `dhc demo` measures on an ideal camera and base.
`dhc demo --law-only` prints it; the convergence tests assert on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dhc_ros.behavior.supervisor import CommandSupervisor
from dhc_ros.core.homography import Plane, euclidean_homography, wrap_angle
from dhc_ros.core.paper import L_E
from dhc_ros.core.vehicle import integrate_twist

__all__ = ['SupervisedRun', 'run_supervised']

_NS = 1_000_000_000


@dataclass(frozen=True)
class SupervisedRun:
    """One run: times (s, None if never), the poses (x, y, psi) per step and the commands."""

    t_le: float | None  # first step within l_e of the goal (pose error norm, the paper's arrival)
    t_goal: float | None  # first step at which the supervisor reported goal_reached
    poses: np.ndarray  # shape (steps + 1, 3)
    commands: np.ndarray  # shape (steps, 3), what the supervisor published (0 when nothing)


def run_supervised(sup: CommandSupervisor, goal, start, plane: Plane, *, dt: float = 1.0 / 30.0,
                   t_max: float = 40.0, after_goal: float = 0.0) -> SupervisedRun:
    """Drive from start until goal_reached (+ after_goal s) or t_max, one analytic H per step.

    Args:
        sup: the controller's supervisor, configured (and active) as the node would run it.
        goal, start: base poses (x, y, psi); H is the camera's between them (camera = base).
        plane: the scene plane.
        dt: the camera's period: one H per step, the command held over it (exact integration).
        t_max: time limit (s).
        after_goal: keep driving this long after goal_reached (to see what stop_at_goal does).
    """
    pose = np.asarray(start, dtype=float)
    g = np.asarray(goal, dtype=float)
    t_le = t_goal = None
    poses, cmds = [pose], []
    for k in range(int(round(t_max / dt))):
        t = k * dt
        e = pose - g
        e[2] = wrap_angle(float(e[2]))
        if t_le is None and np.linalg.norm(e) < L_E:
            t_le = t
        if t_goal is not None and t >= t_goal + after_goal:
            break
        up = sup.on_homography(euclidean_homography(goal, pose, plane), round(t * _NS))
        if up.goal_reached and t_goal is None:
            t_goal = t
        u = (0.0, 0.0, 0.0) if up.command is None else (up.command.vx, up.command.vy, up.command.wz)
        cmds.append(u)
        pose = integrate_twist(pose, u, dt)
        poses.append(pose)
    return SupervisedRun(t_le, t_goal, np.array(poses), np.array(cmds).reshape(-1, 3))
