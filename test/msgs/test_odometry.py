"""odometry: planar (x, y, yaw) from nav_msgs/Odometry, refused when not finite."""

import math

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
