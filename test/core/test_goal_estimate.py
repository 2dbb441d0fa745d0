"""goal_estimate: the goal pose and the plane from H, n, d match the true geometry (docs/goal-estimate.md)."""

import math

import numpy as np
import pytest

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.goal_estimate import estimate_goal
from dhc_ros.core.homography import euclidean_homography, plane_in_camera
from dhc_ros.core.scenario import paper_scenario

SC = paper_scenario()
MOUNTS = [CameraMount(), CameraMount(0.2, 0.0, 0.3, 0.0, 0.0, 0.0),
          CameraMount(0.1, -0.15, 0.2, 0.0, 0.0, 0.4)]


def truth(goal, current):
    """The goal base pose in the current base frame."""
    dx, dy = goal[0] - current[0], goal[1] - current[1]
    c, s = math.cos(current[2]), math.sin(current[2])
    yaw = math.atan2(math.sin(goal[2] - current[2]), math.cos(goal[2] - current[2]))
    return np.array([c * dx + s * dy, -s * dx + c * dy, yaw])


@pytest.mark.parametrize('mount', MOUNTS, ids=['identity', 'lever', 'lever+yaw'])
def test_goal_pose_and_plane_match_the_true_geometry(mount):
    rng = np.random.default_rng(4)
    goal = np.array(SC.goal)
    cam_goal = mount.camera_pose(goal)
    n, d = plane_in_camera(SC.plane, cam_goal)
    for _ in range(50):
        current = goal + rng.uniform([-3.0, -3.0, -0.6], [0.5, 0.5, 0.6])
        h = euclidean_homography(cam_goal, mount.camera_pose(current), SC.plane)
        est = estimate_goal(h, n, d, mount)
        np.testing.assert_allclose(est.pose, truth(goal, current), atol=1e-6)
        # The plane: the point is on the wall and the normal is the wall's, both in the base frame.
        c, s = math.cos(current[2]), math.sin(current[2])
        world = np.array([current[0] + c * est.plane_point[0] - s * est.plane_point[1],
                          current[1] + s * est.plane_point[0] + c * est.plane_point[1]])
        a, b, cc = SC.plane_coefficients
        assert abs(a * world[0] + b * world[1] + cc) / math.hypot(a, b) < 1e-6
        normal_w = np.array([c * est.plane_normal[0] - s * est.plane_normal[1],
                             s * est.plane_normal[0] + c * est.plane_normal[1]])
        assert abs(abs(normal_w @ np.array([a, b]) / math.hypot(a, b)) - 1.0) < 1e-9
        assert abs(est.plane_normal[2]) < 1e-9  # a vertical wall


def test_the_identity_homography_puts_the_goal_at_the_base():
    est = estimate_goal(np.eye(3), SC.goal_normal()[0], SC.goal_normal()[1])
    np.testing.assert_allclose(est.pose, [0.0, 0.0, 0.0], atol=1e-12)
