"""Poses in messages: nav_msgs/Odometry and geometry_msgs/Quaternion to planar (x, y, yaw)."""

from __future__ import annotations

import math

__all__ = ['odometry_pose', 'quaternion_from_matrix', 'quaternion_yaw', 'set_yaw_quaternion']


def set_yaw_quaternion(q, yaw: float) -> None:
    """Write the rotation by yaw about z into a geometry_msgs/Quaternion."""
    q.x = q.y = 0.0
    q.z, q.w = math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def quaternion_from_matrix(r) -> tuple[float, float, float, float]:
    """(x, y, z, w), w >= 0, of a rotation matrix (3, 3) (Shepperd's method: stable for any angle)."""
    m = [[float(r[i][j]) for j in range(3)] for i in range(3)]
    tr = m[0][0] + m[1][1] + m[2][2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = ((m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s, 0.25 * s)
    else:
        i = max(range(3), key=lambda k: m[k][k])
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i][i] - m[j][j] - m[k][k])
        v = [0.0, 0.0, 0.0]
        v[i] = 0.25 * s
        v[j] = (m[j][i] + m[i][j]) / s
        v[k] = (m[k][i] + m[i][k]) / s
        q = (v[0], v[1], v[2], (m[k][j] - m[j][k]) / s)
    return q if q[3] >= 0.0 else tuple(-c for c in q)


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
