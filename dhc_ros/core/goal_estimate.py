"""Where the goal is, seen from the base: the goal pose and the plane from H, n and d.

Nothing here drives the vehicle (the law stays direct, Eq. 10); these are for the user to see
in RViz. docs/goal-estimate.md derives them; test/core/test_goal_estimate.py checks them
against the true poses.

With X_cur = R X_goal + t (Eq. 1) for the level cameras, the goal camera's optical centre seen
from the current one is t = d (t/d), and its heading is -alpha (alpha = psi_cur - psi_goal,
Eq. 7). In the current level camera's planar frame (x forward = optical z, y left = -optical
x) the goal camera is at (t_z, -t_x) with yaw -alpha; the mount then maps cameras to bases.
The plane n^T X_goal = d (Eq. 2) is (R n)^T X_cur = d + (R n)^T t in the current camera.
"""

from __future__ import annotations

import math

import numpy as np

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.decomposition import decompose

__all__ = ['GoalEstimate', 'estimate_goal']

# Optical (x right, y down, z forward) -> body (x forward, y left, z up).
_OPTICAL_TO_BODY = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


class GoalEstimate:
    """The goal base pose (x, y, yaw) and the plane (a point, the unit normal) in the current base frame."""

    __slots__ = ('pose', 'plane_point', 'plane_normal')

    def __init__(self, pose: np.ndarray, plane_point: np.ndarray, plane_normal: np.ndarray):
        self.pose, self.plane_point, self.plane_normal = pose, plane_point, plane_normal


def estimate_goal(h, n, d: float, mount: CameraMount | None = None) -> GoalEstimate | None:
    """The goal and the plane in the base frame, from the level camera's H, n and d; None if H gives none.

    The decomposition's solution is the one whose normal is nearest n (decomposition.decompose).
    """
    mount = mount or CameraMount()
    sol = decompose(h, n)
    if sol is None:
        return None
    t = float(d) * sol.t_over_d
    camera = mount.camera_pose((0.0, 0.0, 0.0))  # the current level camera in the current base
    c, s = math.cos(camera[2]), math.sin(camera[2])
    gx, gy = float(t[2]), -float(t[0])  # the goal camera in the current camera's planar frame
    goal_camera = (camera[0] + c * gx - s * gy, camera[1] + s * gx + c * gy, camera[2] - sol.alpha)
    pose = mount.base_pose(goal_camera)
    pose[2] = math.atan2(math.sin(pose[2]), math.cos(pose[2]))
    n_cur = sol.R @ (np.asarray(n, dtype=float) / np.linalg.norm(n))
    d_cur = float(d) + float(n_cur @ t)  # d: the distance to the plane, whatever n's length
    # The plane's point nearest the camera, then camera -> base: the mount's yaw and lever arm.
    yaw = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    to_base = yaw @ _OPTICAL_TO_BODY
    point = to_base @ (d_cur * n_cur) + np.asarray(mount.translation, dtype=float)
    return GoalEstimate(pose, point, to_base @ n_cur)
