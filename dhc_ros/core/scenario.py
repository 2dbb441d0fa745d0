"""Scenarios: poses, plane and camera. The default is the paper's (Section IV, Fig. 4)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dhc_ros.core import paper
from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.homography import Plane, intrinsics_matrix, plane_in_camera

__all__ = ['CAMERAS', 'CameraModel', 'Scenario', 'paper_scenario']


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera: intrinsics and image size (pixels), no distortion."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int = 640
    height: int = 480
    name: str = ''

    @property
    def K(self) -> np.ndarray:  # noqa: N802 (the usual symbol)
        """Intrinsics matrix, shape (3, 3)."""
        return intrinsics_matrix(self.fx, self.fy, self.cx, self.cy)


# Published calibrations of real 640x480 cameras: the colour cameras of the TUM RGB-D
# benchmark (Sturm et al., IROS 2012), "Intrinsic Camera Calibration of the Kinect" table.
CAMERAS = {
    'tum_freiburg1': CameraModel(517.3, 516.5, 318.6, 255.3, 640, 480, 'tum_freiburg1'),
    'tum_freiburg2': CameraModel(520.9, 521.0, 325.1, 249.7, 640, 480, 'tum_freiburg2'),
    'tum_freiburg3': CameraModel(535.4, 539.2, 320.1, 247.6, 640, 480, 'tum_freiburg3'),
}


@dataclass(frozen=True)
class Scenario:
    """Start, goal, scene plane and camera of a positioning task.

    Attributes:
        goal: goal pose (x, y, psi).
        start: start pose (x, y, psi).
        plane_coefficients: (a, b, c) of the vertical wall a x + b y + c = 0.
        wall_center: a world point on the wall, the centre of its texture, (x, y, z).
        wall_size: (width, height) of the textured wall in metres.
        camera: the camera model.
    """

    goal: tuple[float, float, float] = paper.GOAL
    start: tuple[float, float, float] = paper.START
    plane_coefficients: tuple[float, float, float] = paper.WALL
    wall_center: tuple[float, float, float] = (6.0, 4.0, 0.0)
    wall_size: tuple[float, float] = (16.0, 12.0)
    camera: CameraModel = field(default_factory=lambda: CAMERAS['tum_freiburg1'])

    @property
    def plane(self) -> Plane:
        """The wall as a Plane."""
        a, b, c = self.plane_coefficients
        return Plane.from_coefficients(a, b, c)

    def wall_endpoints(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Ground-plane ends (x, y) of the textured wall rectangle, for plots."""
        nx, ny, _ = self.plane.normal_w
        half = self.wall_size[0] / 2.0
        cx, cy = self.wall_center[0], self.wall_center[1]
        return (cx - half * ny, cy + half * nx), (cx + half * ny, cy - half * nx)

    def goal_normal(self, mount: CameraMount | None = None) -> tuple[np.ndarray, float]:
        """True normal n (goal camera frame) and distance d of the wall at the goal pose.

        With a mount, of the level goal camera (controller_node's `n` and `d` for that
        camera_mount): its optical centre is the mount's lever arm ahead of the goal, turned
        by the mount's yaw.
        """
        if mount is None:
            return plane_in_camera(self.plane, self.goal)
        return plane_in_camera(self.plane, mount.camera_pose(self.goal))


def paper_scenario() -> Scenario:
    """The paper's scenario: goal [2, 2, 0], start [-4, -4, pi/4], wall x + y - 10 = 0.

    It gives n = [-sqrt(0.5), 0, sqrt(0.5)] and d = sqrt(18) at the goal.
    """
    return Scenario()
