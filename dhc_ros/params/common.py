"""Parameters that several nodes declare with one meaning, so one `/**` section sets them all."""

from __future__ import annotations

from dhc_ros.params.table import Param

__all__ = ['CAMERA_MOUNT']

CAMERA_MOUNT = Param(
    'camera_mount', (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    'camera body frame (REP-103) in base_link: [x, y, z, roll, pitch, yaw] (m, rad), as '
    'static_transform_publisher takes it (yaw, then pitch, then roll; positive pitch looks down); '
    'all zeros: at the base origin, level, looking along x', -100.0, 100.0, length=6, read_only=True)
