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
