"""A goal image's calibration sidecar: the file beside a goal (or route key) image naming its camera.

Read by the tracker pipeline (goal files) and by the route loader (each key's calibration), so
it lives below both.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass

import numpy as np

from dhc_ros.core.lens import calibration_fields

__all__ = ['GoalCalibration', 'calibration_text', 'goal_sidecar_path']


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


def calibration_text(image_name: str, image_bytes: bytes, k, width: int, height: int, intrinsics: str,
                     lens=None) -> str:
    """The sidecar of an encoded goal (or route key) image: GoalCalibration's file, as text.

    k: the camera matrix (3, 3) at the image's size; lens: its core.lens.Lens when it distorts
    (None or a pinhole lens: no distortion fields); intrinsics: where k came from
    ('camera_info' or 'parameters'). The image's SHA-256 is recorded, so that a sidecar left
    beside another image is refused when loaded.
    """
    import yaml

    doc = {
        'image': os.path.basename(image_name),
        'image_sha256': hashlib.sha256(image_bytes).hexdigest(),
        'image_width': int(width),
        'image_height': int(height),
        'intrinsics': intrinsics,
        'camera_matrix': {'rows': 3, 'cols': 3, 'data': [float(v) for v in np.asarray(k).reshape(-1)]},
    }
    if lens is not None and not lens.is_pinhole:
        d = [float(v) for v in np.asarray(lens.D, dtype=float).reshape(-1)]
        doc['distortion_model'] = lens.model
        doc['distortion_coefficients'] = {'rows': 1, 'cols': len(d), 'data': d}
    return ('# dhc_ros goal calibration: the camera that took the goal image beside this file\n'
            + yaml.safe_dump(doc, sort_keys=False))
