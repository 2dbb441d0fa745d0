"""Poses in messages: nav_msgs/Odometry and geometry_msgs/Quaternion to planar (x, y, yaw)."""

from __future__ import annotations

import math

__all__ = ['odometry_pose', 'quaternion_yaw']


def quaternion_yaw(q) -> float:
    """Yaw (rotation about z) of a geometry_msgs/Quaternion (x, y, z, w)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def odometry_pose(msg) -> tuple[float, float, float]:
    """(x, y, yaw) of a nav_msgs/Odometry's pose (REP-103 odom, a planar base).

    Raises:
        ValueError: the pose holds NaN or Inf.
    """
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    pose = (float(p.x), float(p.y), float(quaternion_yaw(q)))
    if not all(math.isfinite(v) for v in pose):
        raise ValueError(f'odometry pose is not finite: {pose}')
    return pose
