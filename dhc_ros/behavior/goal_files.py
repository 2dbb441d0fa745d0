"""A goal image's calibration sidecar: the file beside a goal (or route key) image naming its camera.

Read by the tracker pipeline (goal files) and by the route loader (each key's calibration), so
it lives below both.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from dhc_ros.core.lens import calibration_fields

__all__ = ['GoalCalibration', 'goal_sidecar_path']


def goal_sidecar_path(image_path: str) -> str:
    """The calibration file saved beside a goal image: the same name with .yaml (goal.png -> goal.yaml)."""
    return os.path.splitext(image_path)[0] + '.yaml'


@dataclass(frozen=True)
class GoalCalibration:
    """What a goal image's sidecar file says about the camera that took it.

    The file is in camera_calibration's YAML layout (image_width, image_height, camera_matrix,
    distortion_model, distortion_coefficients; `dhc bag process --camera-info` reads it too)
    plus the image's name, its SHA-256 and where K came from.
    """

    K: np.ndarray  # noqa: N815 (the usual symbol)
    width: int
    height: int
    sha256: str
    intrinsics: str  # 'camera_info' or 'parameters'

    @classmethod
    def load(cls, path: str) -> GoalCalibration:
        """Read a sidecar file; ValueError naming the file and the field."""
        import yaml

        try:
            with open(path) as f:
                doc = yaml.safe_load(f)
            width, height, _model, _d, k, _p = calibration_fields(doc)
            return cls(k.reshape(3, 3), width, height, str(doc.get('image_sha256', '')),
                       str(doc.get('intrinsics', '')))
        except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f'goal calibration file {path!r} cannot be read (needs image_width, '
                             f'image_height and camera_matrix.data with 9 numbers): {exc}') from exc
