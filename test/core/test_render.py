"""The rendered camera: geometry against homography.py and against an independent ray caster."""

import dataclasses
import math

import cv2
import numpy as np
import pytest
import skimage.data

from dhc_ros.core.homography import euclidean_homography, euclidean_to_pixel
from dhc_ros.core.render import DEFAULT_TEXTURE, PHOTOS, PlaneRenderer, load_texture
from dhc_ros.core.scenario import paper_scenario

SC = paper_scenario()
TEXTURE = load_texture(DEFAULT_TEXTURE)
RENDERER = PlaneRenderer(SC, TEXTURE)


def ray_cast(scenario, texture, pose, background=0):
    """Reference renderer written from first principles, one ray per pixel.

    Camera axes in the world for heading psi: right = (sin psi, -cos psi, 0), down = -z,
    forward = (cos psi, sin psi, 0). For the paper's wall x + y = 10 seen from the goal side,
    a viewer facing the texture looks along (1, 1)/sqrt 2, so the texture's columns run along
    its right-hand direction (1, -1)/sqrt 2 and its rows downward.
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
    rays = xn[..., None] * right + yn[..., None] * down + fwd
    normal, offset = np.array([1.0, 1.0, 0.0]) / math.sqrt(2), 10.0 / math.sqrt(2)
    centre_cam = np.array([x, y, 0.0])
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
