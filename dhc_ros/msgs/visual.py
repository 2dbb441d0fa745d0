"""What RViz shows of the controller: the goal pose estimate (PoseStamped) and the plane (Marker).

Built from core/goal_estimate.GoalEstimate; the message packages are imported when a message
is built (msgs/ imports no ROS package at load time).
"""

from __future__ import annotations

import math

import numpy as np

from dhc_ros.msgs.odometry import set_yaw_quaternion
from dhc_ros.msgs.stamps import set_stamp

__all__ = ['PLANE_SIZE', 'goal_pose_msg', 'plane_marker_msg']

PLANE_SIZE = (4.0, 3.0)  # m: the marker's extent along the plane (it shows where, not how big)


def goal_pose_msg(estimate, frame_id: str, t_ns: int):
    """geometry_msgs/PoseStamped of the goal base pose in the current base frame."""
    from geometry_msgs.msg import PoseStamped

    msg = PoseStamped()
    set_stamp(msg.header.stamp, t_ns)
    msg.header.frame_id = frame_id
    msg.pose.position.x, msg.pose.position.y = float(estimate.pose[0]), float(estimate.pose[1])
    set_yaw_quaternion(msg.pose.orientation, float(estimate.pose[2]))
    return msg


def plane_marker_msg(estimate, frame_id: str, t_ns: int, namespace: str = 'dhc_plane'):
    """visualization_msgs/Marker: a thin box on the plane, its x axis along the plane's normal."""
    from visualization_msgs.msg import Marker

    m = Marker()
    set_stamp(m.header.stamp, t_ns)
    m.header.frame_id = frame_id
    m.ns, m.id, m.type, m.action = namespace, 0, Marker.CUBE, Marker.ADD
    p = np.asarray(estimate.plane_point, dtype=float)
    n = np.asarray(estimate.plane_normal, dtype=float)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in p)
    # A vertical wall: the normal's heading is the box's yaw (its x axis through the wall).
    set_yaw_quaternion(m.pose.orientation, math.atan2(float(n[1]), float(n[0])))
    m.scale.x, m.scale.y, m.scale.z = 0.02, PLANE_SIZE[0], PLANE_SIZE[1]
    m.color.r, m.color.g, m.color.b, m.color.a = 0.2, 0.6, 1.0, 0.5
    return m
