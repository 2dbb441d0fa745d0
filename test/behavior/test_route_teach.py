"""behavior.route_teach: which frames of a drive become keys, and the route they make."""

import math

import cv2
import numpy as np
import pytest

from dhc_ros.behavior.route import load_route
from dhc_ros.behavior.route_teach import RouteTeacher, TeachConfig
from dhc_ros.core.camera_mount import rot_z
from dhc_ros.core.homography import Plane, euclidean_homography
from dhc_ros.core.render import TexturedRect, WorldRenderer, load_texture
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.core.tracker_config import TrackerConfig

CAMERA = paper_scenario().camera
WALL_X = 6.0
# One wall, the plane x = 6 facing the camera at the origin, wider and taller than the view from 6 m.
WALL = TexturedRect('wall', (WALL_X, 0.0, 0.0), rot_z(math.pi), (9.0, 7.0), load_texture('motorcycle_left'))
OTHER = TexturedRect('other', (WALL_X, 0.0, 0.0), rot_z(math.pi), (9.0, 7.0), load_texture('astronaut'))
PLANE = Plane((1.0, 0.0, 0.0), WALL_X)


@pytest.fixture(scope='module')
def renderer():
    return WorldRenderer([WALL], CAMERA)


def wall_plane(pose):
    """The wall's plane seen from pose: n along the optical axis, d to the wall, the whole image."""
    return (0.0, 0.0, 1.0), WALL_X - pose[0], None


def approach(renderer, teacher, xs):
    steps = []
    for x in xs:
        pose = (float(x), 0.0, 0.0)
        steps.append(teacher.on_frame(renderer.render(pose, mono=True), pose, wall_plane(pose)))
    return steps


def ideal_keys(xs, key_error):
    """The key positions of the criterion on the true homography, for the approach along xs."""
    keys = [xs[0]]
    for x in xs[1:]:
        if np.linalg.norm(euclidean_homography((keys[-1], 0.0, 0.0), (x, 0.0, 0.0), PLANE) - np.eye(3)) \
                >= key_error:
            keys.append(x)
    return keys


@pytest.mark.parametrize('key_error', [0.3, 0.15])
def test_a_straight_approach_gives_keys_about_key_error_apart_first_and_last_frames_included(
        renderer, tmp_path, key_error):
    teacher = RouteTeacher(CAMERA.K, TrackerConfig(), TeachConfig(key_error=key_error, key_distance=100.0))
    xs = np.arange(0.0, 3.8 + 1e-9, 0.04)  # from 6 m to 2.2 m from the wall
    steps = approach(renderer, teacher, xs)
    assert teacher.finish()
    keys = [k for k, _ in teacher.keys()]
    assert keys[0].pose == (0.0, 0.0, 0.0) and steps[0].key and steps[0].reason == 'first'
    assert keys[-1].pose == pytest.approx((3.8, 0.0, 0.0)) and teacher.reasons[-1] == 'last'
    assert teacher.reasons[1:-1] == ['key_error'] * (len(keys) - 2)
    assert abs(len(keys) - (len(ideal_keys(xs, key_error)) + 1)) <= 1  # + 1: the last frame
    # The true ||H - I||_F between consecutive keys (the last, forced, one excepted): key_error,
    # plus at most one frame's motion (0.04 m / d <= 0.02) and the tracker's error.
    for a, b in zip(keys[:-2], keys[1:-1], strict=True):
        spacing = np.linalg.norm(euclidean_homography(a.pose, b.pose, PLANE) - np.eye(3))
        assert key_error - 0.02 <= spacing <= key_error + 0.02 + 0.02, (a.pose, b.pose, spacing)
    for k in keys:
        assert k.n == (0.0, 0.0, 1.0) and k.d == pytest.approx(WALL_X - k.pose[0])
    # Written as a route: the key images at native size, in order.
    route = teacher.write(tmp_path / 'route')
    assert load_route(tmp_path / 'route').keys == route.keys
    assert [k.image for k in route.keys] == [f'key_{i:03d}.png' for i in range(len(keys))]
    for i, (_, img) in enumerate(teacher.keys()):
        np.testing.assert_array_equal(route.image(i), img)
        assert img.shape == (CAMERA.height, CAMERA.width)


def test_the_distance_bound_caps_the_spacing_where_the_image_changes_slowly(renderer):
    capped = RouteTeacher(CAMERA.K, TrackerConfig(), TeachConfig(key_error=0.3, key_distance=0.5))
    approach(renderer, capped, np.arange(0.0, 2.0 + 1e-9, 0.04))
    xs = [k.pose[0] for k, _ in capped.keys()]
    # The first frame at or beyond 0.5 m of odometry (frames 0.04 m apart), 0.52/6 < key_error.
    np.testing.assert_allclose(np.diff(xs[:4]), 0.52)
    assert capped.reasons[1:4] == ['distance'] * 3


@pytest.mark.parametrize('field, value', [
    ('key_error', 0.0), ('key_error', float('nan')), ('min_inlier_fraction', 1.0),
    ('min_inlier_fraction', -0.1), ('key_distance', -1.0), ('key_angle', 0.0), ('key_angle', 4.0),
    ('key_distance', True),
])
def test_a_bad_config_value_is_refused_naming_the_field_and_value(field, value):
    with pytest.raises(ValueError, match=rf'TeachConfig\.{field} must be .*got {value!r}'):
        TeachConfig(**{field: value})


def test_a_bad_plane_is_refused_naming_what_is_wrong(renderer):
    teacher = RouteTeacher(CAMERA.K, TrackerConfig())
    img = renderer.render((0.0, 0.0, 0.0), mono=True)
    with pytest.raises(ValueError, match='n3 > 0'):
        teacher.on_frame(img, (0.0, 0.0, 0.0), ((0.0, 0.0, -1.0), 6.0, None))
    with pytest.raises(ValueError, match='d must be'):
        teacher.on_frame(img, (0.0, 0.0, 0.0), ((0.0, 0.0, 1.0), 0.0, None))
    with pytest.raises(ValueError, match='first frame must be a key'):
        teacher.on_frame(img, (0.0, 0.0, 0.0), None)


def test_an_untracked_frame_makes_the_last_tracked_frame_the_key(renderer):
    teacher = RouteTeacher(CAMERA.K, TrackerConfig(), TeachConfig(key_distance=100.0))
    approach(renderer, teacher, [0.0, 0.05, 0.10, 0.15])
    before = teacher.frames
    assert len(teacher.keys()) == 1
    # A dark frame (a dropped exposure): not tracked against key 0, so the frame before it,
    # which still was, becomes the key; the dark frame itself cannot be one.
    step = teacher.on_frame(np.full((CAMERA.height, CAMERA.width), 3, np.uint8), (0.2, 0.0, 0.0),
                            ((0.0, 0.0, 1.0), 5.8, None))
    assert step.fallback and not step.key and not step.tracked
    assert teacher.frames == before + 1 and teacher.refused == 1 and teacher.gaps == 0
    key, img = teacher.keys()[-1]
    assert len(teacher.keys()) == 2 and key.pose == (0.15, 0.0, 0.0) and teacher.reasons[-1] == 'fallback'
    np.testing.assert_array_equal(img, renderer.render((0.15, 0.0, 0.0), mono=True))
    # The drive goes on, tracked against the fallback key.
    step = approach(renderer, teacher, [0.25])[0]
    assert step.tracked and not step.key and step.error < 0.05


def test_a_view_that_jumps_is_a_gap_key_after_the_fallback(renderer):
    teacher = RouteTeacher(CAMERA.K, TrackerConfig(), TeachConfig(key_distance=100.0))
    approach(renderer, teacher, [0.0, 0.05, 0.10])
    other = WorldRenderer([OTHER], CAMERA).render((0.15, 0.0, 0.0), mono=True)  # another photo
    step = teacher.on_frame(other, (0.15, 0.0, 0.0), wall_plane((0.15, 0.0, 0.0)))
    assert step.fallback and step.key and step.reason == 'gap' and teacher.gaps == 1
    assert [k.pose[0] for k, _ in teacher.keys()] == pytest.approx([0.0, 0.10, 0.15])
    assert teacher.reasons == ['first', 'fallback', 'gap']
    assert not teacher.finish()  # the last frame is a key already


# -- teaching on a robot: TeachSession and KeyPlanes ------------------------------------------
def _session(tmp_path, estimate=False, **kw):
    from dhc_ros.behavior.route_teach import KeyPlanes, TeachSession

    planes = KeyPlanes(((0.0, 0.0, 1.0), 5.0), estimate)
    return TeachSession(tmp_path / 'taught', TeachConfig(), planes, **kw)


def _teacher(renderer):
    return lambda: RouteTeacher(CAMERA.K, TrackerConfig(), TeachConfig())


def test_a_teach_session_writes_the_route_of_a_drive_with_its_odometry_poses(tmp_path, renderer):
    session = _session(tmp_path)
    events = []
    for i, x in enumerate(np.linspace(0.0, 3.0, 31)):
        t = i * 0.1
        session.on_odometry((x, 0.0, 0.0), t)
        events += session.on_frame(renderer.render((x, 0.0, 0.0), mono=True), t, _teacher(renderer))
    assert any('key 1 taught' in e for e in events)
    ok, message = session.finish()
    assert ok and 'wrote' in message and session.state == 'written'
    route = load_route(tmp_path / 'taught')
    assert route.keys[0].pose == (0.0, 0.0, 0.0) and route.keys[-1].pose == (3.0, 0.0, 0.0)
    assert all(k.n == (0.0, 0.0, 1.0) and k.d == 5.0 for k in route.keys)  # the parameters' plane
    assert not session.finish()[0]  # written once


def test_a_frame_without_recent_odometry_is_not_taught(tmp_path, renderer):
    session = _session(tmp_path, max_odom_age=0.2)
    img = renderer.render((0.0, 0.0, 0.0), mono=True)
    assert session.on_frame(img, 0.0, _teacher(renderer)) == () and session.teacher is None
    session.on_odometry((0.0, 0.0, 0.0), 0.0)
    session.on_frame(img, 0.5, _teacher(renderer))  # the pose is 0.5 s old
    assert session.teacher is None and session.skipped_no_odom == 2
    assert session.finish() == (False, 'nothing taught yet: no frame with odometry came')
    assert not (tmp_path / 'taught').exists()


def test_a_teach_never_writes_over_an_existing_folder(tmp_path):
    (tmp_path / 'taught').mkdir()
    with pytest.raises(ValueError, match='exists already'):
        _session(tmp_path)


def test_the_estimate_gives_a_key_its_own_plane_where_the_motion_shows_it(tmp_path):
    # The paper's wall seen from the paper's path, which is oblique to the wall's normal: the
    # parallax the estimate needs (driving straight at a wall gives none).
    from dhc_ros.core.homography import plane_in_camera
    from dhc_ros.core.render import PlaneRenderer

    sc = paper_scenario()
    renderer = PlaneRenderer(sc, load_texture('motorcycle_left'))
    session = _session(tmp_path, estimate=True)
    a, b = np.array(sc.start), np.array(sc.goal)
    poses = [a + (b - a) * s for s in np.linspace(0, 1, 121)]
    for i, pose in enumerate(poses):
        t = i / 10.0
        session.on_odometry(tuple(pose), t)
        img = np.asarray(renderer.render(pose).mean(axis=2), dtype=np.uint8)
        session.on_frame(img, t, _teacher(renderer))
    ok, message = session.finish()
    assert ok, message
    route = load_route(tmp_path / 'taught')
    sources = session.planes.sources
    assert 'estimate' in sources or 'estimate n' in sources, sources
    for k, (key, source) in enumerate(zip(route.keys, sources, strict=True)):
        n_true, d_true = plane_in_camera(sc.plane, key.pose)
        if source.startswith('estimate'):
            assert math.degrees(math.acos(min(1.0, float(np.dot(key.n, n_true))))) < 3.0, (k, key.n, n_true)
        if source == 'estimate':
            assert key.d == pytest.approx(d_true, rel=0.05)
        else:
            assert key.d == 5.0  # the parameters' d where d was not estimated


def test_key_planes_refuse_a_plane_that_faces_away():
    from dhc_ros.behavior.route_teach import KeyPlanes

    with pytest.raises(ValueError, match='n3 > 0'):
        KeyPlanes(((0.0, 0.0, -1.0), 2.0))
    with pytest.raises(ValueError, match='d must be > 0'):
        KeyPlanes(((0.0, 0.0, 1.0), 0.0))


def test_the_tracker_parameters_spell_out_the_teach_defaults():
    import dataclasses

    from dhc_ros.params.tracker_params import TEACH_DEFAULTS

    assert TEACH_DEFAULTS == {f.name: f.default for f in dataclasses.fields(TeachConfig)}


def test_the_inlier_region_of_a_key_is_the_plane_the_fit_followed(tmp_path):
    # Two walls side by side, at 6 m and 9 m: the tracked features of the nearer, larger one
    # win the fit, and a key's region (the hull of its inliers) stays on it.
    from dhc_ros.behavior.route_teach import INLIER_REGION

    face = rot_z(math.pi)
    near = TexturedRect('near', (WALL_X, 1.5, 0.0), face, (6.0, 7.0), load_texture('motorcycle_left'))
    far = TexturedRect('far', (WALL_X + 3.0, -3.0, 0.0), face, (6.0, 7.0), load_texture('astronaut'))
    r = WorldRenderer([near, far], CAMERA)
    teacher = RouteTeacher(CAMERA.K, TrackerConfig(), TeachConfig(key_error=0.15))
    for x in np.linspace(0.0, 2.0, 21):
        pose = (float(x), 0.0, 0.0)
        teacher.on_frame(r.render(pose, mono=True), pose, ((0.0, 0.0, 1.0), WALL_X - x, INLIER_REGION))
    teacher.finish()
    keys = [k for k, _ in teacher.keys()]
    assert keys[0].region is None  # the first key has no tracking to take a hull from
    later = [k for k in keys[1:] if k.region is not None]
    assert later, [k.region for k in keys]
    for key in later:
        labels = r.labels(key.pose)
        mask = np.zeros(labels.shape, np.uint8)
        cv2.fillPoly(mask, [np.round(np.asarray(key.region)).astype(np.int32)], 1)
        on_near = (labels[mask > 0] == 0).mean()
        assert on_near > 0.9, on_near
