"""behavior.route_repeat through TrackerPipeline: the nearest key starts, keys hand over in order,
and every homography leaves tagged with the key (and plane) it was computed against."""

import dataclasses
import functools
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from dhc_ros.behavior.route import RouteKey, write_route
from dhc_ros.behavior.tracker_pipeline import CameraIntrinsics, TrackerPipeline
from dhc_ros.core.homography import euclidean_homography, plane_in_camera
from dhc_ros.core.render import PlaneRenderer, load_texture
from dhc_ros.core.route_follower import FollowConfig
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.params.tracker_params import TABLE, TrackerSettings

SC = paper_scenario()
# Four keys on the way to the paper's goal, 0.28-0.4 apart in ||H - I||.
KEYS = [np.array(k) for k in ((-1.0, -1.0, 0.4), (0.0, 0.0, 0.27), (1.0, 1.0, 0.14), tuple(SC.goal))]
# Before key 0, farther from it than switch_tolerance: key 0 is the current key there.
BEFORE = np.array((-2.2, -2.2, 0.55))


@functools.cache
def renderer() -> PlaneRenderer:
    return PlaneRenderer(SC, load_texture('motorcycle_left'))


def gray(pose) -> np.ndarray:
    return cv2.cvtColor(renderer().render(pose), cv2.COLOR_BGR2GRAY)


def frame(pose, t: float):
    img = gray(pose)
    header = SimpleNamespace(stamp=SimpleNamespace(sec=int(t), nanosec=int((t % 1) * 1e9)), frame_id='camera')
    return SimpleNamespace(header=header, height=img.shape[0], width=img.shape[1], encoding='mono8',
                           is_bigendian=0, step=img.shape[1], data=img.tobytes())


def key(k: int, pose, region=None) -> RouteKey:
    n, d = plane_in_camera(SC.plane, pose)
    return RouteKey(f'key_{k:03d}.png', tuple(float(v) for v in pose), tuple(float(v) for v in n), float(d),
                    region)


@pytest.fixture(scope='module')
def route_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp('routes') / 'approach'
    keys = [key(k, p) for k, p in enumerate(KEYS)]
    write_route(folder, keys, {k.image: gray(p) for k, p in zip(keys, KEYS, strict=False)})
    return str(folder)


def pipeline(route_dir, reverse=False, start=True, **follow) -> TrackerPipeline:
    pipe = TrackerPipeline(TrackerSettings.from_parameters(TABLE.resolve({})))
    cam = SC.camera
    pipe.set_camera(CameraIntrinsics.from_matrix(cam.K, cam.width, cam.height))
    pipe.load_route(route_dir, FollowConfig(**follow), reverse, start)
    return pipe


def drive(pipe, poses, t0=0.0, dt=1 / 30):
    """Each pose's frame through the pipeline: the outcomes."""
    return [pipe.on_image(frame(p, t0 + i * dt)) for i, p in enumerate(poses)]


def path(a, b, n):
    return [np.asarray(a) + (np.asarray(b) - np.asarray(a)) * s for s in np.linspace(0.0, 1.0, n)]


def test_the_start_is_the_nearest_tracked_key_and_its_plane_travels_with_h(route_dir):
    pipe = pipeline(route_dir)
    near_two = KEYS[2] + [-0.05, -0.04, 0.02]
    out = drive(pipe, [near_two])[0]
    assert out.route_tag is not None and out.route_tag.key == 2
    assert not out.route_tag.final
    n, d = plane_in_camera(SC.plane, KEYS[2])
    np.testing.assert_allclose(out.route_tag.n, n, atol=1e-9)
    assert out.route_tag.d == pytest.approx(d)
    np.testing.assert_allclose(out.H, euclidean_homography(KEYS[2], near_two, SC.plane), atol=0.01)
    assert 'started at key 2' in out.route.events[0]
    # That close (||H - I|| below switch_tolerance) key 2 is passed at once: key 3 takes over.
    assert 'key 2 passed' in out.route.events[1]
    assert pipe.status(out.result).fields['route_key'] == '3'


@pytest.mark.parametrize('reverse', [False, True], ids=['forwards', 'homing'])
def test_keys_hand_over_in_order_and_every_h_is_against_its_own_key(route_dir, reverse):
    order = [3, 2, 1, 0] if reverse else [0, 1, 2, 3]
    pipe = pipeline(route_dir, reverse)
    poses = []
    for a, b in zip(order, order[1:], strict=False):
        poses += path(KEYS[a], KEYS[b], 12)[:-1]
    poses += [KEYS[order[-1]]] * 3
    outs = drive(pipe, poses)
    tags = [(o.route_tag, p) for o, p in zip(outs, poses, strict=True) if o.route_tag is not None]
    assert len(tags) == len(poses)  # every frame tracked and published
    used = [t.key for t, _ in tags]
    assert used[0] == order[0] and used[-1] == order[-1]
    # Never back, never a key skipped.
    assert all(order.index(b) - order.index(a) in (0, 1) for a, b in zip(used, used[1:], strict=False))
    assert set(used) == set(order)
    # The final flag only on the last key of the order; each H is against the key it is tagged with.
    assert all(t.final == (t.key == order[-1]) for t, _ in tags)
    for (t, p), o in zip(tags, outs, strict=True):
        np.testing.assert_allclose(o.H, euclidean_homography(KEYS[t.key], p, SC.plane), atol=0.02)
    assert len(pipe.route.follower.switches) == 3


def test_pause_withholds_every_h_and_start_resumes(route_dir):
    pipe = pipeline(route_dir)
    assert drive(pipe, [BEFORE])[0].route_tag.key == 0
    assert pipe.route.pause()[0]
    out = drive(pipe, [BEFORE], t0=0.1)[0]
    assert out.H is None and out.route_tag is None and 'paused' in out.route.withheld
    assert pipe.status(out.result).fields['state'] == 'route_paused'
    ok, message = pipe.route.start()
    assert ok and 'resumed at key 0' in message
    assert drive(pipe, [BEFORE], t0=0.2)[0].route_tag.key == 0


def test_stop_forgets_the_position_and_start_searches_again(route_dir):
    pipe = pipeline(route_dir, start=False)
    out = drive(pipe, [KEYS[1]])[0]
    assert out.H is None and 'idle' in out.route.withheld  # not started: nothing leaves
    assert pipe.route.start()[0]
    assert drive(pipe, [KEYS[1]], t0=0.1)[0].route_tag.key == 1
    assert pipe.route.stop()[0]
    assert not pipe.route.stop()[0]  # stopping twice says so
    pipe.route.start()
    assert drive(pipe, [KEYS[2]], t0=0.2)[0].route_tag.key == 2


def test_a_key_out_of_sight_is_lost_after_the_timeout_and_resumes_when_seen(route_dir):
    pipe = pipeline(route_dir, lost_timeout=0.3)
    drive(pipe, [BEFORE])
    blank = np.zeros_like(gray(BEFORE))
    msg = frame(BEFORE, 0.1)
    msg.data = blank.tobytes()
    assert pipe.on_image(msg).H is None
    events = pipe.route.on_tick(0.5)
    assert pipe.route.state == 'lost' and 'key 0 lost' in events[0]
    out = drive(pipe, [BEFORE], t0=0.6)[0]
    assert out.route_tag.key == 0 and pipe.route.state == 'following'
    assert any('tracked again' in e for e in out.route.events)


def test_the_goal_features_of_a_key_lie_inside_its_region(tmp_path):
    h, w = SC.camera.height, SC.camera.width
    left = ((0.0, 0.0), (w / 2, 0.0), (w / 2, h - 1.0), (0.0, h - 1.0))
    keys = [key(0, KEYS[0], left), key(1, KEYS[1])]
    write_route(tmp_path / 'r', keys, {k.image: gray(p) for k, p in zip(keys, KEYS, strict=False)})
    pipe = pipeline(str(tmp_path / 'r'))
    corners = pipe.route.trackers[0]._goal_corners
    # Found inside the mask; the sub-pixel refinement may move a corner by a few pixels.
    assert corners.shape[0] > 20 and corners[:, 0].max() <= w / 2 + 5
    assert pipe.route.trackers[1]._goal_corners[:, 0].max() > w / 2 + 50  # no region: the whole image


def test_a_route_whose_keys_differ_in_size_or_texture_is_refused_naming_it(tmp_path):
    keys = [key(0, KEYS[0]), key(1, KEYS[1])]
    small = cv2.resize(gray(KEYS[1]), (320, 240))
    write_route(tmp_path / 'sizes', keys, {keys[0].image: gray(KEYS[0]), keys[1].image: small})
    with pytest.raises(ValueError, match='differ in size'):
        pipeline(str(tmp_path / 'sizes'))
    flat = np.full_like(gray(KEYS[1]), 128)
    write_route(tmp_path / 'flat', keys, {keys[0].image: gray(KEYS[0]), keys[1].image: flat})
    with pytest.raises(ValueError, match=r'key 1 \(key_001.png\).*min_goal_features'):
        pipeline(str(tmp_path / 'flat'))


def test_a_capture_is_refused_while_repeating_a_route(route_dir):
    pipe = pipeline(route_dir)
    out = pipe.on_image(frame(KEYS[0], 0.0), capture=True)
    assert out.capture[0] is False and 'route' in out.capture[1]


def test_the_camera_must_be_the_keys_one(route_dir):
    pipe = TrackerPipeline(TrackerSettings.from_parameters(TABLE.resolve({})))
    cam = dataclasses.replace(SC.camera)
    pipe.set_camera(CameraIntrinsics.from_matrix(cam.K, 320, 240))
    with pytest.raises(ValueError, match='key image is 640x480 but camera_info says 320x240'):
        pipe.load_route(route_dir, FollowConfig())


def test_lost_long_enough_the_repeat_goes_on_from_the_nearest_key(route_dir):
    from dhc_ros.behavior.route_repeat import RESEARCH_AFTER

    near_two = KEYS[2] + [-0.6, -0.5, 0.03]
    blank = frame(BEFORE, 0.1)
    blank.data = bytes(len(blank.data))  # the view blocked
    for wait, key in ((RESEARCH_AFTER / 2, 0), (RESEARCH_AFTER, 2)):
        pipe = pipeline(route_dir)
        assert drive(pipe, [BEFORE])[0].route_tag.key == 0
        pipe.on_image(blank)
        pipe.route.on_tick(0.7)
        assert pipe.route.state == 'lost'
        out = drive(pipe, [near_two], t0=0.7 + wait)[0]
        # Soon after, only the current key is tried (it sees the same wall: tracked again, key 0);
        # lost for RESEARCH_AFTER, every key is, and the nearest goes on.
        assert out.route_tag.key == key and pipe.route.state == 'following'
        assert any('found again at key 2' in e for e in out.route.events) == (key == 2), out.route.events
