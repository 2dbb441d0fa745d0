"""A camera rigidly mounted on the base: its pose in base_link and what it does to H and twists.

Conventions (docs/camera-mount.md derives them; test/core/test_camera_mount.py checks them):
- The mount is the camera BODY frame (REP-103: x forward, y left, z up) in base_link, given as
  static_transform_publisher takes it: translation (x, y, z) in metres, then rotation applied
  as yaw about z, then pitch about y, then roll about x: R_base_body = Rz(yaw) Ry(pitch) Rx(roll).
  Positive pitch looks down.
- The optical frame (x right, y down, z forward) follows the body frame with the usual fixed
  rotation: v_body = R_BODY_OPTICAL v_optical.
- The LEVEL camera is the camera with the mount's roll and pitch taken out: the same optical
  centre, its body frame yawed by the mount's yaw only (R_base_level = Rz(yaw)). The law and its
  planar-motion gates hold for the level camera: H_level = R H R^T, with R = level_rotation()
  mapping actual optical coordinates to level optical coordinates, and n_level = R n.
- The law commands the level camera's body twist (vx, vy, yaw rate). The base realizes it
  exactly through camera_twist_to_base (the rigid-body lever arm, omega x r, and the yaw).
All zeros is the identity mount: the camera at the base's origin looking along its x axis.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ['R_BODY_OPTICAL', 'CameraMount', 'rot_x', 'rot_y', 'rot_z']

# Columns: the optical x (right), y (down), z (forward) axes in body coordinates.
R_BODY_OPTICAL = np.array([[0.0, 0.0, 1.0],
                           [-1.0, 0.0, 0.0],
                           [0.0, -1.0, 0.0]])


def rot_x(a: float) -> np.ndarray:
    """Rotation by a radians about x, shape (3, 3)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Rotation by a radians about y, shape (3, 3)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """Rotation by a radians about z, shape (3, 3)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class CameraMount:
    """The camera body frame in base_link: (x, y, z) in metres, (roll, pitch, yaw) in radians."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0

    def __post_init__(self):
        for name in ('x', 'y', 'z', 'roll', 'pitch', 'yaw'):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f'camera_mount {name} must be finite, got {getattr(self, name)}')

    @classmethod
    def from_sequence(cls, values: Sequence[float]) -> CameraMount:
        """From [x, y, z, roll, pitch, yaw] (the camera_mount parameter)."""
        v = [float(a) for a in values]
        if len(v) != 6:
            raise ValueError(f'camera_mount must be [x, y, z, roll, pitch, yaw], got {list(values)}')
        return cls(*v)

    @property
    def is_identity(self) -> bool:
        """All zeros: the camera at the base's origin, level, looking along x."""
        return (self.x, self.y, self.z, self.roll, self.pitch, self.yaw) == (0.0,) * 6

    @property
    def translation(self) -> np.ndarray:
        """The optical centre in base_link, shape (3,)."""
        return np.array([self.x, self.y, self.z])

    def rotation_body(self) -> np.ndarray:
        """R_base_body = Rz(yaw) Ry(pitch) Rx(roll): camera body axes in base_link, shape (3, 3)."""
        return rot_z(self.yaw) @ rot_y(self.pitch) @ rot_x(self.roll)

    def rotation_optical(self) -> np.ndarray:
        """R_base_optical: the optical axes in base_link, shape (3, 3)."""
        return self.rotation_body() @ R_BODY_OPTICAL

    def level_rotation(self) -> np.ndarray:
        """R mapping actual optical coordinates to the level camera's optical coordinates, (3, 3).

        R = R_BODY_OPTICAL^T Ry(pitch) Rx(roll) R_BODY_OPTICAL: the tilt, seen in optical axes.
        """
        return R_BODY_OPTICAL.T @ rot_y(self.pitch) @ rot_x(self.roll) @ R_BODY_OPTICAL

    def level_homography(self, h: np.ndarray) -> np.ndarray:
        """H of the level camera from H of the mounted one: R H R^T (both goal -> current)."""
        r = self.level_rotation()
        return r @ np.asarray(h, dtype=float) @ r.T

    def level_normal(self, n: Sequence[float]) -> np.ndarray:
        """The plane normal in the level camera's optical frame from the mounted camera's."""
        return self.level_rotation() @ np.asarray(n, dtype=float)

    def base_twist_to_camera(self, twist: Sequence[float]) -> np.ndarray:
        """The level camera's body twist (vx, vy, wz) when the base moves with `twist`."""
        vx, vy, wz = (float(v) for v in twist)
        # Velocity of the optical centre in base_link: v + omega x r (planar: omega = wz e_z).
        # Python floats throughout: a twist past the float limit gives inf (refused downstream),
        # not a numpy overflow warning in the node's log.
        ux, uy = vx - wz * self.y, vy + wz * self.x
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([c * ux + s * uy, -s * ux + c * uy, wz])

    def camera_twist_to_base(self, twist: Sequence[float]) -> np.ndarray:
        """The base twist that moves the level camera with body twist `twist` (exact inverse)."""
        vx_c, vy_c, wz = (float(v) for v in twist)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        ux, uy = c * vx_c - s * vy_c, s * vx_c + c * vy_c  # Python floats, as above
        return np.array([ux + wz * self.y, uy - wz * self.x, wz])

    def camera_pose(self, base_pose: Sequence[float]) -> np.ndarray:
        """The level camera's planar pose (x, y, psi) in the world for the base at (x, y, psi).

        The optical centre is the base pose plus the mount's (x, y) turned by the base's yaw;
        the level camera looks along the base's x axis turned by the mount's yaw. (The
        mount's z only sets the camera's height, which the planar law does not see.)
        """
        bx, by, psi = (float(v) for v in base_pose)
        c, s = math.cos(psi), math.sin(psi)
        return np.array([bx + c * self.x - s * self.y, by + s * self.x + c * self.y, psi + self.yaw])

    def base_pose(self, camera_pose: Sequence[float]) -> np.ndarray:
        """The base pose (x, y, psi) whose level camera is at camera_pose (camera_pose's inverse)."""
        cx, cy, psi_c = (float(v) for v in camera_pose)
        psi = psi_c - self.yaw
        c, s = math.cos(psi), math.sin(psi)
        return np.array([cx - c * self.x + s * self.y, cy - s * self.x - c * self.y, psi])
