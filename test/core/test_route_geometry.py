"""core.route_geometry: a rectangle's plane in a camera's frame, its image region, the driven route."""

import math

import cv2
import numpy as np
import pytest

from dhc_ros.core import route_geometry as rg
from dhc_ros.core.camera_mount import R_BODY_OPTICAL, CameraMount, rot_x, rot_y, rot_z
from dhc_ros.core.render import TexturedRect, WorldRenderer
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.core.world import load_world
from dhc_ros.params.package_files import config_file

TEX = np.random.default_rng(3).integers(0, 256, (40, 60, 3), dtype=np.uint8)


def rect(center, rotation, size=(4.0, 3.0)):
    return TexturedRect('r', tuple(center), np.asarray(rotation), size, TEX)


def rect_points(r):
    """The centre and the four corners of a rectangle, in the world."""
    c, rot = np.asarray(r.center), np.asarray(r.rotation)
    w, h = r.size
    return [c] + [c + sx * w / 2 * rot[:, 1] + sz * h / 2 * rot[:, 2] for sx in (-1, 1) for sz in (-1, 1)]


@pytest.mark.parametrize('seed', range(5))
def test_every_point_of_the_rectangle_satisfies_n_x_equals_d_in_the_camera_frame(seed):
    rng = np.random.default_rng(seed)
    r = rect(rng.uniform(-5, 5, 3), rot_z(rng.uniform(-3, 3)) @ rot_y(rng.uniform(-1, 1)) @ rot_x(
        rng.uniform(-1, 1)))
    cam_rot = rot_z(rng.uniform(-3, 3)) @ rot_y(rng.uniform(-0.5, 0.5)) @ R_BODY_OPTICAL
    centre = rng.uniform(-5, 5, 3)
    n, d = rg.rectangle_plane(r, cam_rot, centre)
    assert np.linalg.norm(n) == pytest.approx(1.0) and d > 0
    for p in rect_points(r):
        x = cam_rot.T @ (p - centre)
        assert n @ x == pytest.approx(d, abs=1e-9)
    # n points toward the plane: the foot of the perpendicular, d along n, is in the plane ...
    foot = centre + cam_rot @ (d * n)
    assert np.asarray(r.rotation)[:, 0] @ (foot - np.asarray(r.center)) == pytest.approx(0.0, abs=1e-9)
    # ... and a step along n brings the camera closer to it.
    _, d_closer = rg.rectangle_plane(r, cam_rot, centre + 0.1 * cam_rot @ n)
    assert d_closer == pytest.approx(d - 0.1)


def test_a_wall_ahead_has_n_along_the_optical_axis_from_either_side():
    wall = rect((6.0, 0.0, 0.0), rot_z(math.pi))  # the plane x = 6, textured face toward -x
    n, d = rg.rectangle_plane(wall, R_BODY_OPTICAL, np.zeros(3))  # at the origin looking along +x
    np.testing.assert_allclose(n, [0.0, 0.0, 1.0], atol=1e-12)
    assert d == pytest.approx(6.0)
    n, d = rg.rectangle_plane(wall, rot_z(math.pi) @ R_BODY_OPTICAL, np.array([10.0, 0.0, 0.0]))  # behind
    np.testing.assert_allclose(n, [0.0, 0.0, 1.0], atol=1e-12)
    assert d == pytest.approx(4.0)
    with pytest.raises(ValueError, match='in its plane'):
        rg.rectangle_plane(wall, R_BODY_OPTICAL, np.array([6.0, 1.0, 0.0]))


def test_the_level_camera_takes_the_mounts_roll_and_pitch_out():
    mount = CameraMount(0.3, -0.1, 0.5, 0.1, 0.25, 0.2)
    renderer = WorldRenderer([rect((6.0, 0.0, 0.0), rot_z(math.pi))], paper_scenario().camera, mount=mount)
    pose = (1.0, 2.0, 0.7)
    rot, centre = rg.level_camera(renderer, pose)
    np.testing.assert_allclose(rot, rot_z(0.7 + 0.2) @ R_BODY_OPTICAL, atol=1e-12)
    np.testing.assert_allclose(centre, renderer.camera_pose(pose)[1])
    # The level normal is the mounted camera's normal turned by level_rotation (docs/camera-mount.md).
    n_level, d_level = rg.rectangle_plane(renderer.rects[0], rot, centre)
    n_mounted, d_mounted = rg.rectangle_plane(renderer.rects[0], *renderer.camera_pose(pose))
    np.testing.assert_allclose(n_level, mount.level_normal(n_mounted), atol=1e-12)
    assert d_level == pytest.approx(d_mounted)


def test_the_region_is_the_outline_of_the_largest_labelled_part_inside_the_image():
    labels = np.full((120, 160), -1, np.int16)
    labels[10:60, 0:90] = 2  # an L touching the image's left edge
    labels[60:110, 0:30] = 2
    labels[100:110, 140:150] = 2  # a smaller piece of the same rectangle, elsewhere
    labels[70:90, 60:100] = 1
    poly = rg.label_region(labels, 2)
    pts = np.asarray(poly)
    assert len(pts) == 6  # the L's corners, not its every border pixel
    assert (pts[:, 0] >= -0.5).all() and (pts[:, 0] <= 159.5).all()
    assert (pts[:, 1] >= -0.5).all() and (pts[:, 1] <= 119.5).all()
    filled = np.zeros(labels.shape, np.uint8)
    cv2.fillPoly(filled, [np.round(pts).astype(np.int32)], 1)
    big = np.zeros(labels.shape, bool)
    big[10:60, 0:90] = big[60:110, 0:30] = True
    iou = (filled.astype(bool) & big).sum() / (filled.astype(bool) | big).sum()
    assert iou > 0.98
    assert rg.label_region(labels, 5) is None


def l_route_renderer():
    world = load_world(config_file('worlds/l_route.yaml'))
    return WorldRenderer(world.textured_rects(), paper_scenario().camera)


def test_the_dominant_plane_is_the_largest_wall_that_faces_the_camera():
    renderer = l_route_renderer()
    cover = renderer.coverage((0.0, 0.0, 0.0))
    # At the start the wall along the corridor covers the most of any one photo, at grazing
    # incidence (n3 = 0), but the plane x = 8 ahead holds two photos (corner_far, leg2_right):
    assert cover['leg1_right'] > cover['corner_far']
    grazing = rg.dominant_plane(renderer, (0.0, 0.0, 0.0), min_n3=-1.0)
    ahead = cover['corner_far'] + cover['leg2_right']
    assert grazing.fraction == pytest.approx(max(ahead, cover['leg1_right']))
    view = rg.dominant_plane(renderer, (0.0, 0.0, 0.0))
    assert view.name == 'corner_far'  # the wall ahead at x = 8, 8 m away
    np.testing.assert_allclose(view.n, [0.0, 0.0, 1.0], atol=1e-12)
    assert view.d == pytest.approx(8.0)
    assert view.fraction == pytest.approx(ahead)
    # Its region: the pixels of that plane (both photos), within a pixel or two of its outline.
    mask = np.zeros((480, 640), np.uint8)
    cv2.fillPoly(mask, [np.round(np.asarray(view.region)).astype(np.int32)], 1)
    names = [r.name for r in renderer.rects]
    both = [names.index('corner_far'), names.index('leg2_right')]
    labelled = np.isin(renderer.labels((0.0, 0.0, 0.0)), both)
    assert (mask.astype(bool) & labelled).sum() / (mask.astype(bool) | labelled).sum() > 0.97
    # Turned 1 rad left at the corner, the wall of leg 2 on the right (x = 8) dominates.
    view = rg.dominant_plane(renderer, (6.0, 0.0, 1.0))
    assert view.name == 'leg2_right' and view.d == pytest.approx(2.0)
    assert view.fraction == pytest.approx(sum(renderer.coverage((6.0, 0.0, 1.0))[k]
                                              for k in ('leg2_right', 'corner_far')))
    np.testing.assert_allclose(view.n, [math.sin(1.0), 0.0, math.cos(1.0)], atol=1e-12)


def test_drive_route_moves_at_the_speed_and_turns_in_place_at_the_turn_rate():
    route = [(0.0, 0.0, 0.0), (6.0, 0.0, 0.0), (6.0, 0.0, math.pi / 2), (6.0, 6.0, math.pi / 2)]
    poses = rg.drive_route(route, 1.0, 0.5, 4.0)
    np.testing.assert_allclose(poses[0], route[0])
    np.testing.assert_allclose(poses[-1], route[-1])
    duration = 6.0 + (math.pi / 2) / 0.5 + 6.0
    assert len(poses) == math.ceil(duration * 4.0) + 1
    step = np.diff(poses, axis=0)
    assert np.hypot(step[:, 0], step[:, 1]).max() <= 1.0 / 4.0 + 1e-9
    assert np.abs(step[:, 2]).max() <= 0.5 / 4.0 + 1e-9
    turning = (poses[:, 2] > 1e-9) & (poses[:, 2] < math.pi / 2 - 1e-9)
    assert turning.sum() == math.ceil((math.pi / 2) / 0.5 * 4.0) - 1
    np.testing.assert_allclose(poses[turning][:, :2], [[6.0, 0.0]] * turning.sum(), atol=1e-9)
    with pytest.raises(ValueError, match='speed'):
        rg.drive_route(route, 0.0, 0.5, 4.0)
    with pytest.raises(ValueError, match='two finite poses'):
        rg.drive_route(route[:1], 1.0, 0.5, 4.0)
