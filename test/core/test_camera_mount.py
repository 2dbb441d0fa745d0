"""The camera mount's conventions, checked numerically (docs/camera-mount.md)."""

import math

import numpy as np
import pytest

from dhc_ros.core.camera_mount import R_BODY_OPTICAL, CameraMount
from dhc_ros.core.control import ControllerConfig, direct_command, law_twist, mounted_command
from dhc_ros.core.homography import euclidean_homography, plane_in_camera, wrap_angle
from dhc_ros.core.law_sim import run_analytic
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.core.vehicle import Limits, integrate_twist, saturate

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


# -- planar poses, the law through the mount, and the closed loop (docs/camera-mount.md) ------

MOUNTS = [CameraMount(0.3, 0.1, 0.4, 0.0, 0.17, 0.3), CameraMount(-0.5, 0.2, 0.0, 0.0, 0.0, -0.4),
          CameraMount(1.0)]


@pytest.mark.parametrize('mount', MOUNTS)
def test_camera_pose_is_the_rigid_mount_and_the_twist_map_its_derivative(mount):

    for _ in range(10):
        base = RNG.normal(size=3)
        np.testing.assert_allclose(mount.base_pose(mount.camera_pose(base)), base, atol=1e-12)
        twist = RNG.normal(size=3)
        # The camera pose moves with the body twist base_twist_to_camera (a finite difference).
        dt = 1e-6
        a, b = mount.camera_pose(base), mount.camera_pose(integrate_twist(base, twist, dt))
        c, s = math.cos(a[2]), math.sin(a[2])
        d_world = (b[:2] - a[:2]) / dt
        d_body = [c * d_world[0] + s * d_world[1], -s * d_world[0] + c * d_world[1],
                  wrap_angle(b[2] - a[2]) / dt]
        np.testing.assert_allclose(d_body, mount.base_twist_to_camera(twist), atol=1e-5)


def test_mounted_command_is_direct_command_bit_for_bit_with_the_identity_mount():

    sc = paper_scenario()
    for cfg in (ControllerConfig(), ControllerConfig(policy='fused', keep_direction=True)):
        for _ in range(50):
            pose = np.array(sc.goal) + RNG.normal(scale=[2.0, 2.0, 0.3])
            h = euclidean_homography(sc.goal, pose, sc.plane)
            assert mounted_command(h, cfg, CameraMount()) == direct_command(h, cfg)
            assert mounted_command(h, cfg, None) == direct_command(h, cfg)


@pytest.mark.parametrize('mount', MOUNTS)
def test_the_mount_maps_the_law_then_the_base_command_is_saturated(mount):

    sc = paper_scenario()
    limits = Limits(0.3, 0.2, 0.4)
    cfg = ControllerConfig(limits=limits)
    saturated = 0
    for _ in range(50):
        pose = np.array(sc.goal) + RNG.normal(scale=[2.0, 2.0, 0.3])
        h = euclidean_homography(mount.camera_pose(sc.goal), mount.camera_pose(pose), sc.plane)
        raw, _ = law_twist(h, cfg)
        base = mount.camera_twist_to_base(raw)
        cmd = mounted_command(h, cfg, mount)
        np.testing.assert_array_equal(cmd.as_array(), saturate(base, limits))
        assert np.all(np.abs(cmd.as_array()) <= limits.as_array())
        saturated += cmd.saturated
    assert saturated > 5  # the saturation was exercised


def _loop(mount, start, cfg, law=None):

    sc = paper_scenario()
    return run_analytic(sc.goal, start, sc.plane, cfg, mount=mount, law=law, t_max=60.0)


def _goal_cfg(mount, **kw):

    sc = paper_scenario()
    # n and d in the goal camera's level frame (the controller's n and d with this mount).
    n, d = plane_in_camera(sc.plane, mount.camera_pose(sc.goal))
    return ControllerConfig(n=tuple(n), d=float(d), **kw)


STARTS = [(-4.0, -4.0, math.pi / 4), (-3.0, 1.0, 0.3), (0.0, -2.0, 0.6), (1.0, 3.0, -0.3),
          (3.5, 4.0, 0.2)]


def _camera_path_deviation(mount, law, start):
    """Largest distance of the mounted camera's path from the camera-at-the-base loop's (m)."""
    sc = paper_scenario()
    cfg = _goal_cfg(mount, limits=Limits(100.0, 100.0, 100.0))  # unsaturated
    mounted = _loop(mount, start, cfg, law)
    # The reference: the identity mount driven from the camera's start toward the camera's goal.
    ref = run_analytic(mount.camera_pose(sc.goal), mount.camera_pose(start), sc.plane, cfg,
                       t_max=float(len(mounted.poses) - 1) / 30.0, tolerance=0.0)
    cams = np.array([mount.camera_pose(p) for p in mounted.poses])
    n = min(len(cams), len(ref.poses))
    assert n > 100 and mounted.reached
    diff = cams[:n] - ref.poses[:n]
    diff[:, 2] = [wrap_angle(a) for a in diff[:, 2]]
    return float(np.max(np.linalg.norm(diff[:, :2], axis=1))), float(np.max(np.abs(diff[:, 2])))


@pytest.mark.parametrize('mount', MOUNTS[:2])
def test_with_the_lever_arm_the_camera_follows_the_level_cameras_loop_exactly(mount):
    """Unsaturated, the mounted camera moves exactly as a camera-at-the-base vehicle would.

    So Theorem 1's convergence, proved for the camera, holds for it; the base follows rigidly.
    """
    start = STARTS[1]
    dist, yaw = _camera_path_deviation(mount, None, start)
    assert dist < 1e-9 and yaw < 1e-9
    # With the yaw but without the lever arm the camera leaves that path: by 3.6 cm for the
    # 0.32 m offset, 6.5 cm for the 0.54 m one from this start (2.4 to 18 cm over STARTS); it
    # still converges (the next test).
    yaw_only = CameraMount(yaw=mount.yaw)
    dist, _ = _camera_path_deviation(mount, lambda h, c: mounted_command(h, c, yaw_only), start)
    assert dist > 0.01


@pytest.mark.parametrize('mount', MOUNTS)
@pytest.mark.parametrize('start', STARTS)
def test_a_mounted_camera_converges_from_several_starts_with_saturation(mount, start):
    cfg = _goal_cfg(mount)
    res = _loop(mount, start, cfg)
    assert res.reached, (res.time, res.final_error)


def _actual_camera(mount: CameraMount, base_pose):
    """The mounted camera's optical frame in the world: (R_world_optical, centre), in 3D."""
    from dhc_ros.core.camera_mount import rot_z

    bx, by, psi = base_pose
    r_wb = rot_z(psi)
    return r_wb @ mount.rotation_optical(), np.array([bx, by, 0.0]) + r_wb @ mount.translation


def _actual_homography(mount, plane, goal, cur):
    """H of the mounted (tilted, offset) camera goal -> current, from 3D geometry (Eq. 3)."""
    r_g, c_g = _actual_camera(mount, goal)
    r_c, c_c = _actual_camera(mount, cur)
    # X_cur = R X_goal + t; n, d: the plane in the goal camera's frame, n toward the plane.
    rot = r_c.T @ r_g
    t = r_c.T @ (c_g - c_c)
    dist = plane.signed_distance(c_g)
    n = r_g.T @ (-np.sign(dist) * np.asarray(plane.normal_w))
    return rot + np.outer(t, n) / abs(dist), n, abs(dist)


def test_the_worked_example_of_docs_camera_mount():
    """docs/camera-mount.md: pitched 10 degrees down, 0.3 m ahead, 0.4 m up, a wall at 30 degrees."""
    from dhc_ros.core.homography import Plane, camera_rotation

    np.testing.assert_allclose(R_BODY_OPTICAL, camera_rotation(0.0), atol=1e-15)
    mount = CameraMount.from_sequence([0.3, 0.0, 0.4, 0.0, math.radians(10.0), 0.0])
    # The base at its goal pose (0, 0, 0); the wall 2.5 m from the base origin, its normal
    # (toward the wall) 30 degrees left of the base's heading.
    a = math.radians(30.0)
    wall = Plane.from_coefficients(math.cos(a), math.sin(a), -2.5)
    goal = (0.0, 0.0, 0.0)
    # What goes into the controller: n and d of the goal camera's LEVEL frame.
    n, d = plane_in_camera(wall, mount.camera_pose(goal))
    np.testing.assert_allclose(n, [-0.5, 0.0, 0.8660254], atol=1e-7)
    assert d == pytest.approx(2.5 - 0.3 * math.cos(a)) and d == pytest.approx(2.2402, abs=1e-4)
    # Not the mounted camera's own frame: there the normal has a vertical part.
    _, n_actual, d_actual = _actual_homography(mount, wall, goal, (-0.5, -0.2, 0.1))
    np.testing.assert_allclose(n_actual, [-0.5, -0.1503837, 0.8528685], atol=1e-7)
    np.testing.assert_allclose(mount.level_normal(n_actual), n, atol=1e-12)  # n_level = R n
    assert d_actual == pytest.approx(d)  # d unchanged: the same optical centre
    # And H: the level camera's H (what tracker_node publishes) is R H R^T of the camera's.
    for cur in [(-0.5, -0.2, 0.1), (-1.5, 0.4, -0.3), (0.2, 0.1, 0.05)]:
        h_actual, _, _ = _actual_homography(mount, wall, goal, cur)
        h_level = euclidean_homography(mount.camera_pose(goal), mount.camera_pose(cur), wall)
        np.testing.assert_allclose(mount.level_homography(h_actual), h_level, atol=1e-12)
        assert np.linalg.norm(h_level[1] - [0, 1, 0]) < 1e-12  # planar motion: Eq. (7)'s middle row
        assert np.linalg.norm(h_actual[1] - [0, 1, 0]) > 0.01  # which the camera's own H lacks


@pytest.mark.parametrize('mount', MOUNTS + [CameraMount(0.2, -0.3, 0.6, 0.05, -0.12, 0.5)])
def test_level_homography_from_3d_geometry_for_any_mount(mount):
    sc = paper_scenario()
    for _ in range(5):
        cur = np.array(sc.goal) + RNG.normal(scale=[1.0, 1.0, 0.2])
        h_actual, n_actual, d_actual = _actual_homography(mount, sc.plane, sc.goal, cur)
        h_level = euclidean_homography(mount.camera_pose(sc.goal), mount.camera_pose(cur), sc.plane)
        np.testing.assert_allclose(mount.level_homography(h_actual), h_level, atol=1e-12)
        n, d = plane_in_camera(sc.plane, mount.camera_pose(sc.goal))
        np.testing.assert_allclose(mount.level_normal(n_actual), n, atol=1e-12)
        assert d_actual == pytest.approx(d, abs=1e-12)


@pytest.mark.parametrize('name', ['x', 'y', 'z', 'roll', 'pitch', 'yaw'])
def test_each_mount_value_must_be_finite_naming_it(name):
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match=f'^camera_mount {name} must be finite, got {bad}$'):
            CameraMount(**{name: bad})
