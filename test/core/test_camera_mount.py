"""The camera mount's conventions, checked numerically (docs/camera-mount.md)."""

import math

import numpy as np
import pytest

from dhc_ros.core.camera_mount import R_BODY_OPTICAL, CameraMount

RNG = np.random.default_rng(3)


def test_optical_axes_in_the_body_frame():
    # optical z (forward) = body x, optical x (right) = -body y, optical y (down) = -body z
    np.testing.assert_array_equal(R_BODY_OPTICAL @ [0, 0, 1], [1, 0, 0])
    np.testing.assert_array_equal(R_BODY_OPTICAL @ [1, 0, 0], [0, -1, 0])
    np.testing.assert_array_equal(R_BODY_OPTICAL @ [0, 1, 0], [0, 0, -1])


def test_positive_pitch_looks_down_and_yaw_turns_left():
    down = CameraMount(pitch=0.2).rotation_optical() @ [0, 0, 1]
    assert down[2] < 0 and down[0] > 0
    left = CameraMount(yaw=0.2).rotation_optical() @ [0, 0, 1]
    assert left[1] > 0


def test_rotation_order_is_yaw_then_pitch_then_roll():
    m = CameraMount(roll=0.1, pitch=0.2, yaw=0.3)
    c, s = math.cos, math.sin
    # tf2's RPY matrix, written out.
    r, p, y = 0.1, 0.2, 0.3
    expected = np.array([
        [c(y) * c(p), c(y) * s(p) * s(r) - s(y) * c(r), c(y) * s(p) * c(r) + s(y) * s(r)],
        [s(y) * c(p), s(y) * s(p) * s(r) + c(y) * c(r), s(y) * s(p) * c(r) - c(y) * s(r)],
        [-s(p), c(p) * s(r), c(p) * c(r)]])
    np.testing.assert_allclose(m.rotation_body(), expected, atol=1e-15)


def test_level_homography_is_the_level_cameras_euclidean_homography():
    m = CameraMount(0.3, -0.1, 0.5, roll=0.05, pitch=0.17, yaw=0.0)
    r = m.level_rotation()
    # A planar scene and a motion in the MOUNTED camera's optical frame.
    rot = m.level_rotation().T @ np.array([[math.cos(0.3), 0, math.sin(0.3)], [0, 1, 0],
                                           [-math.sin(0.3), 0, math.cos(0.3)]]) @ m.level_rotation()
    t = RNG.normal(size=3)
    n = m.level_rotation().T @ np.array([-math.sqrt(0.5), 0.0, math.sqrt(0.5)])
    d = 4.0
    h = rot + np.outer(t, n) / d
    h_level = m.level_homography(h)
    # Built directly in the level frame: R_L = r R r^T, t_L = r t, n_L = r n.
    np.testing.assert_allclose(h_level, r @ rot @ r.T + np.outer(r @ t, r @ n) / d, atol=1e-12)
    # Planar motion of the level camera: the middle row is [0, 1, 0] up to the translation term.
    np.testing.assert_allclose(m.level_normal(n), [-math.sqrt(0.5), 0.0, math.sqrt(0.5)], atol=1e-12)


@pytest.mark.parametrize('mount', [CameraMount(), CameraMount(0.4, 0.1, 0.3, 0.0, 0.1, 0.3),
                                   CameraMount(-0.2, 0.25, 0.0, 0.0, 0.0, -1.2)])
def test_twist_maps_are_inverse_and_follow_the_lever_arm(mount):
    for _ in range(20):
        cam = RNG.normal(size=3)
        np.testing.assert_allclose(mount.base_twist_to_camera(mount.camera_twist_to_base(cam)), cam,
                                   atol=1e-12)
    # A pure yaw of the base moves an offset camera sideways: v = omega x r.
    w = 0.5
    v = mount.base_twist_to_camera([0.0, 0.0, w])
    r_xy = np.array([mount.x, mount.y])
    assert np.linalg.norm(v[:2]) == pytest.approx(abs(w) * np.linalg.norm(r_xy))
    assert v[2] == w


def test_the_identity_mount_changes_nothing():
    m = CameraMount.from_sequence([0.0] * 6)
    assert m.is_identity
    h = RNG.normal(size=(3, 3))
    np.testing.assert_array_equal(m.level_homography(h), h)
    np.testing.assert_array_equal(m.camera_twist_to_base([0.1, 0.2, 0.3]), [0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match='camera_mount'):
        CameraMount.from_sequence([0.0] * 5)
