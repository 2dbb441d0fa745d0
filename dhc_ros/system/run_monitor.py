"""run_monitor: watches a closed-loop run (ground truth, tracker and controller status).

Used by `dhc demo`, `dhc bench loop` and the integration tests. It only listens: odom and
goal_pose (ground truth from the simulator), goal_reached, cmd_vel, tracker/status and
controller/status.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from std_msgs.msg import Bool

from dhc_ros.core.homography import wrap_angle
from dhc_ros.msgs.diagnostic_status import status_fields
from dhc_ros.msgs.odometry import quaternion_yaw
from dhc_ros.nodes.qos import LATCHED


@dataclass
class RunRecord:
    """What the monitor saw, in arrival order (times are monotonic seconds of this process)."""

    poses: list = field(default_factory=list)  # (t, x, y, psi)
    cmds: list = field(default_factory=list)  # (t, vx, vy, wz)
    goal: tuple | None = None
    goal_reached: bool = False
    tracker: dict = field(default_factory=dict)
    tracker_history: list = field(default_factory=list)  # (t, fields)
    controller: dict = field(default_factory=dict)


class RunMonitor(Node):
    """Collects ground truth and status of a closed-loop run."""

    def __init__(self, stamped_cmd: bool = False, **kwargs):
        super().__init__('run_monitor', **kwargs)
        self.rec = RunRecord()
        self._t0 = time.monotonic()
        self.create_subscription(Odometry, 'odom', self._on_odom, 10)
        self.create_subscription(PoseStamped, 'goal_pose', self._on_goal_pose, LATCHED)
        self.create_subscription(Bool, 'goal_reached', self._on_goal_reached, 10)
        self.create_subscription(TwistStamped if stamped_cmd else Twist, 'cmd_vel', self._on_cmd, 10)
        self.create_subscription(DiagnosticArray, 'tracker/status', self._on_tracker, 10)
        self.create_subscription(DiagnosticArray, 'controller/status', self._on_controller, 10)

    def now(self) -> float:
        """Seconds since the monitor started."""
        return time.monotonic() - self._t0

    def _on_odom(self, msg: Odometry) -> None:
        p = msg.pose.pose
        self.rec.poses.append((self.now(), p.position.x, p.position.y, quaternion_yaw(p.orientation)))

    def _on_goal_pose(self, msg: PoseStamped) -> None:
        p = msg.pose
        self.rec.goal = (p.position.x, p.position.y, quaternion_yaw(p.orientation))

    def _on_goal_reached(self, msg: Bool) -> None:
        self.rec.goal_reached = bool(msg.data)

    def _on_cmd(self, msg) -> None:
        t = msg.twist if isinstance(msg, TwistStamped) else msg
        self.rec.cmds.append((self.now(), t.linear.x, t.linear.y, t.angular.z))

    def _on_tracker(self, msg: DiagnosticArray) -> None:
        self.rec.tracker = status_fields(msg)
        self.rec.tracker_history.append((self.now(), self.rec.tracker))

    def _on_controller(self, msg: DiagnosticArray) -> None:
        self.rec.controller = status_fields(msg)

    # -- derived figures ----------------------------------------------------------------
    @property
    def pose(self) -> np.ndarray | None:
        """Latest ground-truth pose (x, y, psi)."""
        return np.array(self.rec.poses[-1][1:]) if self.rec.poses else None

    def error(self) -> np.ndarray | None:
        """(dx, dy, dpsi) of the latest pose from the goal, or None before both are known."""
        if self.pose is None or self.rec.goal is None:
            return None
        e = self.pose - np.array(self.rec.goal)
        e[2] = wrap_angle(e[2])
        return e

    def distance(self) -> float:
        """Euclidean norm of (dx, dy, dpsi): the paper's arrival criterion (l_e = 0.05)."""
        e = self.error()
        return math.inf if e is None else float(np.linalg.norm(e))

    def moved_since(self, t_from: float) -> float:
        """Distance in (x, y, psi) between the pose at t_from and the latest pose."""
        pts = [p for p in self.rec.poses if p[0] >= t_from]
        if len(pts) < 2:
            return 0.0
        d = np.array(pts[-1][1:]) - np.array(pts[0][1:])
        d[2] = wrap_angle(d[2])
        return float(np.linalg.norm(d))
