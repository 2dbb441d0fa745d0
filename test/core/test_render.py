"""The rendered camera: geometry against homography.py and against an independent ray caster."""

import dataclasses
import hashlib
import math

import cv2
import numpy as np
import pytest
import skimage.data

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.homography import camera_rotation, euclidean_homography, euclidean_to_pixel
from dhc_ros.core.render import (
    DEFAULT_TEXTURE,
    PHOTOS,
    RESOLUTIONS,
    PlaneRenderer,
    load_texture,
    resized_camera,
)
from dhc_ros.core.scenario import paper_scenario

SC = paper_scenario()
TEXTURE = load_texture(DEFAULT_TEXTURE)
RENDERER = PlaneRenderer(SC, TEXTURE)


def ray_cast(scenario, texture, pose, background=0, camera=None):
    """Reference renderer written from first principles, one ray per pixel.

    Camera axes in the world for heading psi: right = (sin psi, -cos psi, 0), down = -z,
    forward = (cos psi, sin psi, 0). For the paper's wall x + y = 10 seen from the goal side,
    a viewer facing the texture looks along (1, 1)/sqrt 2, so the texture's columns run along
    its right-hand direction (1, -1)/sqrt 2 and its rows downward. `camera` = (right, down,
    forward, centre) in the world replaces the level camera at the pose.
    """
    assert scenario.plane_coefficients == (1.0, 1.0, -10.0)
    x, y, psi = pose
    cam = scenario.camera
    w, h = cam.width, cam.height
    uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    xn = (uu - cam.cx) / cam.fx
    yn = (vv - cam.cy) / cam.fy
    right = np.array([math.sin(psi), -math.cos(psi), 0.0])
    down = np.array([0.0, 0.0, -1.0])
    fwd = np.array([math.cos(psi), math.sin(psi), 0.0])
    centre_cam = np.array([x, y, 0.0])
    if camera is not None:
        right, cam_down, fwd, centre_cam = camera
        rays = xn[..., None] * right + yn[..., None] * cam_down + fwd
    else:
        rays = xn[..., None] * right + yn[..., None] * down + fwd
    normal, offset = np.array([1.0, 1.0, 0.0]) / math.sqrt(2), 10.0 / math.sqrt(2)
    denom = rays @ normal
    with np.errstate(divide='ignore', invalid='ignore'):
        lam = (offset - centre_cam @ normal) / denom
    hit = centre_cam + lam[..., None] * rays
    e_u = np.array([1.0, -1.0, 0.0]) / math.sqrt(2)
    wc = np.asarray(scenario.wall_center)
    ww, wh = scenario.wall_size
    th, tw = texture.shape[:2]
    tu = ((hit - wc) @ e_u + ww / 2) * tw / ww - 0.5
    tv = ((hit - wc) @ down + wh / 2) * th / wh - 0.5
    on_goal_side = centre_cam @ normal < offset
    valid = (lam > 0) & np.isfinite(lam) & on_goal_side
    valid &= (tu >= -0.5) & (tu <= tw - 0.5) & (tv >= -0.5) & (tv <= th - 0.5)
    map_u = np.where(valid, tu, -10).astype(np.float32)
    map_v = np.where(valid, tv, -10).astype(np.float32)
    img = cv2.remap(texture, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                    borderValue=(background,) * 3)
    return img, valid


def wall_mask(renderer, pose, erode=0):
    mask = np.zeros((renderer.size[1], renderer.size[0]), np.uint8)
    poly = renderer.visible_polygon(pose)
    if len(poly) >= 3:
        cv2.fillConvexPoly(mask, np.round(poly * 256).astype(np.int32), 255, shift=8)
    if erode:
        mask = cv2.erode(mask, np.ones((2 * erode + 1, 2 * erode + 1), np.uint8))
    return mask > 0


def ncc(a, b):
    a = a.astype(float) - a.mean()
    b = b.astype(float) - b.mean()
    return float((a * b).sum() / math.sqrt((a * a).sum() * (b * b).sum()))


# Poses covering the cases: the goal (one wall corner behind the camera), the start, strong
# yaw both ways (part of the view misses the plane), close range, the wall reaching behind a
# camera that looks along it, and views of nothing.
RAY_POSES = {
    'goal': SC.goal,
    'start': SC.start,
    'yaw_left': (0.0, 0.0, 1.2),
    'yaw_right_sky': (0.0, 0.0, -0.25),
    'close': (4.5, 4.5, math.pi / 4),
    'along_wall_behind': (5.0, 4.0, -0.6),
    'away_from_wall': (0.0, 0.0, math.pi + math.pi / 4),
    'back_side': (8.0, 8.0, -3 * math.pi / 4),
}


@pytest.mark.parametrize('name', list(RAY_POSES))
def test_render_equals_ray_casting(name):
    pose = RAY_POSES[name]
    img = RENDERER.render(pose)
    ref, valid = ray_cast(SC, TEXTURE, pose)
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    # Where the wall is, per the geometry of the renderer and of the ray caster.
    mask = wall_mask(RENDERER, pose)
    assert np.count_nonzero(mask != valid) <= 0.002 * mask.size + 2 * 640
    diff = np.abs(img.astype(int) - ref.astype(int))
    assert diff.mean() < 0.5, diff.mean()
    # Allow the 1/32-pixel coordinate quantisation of warpPerspective and the wall's outline.
    assert np.count_nonzero(diff.max(axis=2) > 12) < 0.003 * mask.size
    if not valid.any():
        assert np.all(img == 0)


# Poses that overlap the goal view: the start, strong yaw each way (alpha = +0.8 and -0.6 rad),
# close range (1.1 m and 2 m from the wall), and near the goal.
HOMOGRAPHY_POSES = [
    SC.start,
    (0.0, 0.0, 0.8),
    (1.0, 1.0, -0.6),
    (3.0, 1.5, -0.45),
    (1.0, 2.5, 0.5),
    (5.0, 3.5, 0.0),
    (4.5, 4.0, 0.2),
    (4.0, 3.2, 0.1),
    (2.3, 1.8, 0.05),
]


@pytest.mark.parametrize('pose', HOMOGRAPHY_POSES)
def test_render_is_goal_image_warped_by_true_homography(pose):
    k = SC.camera.K
    g = euclidean_to_pixel(euclidean_homography(SC.goal, pose, SC.plane), k)
    goal = RENDERER.render(SC.goal)
    cur = RENDERER.render(pose)
    warped = cv2.warpPerspective(goal, g, RENDERER.size, flags=cv2.INTER_LINEAR)
    goal_mask = wall_mask(RENDERER, SC.goal).astype(np.uint8) * 255
    warped_mask = cv2.warpPerspective(goal_mask, g, RENDERER.size, flags=cv2.INTER_NEAREST) > 0
    overlap = warped_mask & wall_mask(RENDERER, pose)
    overlap = cv2.erode(overlap.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    assert overlap.mean() > 0.1, overlap.mean()
    a = cv2.cvtColor(cur, cv2.COLOR_BGR2GRAY)[overlap]
    b = cv2.cvtColor(warped, cv2.COLOR_BGR2GRAY)[overlap]
    assert ncc(a, b) > 0.95, ncc(a, b)
    # The texture corners seen at the goal and carried over by G land where the renderer
    # projects them at the pose (both in front of the camera).
    th, tw = TEXTURE.shape[:2]
    corners = np.array([[0.0, 0.0, 1.0], [tw - 1, 0.0, 1.0], [tw - 1, th - 1, 1.0], [0.0, th - 1, 1.0],
                        [tw / 2, th / 2, 1.0]])
    via_goal = (g @ RENDERER.texture_homography(SC.goal) @ corners.T).T
    direct = (RENDERER.texture_homography(pose) @ corners.T).T
    front = direct[:, 2] > 0
    err = np.linalg.norm(via_goal[front, :2] / via_goal[front, 2:] - direct[front, :2] / direct[front, 2:],
                         axis=1)
    assert front.sum() >= 3 and err.max() < 0.5, err


def test_a_texture_dot_appears_at_its_pinhole_projection():
    tex = np.zeros((120, 160, 3), np.uint8)
    tex[30:34, 110:114] = 255  # a 4x4 dot centred at texture pixel (111.5, 31.5)
    r = PlaneRenderer(SC, tex)
    # The dot's wall point: columns along (1, -1)/sqrt 2, rows downward, 16 x 12 m wall.
    e_u = np.array([1.0, -1.0, 0.0]) / math.sqrt(2)
    p = (np.array(SC.wall_center) + ((111.5 + 0.5) * 16.0 / 160 - 8.0) * e_u
         + np.array([0.0, 0.0, -((31.5 + 0.5) * 12.0 / 120 - 6.0)]))
    # Look at it from an oblique pose, off the optical axis.
    pose = (0.5, -0.5, math.atan2(p[1] + 0.5, p[0] - 0.5) + 0.25)
    img = cv2.cvtColor(r.render(pose), cv2.COLOR_BGR2GRAY).astype(float)
    ys, xs = np.nonzero(img > 0)
    assert len(xs) > 4
    wgt = img[ys, xs]
    found = np.array([np.sum(xs * wgt), np.sum(ys * wgt)]) / wgt.sum()
    x, y, psi = pose
    rel = p - np.array([x, y, 0.0])
    zc = rel @ np.array([math.cos(psi), math.sin(psi), 0.0])
    xc = rel @ np.array([math.sin(psi), -math.cos(psi), 0.0])
    yc = -rel[2]
    cam = SC.camera
    expected = np.array([cam.fx * xc / zc + cam.cx, cam.fy * yc / zc + cam.cy])
    assert np.linalg.norm(found - expected) < 0.3, (found, expected)


def test_goal_and_start_views_are_mostly_wall():
    assert RENDERER.coverage(SC.goal) > 0.75
    assert RENDERER.coverage(SC.start) > 0.85


def test_background_level_and_nothing_behind_the_camera():
    r = PlaneRenderer(SC, TEXTURE, background=77)
    away = r.render((0.0, 0.0, math.pi + math.pi / 4))
    assert np.all(away == 77)
    assert np.all(r.render((8.0, 8.0, -3 * math.pi / 4)) == 77)  # the wall's back
    assert not r.faces_texture((8.0, 8.0, 0.0)) and r.faces_texture(SC.start)
    assert np.all(r.blank() == 77)


def test_render_uses_the_scenario_camera_exactly():
    cam = dataclasses.replace(SC.camera, fx=300.0, fy=310.0, cx=150.5, cy=100.25, width=320, height=200)
    sc = dataclasses.replace(SC, camera=cam)
    r = PlaneRenderer(sc, TEXTURE)
    assert r.render(sc.start).shape == (200, 320, 3)
    np.testing.assert_array_equal(r.K, cam.K)
    ref, _ = ray_cast(sc, TEXTURE, sc.start)
    assert np.abs(r.render(sc.start).astype(int) - ref).mean() < 0.5


def test_load_texture_names_and_files(tmp_path):
    for name in ('motorcycle_left', 'astronaut', 'camera'):
        t = load_texture(name)
        assert t.ndim == 3 and t.shape[2] == 3 and t.dtype == np.uint8 and t.shape[0] > 100
    assert set(PHOTOS) >= {'astronaut', 'coffee', 'chelsea', 'rocket', 'motorcycle_left'}
    # skimage gives RGB; the texture is BGR.
    np.testing.assert_array_equal(load_texture('astronaut')[..., ::-1], skimage.data.astronaut())
    path = tmp_path / 'wall.png'
    src = np.random.default_rng(0).integers(0, 256, (40, 60, 3), dtype=np.uint8)
    cv2.imwrite(str(path), src)
    np.testing.assert_array_equal(load_texture(str(path)), src)
    with pytest.raises(FileNotFoundError, match='nope.png'):
        load_texture(str(tmp_path / 'nope.png'))
    bad = tmp_path / 'bad.png'
    bad.write_bytes(b'not an image')
    with pytest.raises(ValueError, match='bad.png'):
        load_texture(str(bad))


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError):
        PlaneRenderer(SC, TEXTURE[..., 0])
    with pytest.raises(ValueError):
        PlaneRenderer(SC, TEXTURE, background=300)
    with pytest.raises(ValueError, match='off the plane'):
        PlaneRenderer(dataclasses.replace(SC, wall_center=(0.0, 0.0, 0.0)), TEXTURE)
    with pytest.raises(ValueError):
        RENDERER.render((1.0, 2.0))
    with pytest.raises(ValueError):
        RENDERER.render((1.0, float('nan'), 0.0))


@pytest.mark.parametrize('name', ['goal', 'start', 'yaw_left', 'along_wall_behind', 'back_side'])
def test_grey_render_matches_the_colour_render(name):
    pose = RAY_POSES[name]
    grey = RENDERER.render(pose, mono=True)
    assert grey.shape == (480, 640) and grey.dtype == np.uint8
    converted = cv2.cvtColor(RENDERER.render(pose), cv2.COLOR_BGR2GRAY).astype(int)
    # Interpolating then converting vs converting then interpolating: rounding only.
    assert np.abs(grey.astype(int) - converted).max() <= 2
    assert np.abs(grey.astype(int) - converted).mean() < 0.5


# --- the mounted camera ---------------------------------------------------------------------
# Offset 0.3 m ahead, 0.1 m right, 0.4 m up; rolled 0.05, pitched 0.15 down, yawed -0.1 rad.
MOUNT = CameraMount(0.3, -0.1, 0.4, 0.05, 0.15, -0.1)


def mounted_axes(pose, m):
    """(right, down, forward, centre) of the mounted camera in the world, from first principles.

    The body frame (x forward, y left, z up) is the base's turned by yaw about z, then pitch
    about the new y, then roll about the new x (static_transform_publisher's order); a positive
    pitch turns x toward -z (down). The optical axes are right = -y_body, down = -z_body,
    forward = x_body.
    """
    x, y, psi = pose

    def about(axis, a, v):  # Rodrigues: v turned by a about the unit axis
        axis = np.asarray(axis, float)
        return (v * math.cos(a) + np.cross(axis, v) * math.sin(a)
                + axis * np.dot(axis, v) * (1 - math.cos(a)))

    ex, ey, ez = np.eye(3)
    frame = [about(ez, psi + m.yaw, e) for e in (ex, ey, ez)]  # heading, then mount yaw
    frame = [about(frame[1], m.pitch, e) for e in frame]  # pitch about the current y
    frame = [about(frame[0], m.roll, e) for e in frame]  # roll about the current x
    bx, by, bz = frame
    heading = about(ez, psi, ex), about(ez, psi, ey)
    centre = np.array([x, y, 0.0]) + m.x * heading[0] + m.y * heading[1] + m.z * ez
    return -by, -bz, bx, centre


# SHA-256 prefixes of render(pose) (BGR, grey) by the renderer of commit 4952137, before the
# mount existed (OpenCV 4.14): the identity mount must keep these images bit for bit.
TODAY = {
    SC.goal: ('cc363fb357625ba4', '9aea7e404ce44a4f'),
    SC.start: ('86550f5a143aaaf4', '5b41cc15a179c9d2'),
    (5.0, 4.0, -0.6): ('fbadf031eee60b4f', '293f9ca0aeb9153a'),
}


@pytest.mark.parametrize('pose', list(TODAY))
def test_identity_mount_keeps_todays_images_bit_for_bit(pose):
    digest = [hashlib.sha256(RENDERER.render(pose, mono).tobytes()).hexdigest()[:16]
              for mono in (False, True)]
    assert tuple(digest) == TODAY[pose]
    zeros = PlaneRenderer(SC, TEXTURE, mount=CameraMount())
    for mono in (False, True):
        np.testing.assert_array_equal(zeros.render(pose, mono), RENDERER.render(pose, mono))
        # The full-pose entry point with the level camera's pose is the same image.
        np.testing.assert_array_equal(
            RENDERER.render_camera(camera_rotation(pose[2]), (pose[0], pose[1], 0.0), mono),
            RENDERER.render(pose, mono))


def test_camera_pose_composes_the_base_pose_with_the_mount():
    r = PlaneRenderer(SC, TEXTURE, mount=MOUNT)
    for pose in (SC.start, SC.goal, (1.0, -2.0, 2.5)):
        rot, c = r.camera_pose(pose)
        right, down, fwd, centre = mounted_axes(pose, MOUNT)
        np.testing.assert_allclose(rot, np.column_stack([right, down, fwd]), atol=1e-12)
        np.testing.assert_allclose(c, centre, atol=1e-12)
        assert fwd[2] < 0  # positive pitch looks down


def test_a_texture_dot_seen_by_a_mounted_camera_is_at_its_pinhole_projection():
    tex = np.zeros((120, 160, 3), np.uint8)
    tex[70:74, 110:114] = 255  # a 4x4 dot centred at texture pixel (111.5, 71.5), 1.2 m down
    r = PlaneRenderer(SC, tex, mount=MOUNT)
    e_u = np.array([1.0, -1.0, 0.0]) / math.sqrt(2)
    p = (np.array(SC.wall_center) + ((111.5 + 0.5) * 16.0 / 160 - 8.0) * e_u
         + np.array([0.0, 0.0, -((71.5 + 0.5) * 12.0 / 120 - 6.0)]))
    pose = (0.5, -0.5, math.atan2(p[1] + 0.5, p[0] - 0.5) + 0.35)
    img = cv2.cvtColor(r.render(pose), cv2.COLOR_BGR2GRAY).astype(float)
    ys, xs = np.nonzero(img > 0)
    assert len(xs) > 4
    wgt = img[ys, xs]
    found = np.array([np.sum(xs * wgt), np.sum(ys * wgt)]) / wgt.sum()
    right, down, fwd, centre = mounted_axes(pose, MOUNT)
    rel = p - centre
    cam = SC.camera
    expected = np.array([cam.fx * (rel @ right) / (rel @ fwd) + cam.cx,
                         cam.fy * (rel @ down) / (rel @ fwd) + cam.cy])
    assert np.linalg.norm(found - expected) < 0.3, (found, expected)
    # Without the mount the dot would be elsewhere: the test sees the mount.
    level = PlaneRenderer(SC, tex).render(pose)
    assert np.count_nonzero(cv2.cvtColor(level, cv2.COLOR_BGR2GRAY)[ys, xs]) < len(xs) / 2


@pytest.mark.parametrize('name', ['goal', 'start', 'yaw_left', 'close', 'along_wall_behind'])
def test_mounted_render_equals_ray_casting(name):
    pose = RAY_POSES[name]
    r = PlaneRenderer(SC, TEXTURE, mount=MOUNT)
    img = r.render(pose)
    ref, valid = ray_cast(SC, TEXTURE, pose, camera=mounted_axes(pose, MOUNT))
    mask = wall_mask(r, pose)
    assert np.count_nonzero(mask != valid) <= 0.002 * mask.size + 2 * 640
    diff = np.abs(img.astype(int) - ref.astype(int))
    assert diff.mean() < 0.5, diff.mean()
    assert np.count_nonzero(diff.max(axis=2) > 12) < 0.003 * mask.size


def test_goal_image_of_the_mounted_camera_is_taken_at_the_goal_pose():
    r = PlaneRenderer(SC, TEXTURE, mount=MOUNT)
    rot, c = r.camera_pose(SC.goal)
    np.testing.assert_array_equal(r.render(SC.goal), r.render_camera(rot, c))
    assert not np.array_equal(r.render(SC.goal), RENDERER.render(SC.goal))


def test_bad_camera_poses_and_mounts_are_refused():
    with pytest.raises(ValueError, match='rotation'):
        RENDERER.render_camera(np.eye(3) * 2, (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match='rotation'):
        RENDERER.render_camera(-np.eye(3), (0.0, 0.0, 0.0))  # a reflection
    with pytest.raises(ValueError, match='centre'):
        RENDERER.render_camera(np.eye(3), (0.0, float('inf'), 0.0))
    with pytest.raises(ValueError, match='CameraMount'):
        PlaneRenderer(SC, TEXTURE, mount=(0.0,) * 6)


# --- other image sizes ----------------------------------------------------------------------
@pytest.mark.parametrize('size', list(RESOLUTIONS.values()))
def test_resized_camera_keeps_the_horizontal_field_of_view(size):
    cam = SC.camera
    big = resized_camera(cam, *size)
    assert (big.width, big.height) == size
    # The image edges (continuous -0.5 and width - 0.5) see the same directions.
    for u, u2 in ((-0.5, -0.5), (cam.width - 0.5, big.width - 0.5), (cam.cx, big.cx)):
        assert (u - cam.cx) / cam.fx == pytest.approx((u2 - big.cx) / big.fx)
    # The image centre row looks where the original's centre row looks.
    assert ((cam.height - 1) / 2 - cam.cy) / cam.fy == pytest.approx(((big.height - 1) / 2 - big.cy) / big.fy)
    # And the renderer at that size shows the same scene: downscaled, the middle band matches.
    r = PlaneRenderer(dataclasses.replace(SC, camera=big), TEXTURE)
    img = cv2.resize(r.render(SC.start, mono=True), None, fx=cam.width / big.width,
                     fy=cam.width / big.width, interpolation=cv2.INTER_AREA)
    ref = RENDERER.render(SC.start, mono=True)
    top = (ref.shape[0] - img.shape[0]) // 2
    band = ref[top:top + img.shape[0]]
    assert ncc(img[5:-5, 5:-5], band[5:-5, 5:-5]) > 0.97


# --- worlds of several rectangles (core/world.py, WorldRenderer) ------------------------------
# SHA-256 prefixes of render(pose) (BGR, grey) by the renderer before worlds existed (commit
# 4952137's PlaneRenderer code path; the same with OpenCV 4.14 and Noble's 4.6): with no world
# file the images stay these, bit for bit. The last three: Simulator.render with `dhc demo
# --realistic`'s camera (mount, distortion, blur, vignetting).
BEFORE_WORLDS = {
    SC.goal: ('cc363fb357625ba4', '9aea7e404ce44a4f'),
    SC.start: ('86550f5a143aaaf4', '5b41cc15a179c9d2'),
    (0.0, 0.0, 1.2): ('8848a8ec782789ff', '8cb838be58c58f83'),
    (4.5, 4.5, math.pi / 4): ('5f4e492a37564f60', '369720c1d6f20bcc'),
    (5.0, 4.0, -0.6): ('fbadf031eee60b4f', '293f9ca0aeb9153a'),
    (8.0, 8.0, -3 * math.pi / 4): ('0b150fd32588b1da', '7818f5542a040415'),
    (-1.0, 0.5, 0.9): ('aa2d172b09f3b121', '44c3bd6822d446ed'),
}
BEFORE_WORLDS_REALISTIC = {
    SC.goal: ('a008e3c87b562cbf', 'c5faf5e055cec99f'),
    SC.start: ('a75a45358ebbb8a6', '846a2363167f84e2'),
    (0.0, 0.0, 1.2): ('91ede4323d24de17', '5eb20daa7faaf8b5'),
}


def digests(render, pose):
    return tuple(hashlib.sha256(render(pose, mono).tobytes()).hexdigest()[:16] for mono in (False, True))


def realistic_settings():
    from dhc_ros.params.presets import REALISTIC
    from dhc_ros.params.sim_params import TABLE, SimSettings

    values = {n: TABLE[n].default for n in TABLE.names}
    values.update({k: tuple(v) if isinstance(v, list) else v for k, v in REALISTIC['sim'].items()})
    return SimSettings.from_parameters(values)


@pytest.mark.parametrize('pose', list(BEFORE_WORLDS))
def test_without_a_world_the_images_are_todays_bit_for_bit(pose):
    from dhc_ros.core.simulator import Simulator

    assert digests(RENDERER.render, pose) == BEFORE_WORLDS[pose]
    sim = Simulator(SC, TEXTURE)  # what sim_node builds with world_file ''
    assert type(sim.renderer) is PlaneRenderer
    assert digests(sim.render, pose) == BEFORE_WORLDS[pose]


@pytest.mark.parametrize('pose', list(BEFORE_WORLDS_REALISTIC))
def test_without_a_world_the_realistic_camera_is_todays_bit_for_bit(pose):
    from dhc_ros.core.simulator import Simulator

    s = realistic_settings()
    sim = Simulator(s.scenario, TEXTURE, s.sim, mount=s.mount, lens=s.lens)
    assert digests(sim.render, pose) == BEFORE_WORLDS_REALISTIC[pose]


def world_ray_cast(rects, camera, axes, background=0):
    """Reference for worlds, from first principles: one ray per pixel, the nearest hit wins.

    `rects` are TexturedRects, `axes` (right, down, forward, centre) of the camera in the world.
    A rectangle's face normal is its rotation's first column, the texture's columns run along
    the second, its rows against the third. Returns the image and the index of the rectangle
    each pixel shows (-1: background, also for the back of a rectangle).
    """
    right, down, fwd, c = (np.asarray(a, float) for a in axes)
    w, h = camera.width, camera.height
    uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    xn, yn = (uu - camera.cx) / camera.fx, (vv - camera.cy) / camera.fy
    rays = xn[..., None] * right + yn[..., None] * down + fwd
    best = np.full((h, w), np.inf)
    index = np.full((h, w), -1)
    img = np.full((h, w, 3), background, np.uint8)
    for i, r in enumerate(rects):
        rot, p = np.asarray(r.rotation), np.asarray(r.center, float)
        n, e_r, up = rot[:, 0], rot[:, 1], rot[:, 2]
        with np.errstate(divide='ignore', invalid='ignore'):
            lam = ((p - c) @ n) / (rays @ n)
        hit = c + lam[..., None] * rays
        s, t = (hit - p) @ e_r, (hit - p) @ up
        width, height = r.size
        inside = (lam > 1e-3) & np.isfinite(lam) & (np.abs(s) <= width / 2) & (np.abs(t) <= height / 2)
        nearer = inside & (lam < best)
        best[nearer] = lam[nearer]
        front = (c - p) @ n > 0
        index[nearer] = i if front else -1
        th, tw = r.texture.shape[:2]
        tu = ((s + width / 2) * tw / width - 0.5).astype(np.float32)
        tv = ((height / 2 - t) * th / height - 0.5).astype(np.float32)
        seen = cv2.remap(r.texture, np.where(inside, tu, -10).astype(np.float32),
                         np.where(inside, tv, -10).astype(np.float32), cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)
        img[nearer] = seen[nearer] if front else background
    return img, index


def level_axes(pose):
    x, y, psi = pose
    return ((math.sin(psi), -math.cos(psi), 0.0), (0.0, 0.0, -1.0), (math.cos(psi), math.sin(psi), 0.0),
            (x, y, 0.0))


def l_route():
    from dhc_ros.core.world import load_world
    from dhc_ros.params.package_files import config_file

    return load_world(config_file('worlds/l_route.yaml'))


# Poses in the L-shaped corridor: start, on leg 1 turned a little, in the corner looking into it,
# just after the turn, on leg 2 looking back at the inner corner, near the end wall, and outside
# the corridor behind its walls (backs of rectangles hiding the textured faces beyond).
L_POSES = {
    'start': (0.0, 0.0, 0.0),
    'leg1_yawed': (3.0, 0.5, 0.35),
    'corner_diagonal': (6.0, 0.0, math.pi / 4),
    'leg2_start': (6.0, 0.2, math.pi / 2 + 0.15),
    'leg2_back': (6.5, 5.0, -2.2),
    'near_end': (6.0, 7.3, math.pi / 2),
    'outside': (3.0, -5.0, math.pi / 2),
}


@pytest.mark.parametrize('name', list(L_POSES))
@pytest.mark.parametrize('mounted', [False, True])
def test_world_render_equals_ray_casting_with_occlusion(name, mounted):
    from dhc_ros.core.render import WorldRenderer

    world = l_route()
    rects = world.textured_rects()
    pose = L_POSES[name]
    mount = MOUNT if mounted else None
    r = WorldRenderer(rects, SC.camera, mount=mount)
    ref, index = world_ray_cast(rects, SC.camera, mounted_axes(pose, MOUNT) if mounted else level_axes(pose))
    labels = r.labels(pose)
    # Which wall each pixel shows: the same but for the one-pixel seams between walls.
    assert np.count_nonzero(labels != index) < 0.006 * labels.size, np.count_nonzero(labels != index)
    img = r.render(pose)
    diff = np.abs(img.astype(int) - ref.astype(int))
    assert diff.mean() < 0.8, diff.mean()
    assert np.count_nonzero(diff.max(axis=2) > 24) < 0.006 * labels.size
    if name == 'outside':  # behind the outer wall: its back hides the corridor
        assert np.all(labels == -1) and np.all(img == 0)
    else:
        assert len(set(np.unique(labels)) - {-1}) >= 2 or name == 'near_end'


def flat(bgr, size=(8, 8)):
    return np.full(size + (3,), bgr, np.uint8)


def rect(name, x, y, width, height, yaw, texture, z=0.0):
    from dhc_ros.core.camera_mount import rot_z
    from dhc_ros.core.render import TexturedRect

    return TexturedRect(name, (x, y, z), rot_z(yaw), (width, height), texture)


RED, BLUE, GREEN = (0, 0, 255), (255, 0, 0), (0, 255, 0)


def test_a_near_rectangle_hides_a_far_one_whatever_the_order():
    from dhc_ros.core.render import WorldRenderer

    near = rect('near', 4.0, 0.0, 2.0, 2.0, math.pi, flat(RED))
    far = rect('far', 8.0, 0.0, 8.0, 6.0, math.pi, flat(BLUE))
    pose = (0.0, 0.0, 0.0)
    cam = SC.camera
    images = [WorldRenderer(order, cam).render(pose) for order in ([near, far], [far, near])]
    np.testing.assert_array_equal(images[0], images[1])
    img = images[0]
    cy = int(round(cam.cy))
    assert tuple(img[cy, int(round(cam.cx))]) == RED  # the near one, in front of the far one
    assert tuple(img[cy, int(round(cam.cx + cam.fx * 3.0 / 8.0))]) == BLUE  # beside it: the far one
    assert tuple(img[int(round(cam.cy - cam.fy * 3.5 / 8.0)), int(round(cam.cx))]) == (0, 0, 0)  # above both
    # Its labels say the same, and the fractions add up to what is seen.
    r = WorldRenderer([near, far], cam)
    labels = r.labels(pose)
    assert labels[cy, int(round(cam.cx))] == 0 and labels[cy, int(round(cam.cx + cam.fx * 3.0 / 8.0))] == 1
    cov = r.coverage(pose)
    assert cov['near'] == pytest.approx((2 * cam.fx / 4) * (2 * cam.fy / 4) / (640 * 480), rel=0.02)
    assert cov['near'] + cov['far'] == pytest.approx(np.mean(img.max(axis=2) > 0), abs=1e-3)


def test_the_back_of_a_rectangle_hides_what_is_behind_it():
    from dhc_ros.core.render import WorldRenderer

    back = rect('back', 4.0, 0.0, 2.0, 2.0, 0.0, flat(RED))  # its face looks away from the camera
    far = rect('far', 8.0, 0.0, 8.0, 6.0, math.pi, flat(BLUE))
    r = WorldRenderer([back, far], SC.camera, background=40)
    img = r.render((0.0, 0.0, 0.0))
    cx, cy = int(round(SC.camera.cx)), int(round(SC.camera.cy))
    assert tuple(img[cy, cx]) == (40, 40, 40) and tuple(img[cy, cx + 200]) == BLUE
    # Only the back in view: background, as PlaneRenderer shows the back of its wall.
    assert np.all(WorldRenderer([back], SC.camera, background=40).render((0.0, 0.0, 0.0)) == 40)


def test_rectangles_behind_the_camera_or_outside_the_view_change_nothing():
    from dhc_ros.core.render import WorldRenderer

    far = rect('far', 8.0, 0.0, 8.0, 6.0, math.pi, TEXTURE)
    behind = rect('behind', -4.0, 0.0, 8.0, 6.0, 0.0, flat(RED))  # faces the camera, behind it
    aside = rect('aside', 2.0, 30.0, 4.0, 4.0, -math.pi / 2, flat(GREEN))  # far to the left
    pose = (0.0, 0.5, 0.2)
    alone = WorldRenderer([far], SC.camera).render(pose)
    np.testing.assert_array_equal(WorldRenderer([behind, far, aside], SC.camera).render(pose), alone)


def test_the_paper_wall_as_a_world_renders_as_plane_renderer():
    from dhc_ros.core.render import WorldRenderer
    from dhc_ros.core.world import paper_world

    r = WorldRenderer(paper_world(SC).textured_rects(), SC.camera)
    for pose in list(RAY_POSES.values()) + HOMOGRAPHY_POSES:
        for mono in (False, True):
            a, b = r.render(pose, mono).astype(int), RENDERER.render(pose, mono).astype(int)
            # The same single warp. Its matrix differs in the last bits (the wall's axes from
            # cos/sin of yaw -3 pi / 4 here, from 1/sqrt 2 there), which the warp's 1/32-pixel
            # coordinates absorb: identical at all these poses with OpenCV 4.14 and 4.6; a rare
            # rounding flip would change a few pixels by a grey level or so.
            assert np.count_nonzero(a != b) <= 30 and np.abs(a - b).max() <= 16, (pose, np.abs(a - b).max())


def test_world_grey_render_matches_the_colour_render():
    from dhc_ros.core.render import WorldRenderer

    r = WorldRenderer(l_route().textured_rects(), SC.camera)
    for pose in (L_POSES['start'], L_POSES['corner_diagonal']):
        grey = r.render(pose, mono=True).astype(int)
        converted = cv2.cvtColor(r.render(pose), cv2.COLOR_BGR2GRAY).astype(int)
        assert np.abs(grey - converted).max() <= 2 and np.abs(grey - converted).mean() < 0.5


def test_a_floor_is_seen_below_the_walls_by_a_camera_looking_down():
    from dhc_ros.core.render import WorldRenderer
    from dhc_ros.core.world import Floor, Rectangle, World

    wall = Rectangle('wall', (8.0, 0.0, 1.0), (0.0, 0.0, math.pi), (20.0, 4.0), 'astronaut')
    world = World((wall,), Floor('gravel', -1.0, (4.0, 0.0), (12.0, 20.0)))
    rects = world.textured_rects()
    mount = CameraMount(pitch=0.3)
    pose = (0.0, 0.0, 0.0)
    r = WorldRenderer(rects, SC.camera, mount=mount)
    labels = r.labels(pose)
    # The wall above, the floor below; where they meet the floor line is at depth 8 m.
    assert np.all(labels[:20] == 0) and np.all(labels[-20:] == 1)
    ref, index = world_ray_cast(rects, SC.camera, mounted_axes(pose, mount))
    assert np.count_nonzero(labels != index) < 0.003 * labels.size
    assert np.abs(r.render(pose).astype(int) - ref.astype(int)).mean() < 0.8


def test_a_world_through_a_distorting_lens_and_a_mount():
    from dhc_ros.core.lens import Lens
    from dhc_ros.core.simulator import Simulator

    rects = l_route().textured_rects()
    cam = SC.camera
    d = [-0.28, 0.07, 0.0005, -0.0003, 0.0]
    lens = Lens.from_fields(cam.width, cam.height, 'plumb_bob', d, cam.K.reshape(-1))
    mount = CameraMount(0.2, 0.0, 0.3, 0.0, 0.12, 0.0)
    pose = (2.0, 0.3, 0.1)
    sim = Simulator(SC, None, mount=mount, lens=lens, scene=rects)
    distorted = sim.render(pose, mono=True)
    pinhole = Simulator(SC, None, mount=mount, scene=rects).render(pose, mono=True)
    # Undistorting the rendered frame gives back the pinhole view of the mounted camera.
    undistorted = cv2.undistort(distorted, cam.K, np.array(d))
    inner = (slice(60, 420), slice(80, 560))
    assert ncc(undistorted[inner], pinhole[inner]) > 0.95
    assert ncc(distorted[inner], pinhole[inner]) < ncc(undistorted[inner], pinhole[inner])
