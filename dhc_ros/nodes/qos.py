"""The package's one latched QoS profile, shared by every publisher and subscriber of latched topics.

Latched like /tf_static: reliable, transient-local, depth 1. The goal image and the goal pose
are published once (by sim_node, or by a bag); transient-local durability makes the publisher
keep its last sample and hand it to every subscriber that joins later (a tracker started
after the simulator, a monitor, a recorder). Both sides must use it: a volatile subscription
gets no earlier sample, and a transient-local one does not match a volatile publisher.

The camera streams use rclpy's qos_profile_sensor_data (best effort, keep last 5), as ROS
drivers do.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ['LATCHED']

LATCHED = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
