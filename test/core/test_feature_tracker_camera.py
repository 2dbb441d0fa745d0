"""The tracker through a real camera's geometry: a distorting lens and a tilted mount.

Views are synthesized without the simulator: a level render (core.render) over a wider
canvas, seen by a camera turned about its optical centre (the image map K R K^-1, exact for a
pure rotation) and through a lens (Lens.undistort_points of each delivered pixel), all in one
cv2.remap. The truth is the level camera's analytic H (Eq. 7), which the tracker must publish
(docs/camera-mount.md).
"""

import functools
import math

import cv2
import numpy as np
import pytest

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.feature_tracker import Tracker
from dhc_ros.core.homography import euclidean_homography
from dhc_ros.core.lens import Lens
from dhc_ros.core.render import PlaneRenderer, load_texture
from dhc_ros.core.scenario import CAMERAS, CameraModel, Scenario

cv2.setNumThreads(1)
CAM = CAMERAS['tum_freiburg1']
K = CAM.K
SC = Scenario(camera=CAM)
MARGIN = 200  # px of level canvas around the image: what a tilted camera sees beyond it
LENSES = {
    'barrel': ('plumb_bob', [-0.28, 0.07, 0.0005, -0.0003, 0.0]),
    'rational': ('rational_polynomial', [-0.3, 0.1, 0.001, 0.0005, 0.0, 0.05, 0.0, 0.02]),
    'fisheye': ('equidistant', [-0.02, 0.01, -0.005, 0.001]),
}
DEG = math.pi / 180


def lens(name: str) -> Lens:
    model, d = LENSES[name]
    return Lens.from_fields(CAM.width, CAM.height, model, d, K.ravel())


@functools.cache
def wide_renderer(photo: str = 'motorcycle_left') -> PlaneRenderer:
    wide = CameraModel(CAM.fx, CAM.fy, CAM.cx + MARGIN, CAM.cy + MARGIN, CAM.width + 2 * MARGIN,
                       CAM.height + 2 * MARGIN)
    return PlaneRenderer(Scenario(camera=wide), load_texture(photo))


def camera_maps(lz: Lens | None, mount: CameraMount) -> tuple[np.ndarray, np.ndarray]:
    """remap maps: delivered pixel -> ideal pixel of the tilted camera -> wide level pixel."""
    u, v = np.meshgrid(np.arange(CAM.width, dtype=float), np.arange(CAM.height, dtype=float))
    q = np.column_stack([u.ravel(), v.ravel()])
    p = q if lz is None else lz.undistort_points(q)
    # Level optical coordinates X_L = R X (R = level_rotation): p_level ~ K_wide R K^-1 p.
    m = wide_renderer().K @ mount.level_rotation() @ np.linalg.inv(K)
    h = np.column_stack([p, np.ones(len(p))]) @ m.T
    src = h[:, :2] / h[:, 2:]
    src[~np.isfinite(src).all(axis=1)] = -1.0
    shape = (CAM.height, CAM.width)
    return src[:, 0].reshape(shape).astype(np.float32), src[:, 1].reshape(shape).astype(np.float32)


def paper_path(n: int = 20):
    s, g = np.array(SC.start), np.array(SC.goal)
    return [s + (g - s) * k / (n - 1) for k in range(n)]


def run(lz: Lens | None, mount: CameraMount, tracker_lens: Lens | None = None, level=True,
        photo='motorcycle_left'):
    """Track the paper path: (errors ||H - H_true||_F, nan when nothing published; gates)."""
    mx, my = camera_maps(lz, mount)
    r = wide_renderer(photo)

    def view(pose):
        return cv2.remap(r.render(np.asarray(pose, float), mono=True), mx, my, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    tracker = Tracker(view(SC.goal), K, lens=tracker_lens,
                      level=mount.level_rotation() if level else None)
    errors, gates = [], []
    for pose in paper_path():
        res = tracker.process(view(pose))
        gates.append(res.gate)
        truth = euclidean_homography(SC.goal, pose, SC.plane)
        errors.append(math.nan if res.H is None else float(np.linalg.norm(res.H - truth)))
    return np.array(errors), gates


@pytest.mark.parametrize('name', sorted(LENSES))
def test_accuracy_through_a_distorting_lens(name):
    lz = lens(name)
    errors, gates = run(lz, CameraMount(), tracker_lens=lz)
    assert gates == [None] * len(gates), gates
    assert np.median(errors) <= 0.01 and np.max(errors) <= 0.05, errors
    # The same frames with D ignored (the tracker before this lens support): every H is off.
    ignored, _ = run(lz, CameraMount(), tracker_lens=None)
    assert np.nanmedian(ignored) > 0.05, ignored


@pytest.mark.parametrize('mount, lens_name', [
    (CameraMount(pitch=4 * DEG), None),
    (CameraMount(pitch=10 * DEG), None),
    (CameraMount(roll=3 * DEG, pitch=10 * DEG), None),
    (CameraMount(pitch=-6 * DEG), None),
    (CameraMount(pitch=10 * DEG), 'barrel'),
    (CameraMount(roll=-2 * DEG, pitch=8 * DEG), 'fisheye'),
], ids=['pitch4', 'pitch10', 'roll3-pitch10', 'pitch-up6', 'pitch10-barrel', 'roll2-pitch8-fisheye'])
def test_a_tilted_camera_publishes_the_level_homography_and_passes_the_gates(mount, lens_name):
    lz = None if lens_name is None else lens(lens_name)
    errors, gates = run(lz, mount, tracker_lens=lz)
    assert gates == [None] * len(gates), gates
    assert np.median(errors) <= 0.01 and np.max(errors) <= 0.05, errors


@pytest.mark.parametrize('pitch', [4, 10])
def test_without_the_level_rotation_a_pitched_camera_fails_the_planar_gate(pitch):
    # The symptom: the camera's own H is not a planar motion's, and is refused.
    errors, gates = run(None, CameraMount(pitch=pitch * DEG), level=False)
    assert gates.count('max_planar_residual') >= 5, gates


def test_a_pinhole_lens_and_an_identity_mount_change_nothing_bit_for_bit():
    mx, my = camera_maps(None, CameraMount())
    r = wide_renderer()
    frames = [cv2.remap(r.render(np.asarray(p, float), mono=True), mx, my, cv2.INTER_LINEAR)
              for p in [SC.goal] + paper_path(8)]
    plain = Tracker(frames[0], K)
    zero_d = Lens.from_fields(CAM.width, CAM.height, 'plumb_bob', [0.0] * 5, K.ravel())
    with_lens = Tracker(frames[0], K, lens=zero_d, level=CameraMount().level_rotation())
    assert with_lens.lens is None and with_lens.level is None
    for f in frames[1:]:
        a, b = plain.process(f), with_lens.process(f)
        assert a.state == b.state == 'tracking'
        assert np.array_equal(a.H, b.H) and np.array_equal(a.G, b.G)
