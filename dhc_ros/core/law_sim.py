"""Closed loop on the kinematic model with analytic homographies (no images).

This is the reference loop for the law alone: H comes from the true poses (Eq. 7), so what it
shows is the behaviour of Eq. (10) with saturation, not of the vision.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.control import Command, ControllerConfig, direct_command, mounted_command
from dhc_ros.core.homography import Plane, euclidean_homography, wrap_angle
from dhc_ros.core.paper import L_E
from dhc_ros.core.vehicle import integrate_twist

__all__ = ['LoopResult', 'pose_error', 'run_analytic']

def pose_error(pose, goal) -> np.ndarray:
    """(dx, dy, dpsi) of a pose from the goal, dpsi wrapped to [-pi, pi)."""
    e = np.asarray(pose, dtype=float) - np.asarray(goal, dtype=float)
    e[2] = wrap_angle(e[2])
    return e


@dataclass(frozen=True)
class LoopResult:
    """Outcome of one closed-loop run.

    Attributes:
        reached: whether |pose - goal| < tolerance happened before t_max.
        time: time of arrival (s), or t_max.
        poses: (K, 3) poses at each control step, start included.
        commands: (K - 1, 3) commands applied.
        final_error: (dx, dy, dpsi) from the goal at the end of the run.
    """

    reached: bool
    time: float
    poses: np.ndarray
    commands: np.ndarray
    final_error: np.ndarray


def run_analytic(goal, start, plane: Plane, cfg: ControllerConfig, *, dt: float = 1.0 / 30.0,
                 t_max: float = 60.0, tolerance: float = L_E,
                 law: Callable[[np.ndarray, ControllerConfig], Command] | None = None,
                 mount: CameraMount | None = None) -> LoopResult:
    """Drive the kinematic vehicle from start to goal with H computed from the true poses.

    Args:
        goal, start: poses (x, y, psi) of the base.
        plane: the scene plane.
        cfg: controller configuration (its n and d may differ from the truth on purpose).
        dt: control period; the command is held over it (exact integration).
        t_max: time limit in seconds.
        tolerance: arrival radius on (x, y, psi) of the base.
        law: H, cfg -> base Command; the direct law by default, mounted_command with a mount.
        mount: the camera's mount: H is then the level camera's (between its poses at the
            base's goal and current poses, CameraMount.camera_pose), as tracker_node
            publishes it. None: the camera is the base.
    """
    if law is None:
        law = direct_command if mount is None else (lambda h, c: mounted_command(h, c, mount))
    if mount is not None:
        cam_goal = mount.camera_pose(goal)
    pose = np.asarray(start, dtype=float)
    poses, cmds = [pose], []
    steps = int(round(t_max / dt))
    for k in range(steps + 1):
        err = pose_error(pose, goal)
        if np.linalg.norm(err) < tolerance or k == steps:
            return LoopResult(bool(np.linalg.norm(err) < tolerance), k * dt, np.array(poses),
                              np.array(cmds).reshape(-1, 3), err)
        if mount is None:
            h = euclidean_homography(goal, pose, plane)
        else:
            h = euclidean_homography(cam_goal, mount.camera_pose(pose), plane)
        u = law(h, cfg).as_array()
        pose = integrate_twist(pose, u, dt)
        poses.append(pose)
        cmds.append(u)
    raise AssertionError('unreachable: the loop returns at k == steps')
