"""odometry: planar (x, y, yaw) from nav_msgs/Odometry, refused when not finite."""

import math

import numpy as np
import pytest
from geometry_msgs.msg import Quaternion
from nav_msgs.msg import Odometry

from dhc_ros.msgs.odometry import odometry_pose, quaternion_yaw


@pytest.mark.parametrize('yaw', [0.0, 0.3, -1.2, math.pi - 1e-9, -math.pi + 1e-9])
def test_yaw_of_a_rotation_about_z(yaw):
    q = Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    assert quaternion_yaw(q) == pytest.approx(yaw, abs=1e-12)


def test_odometry_pose_reads_position_and_yaw():
    msg = Odometry()
    msg.pose.pose.position.x, msg.pose.pose.position.y = 1.5, -2.0
    msg.pose.pose.orientation = Quaternion(z=math.sin(0.25), w=math.cos(0.25))
    assert odometry_pose(msg) == pytest.approx((1.5, -2.0, 0.5))


def test_a_pose_that_is_not_finite_is_refused():
    msg = Odometry()
    msg.pose.pose.position.x = math.nan
    with pytest.raises(ValueError, match='not finite'):
        odometry_pose(msg)


def _matrix(x, y, z, w):
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_quaternion_from_matrix_round_trips_any_rotation():
    from dhc_ros.msgs.odometry import quaternion_from_matrix

    rng = np.random.default_rng(2)
    # The half-turns (trace -1) take every branch of the method; then random rotations.
    mats = [np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]
    for _ in range(200):
        q, r = np.linalg.qr(rng.normal(size=(3, 3)))
        q = q @ np.diag(np.sign(np.diag(r)))
        mats.append(q if np.linalg.det(q) > 0 else -q)
    for m in mats:
        x, y, z, w = quaternion_from_matrix(m)
        assert w >= 0 and abs(x * x + y * y + z * z + w * w - 1.0) < 1e-12
        np.testing.assert_allclose(_matrix(x, y, z, w), m, atol=1e-12)
