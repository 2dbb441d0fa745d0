"""Tests of dhc_ros.core.feature_tracker and tracker_gates: the tracker's accuracy, its gates and its helpers.

Accuracy is measured on the simulator's own images (core.render) along the paper's
start-to-goal path, against the analytic H of the poses.
"""

import functools

import cv2
import numpy as np
import pytest

from dhc_ros.core.control import ControllerConfig, direct_command
from dhc_ros.core.feature_tracker import Tracker, spread_indices
from dhc_ros.core.homography import euclidean_homography
from dhc_ros.core.render import PlaneRenderer, load_texture
from dhc_ros.core.robust_fit import Fit
from dhc_ros.core.scenario import CAMERAS, Scenario
from dhc_ros.core.tracker_config import GATES, TrackerConfig, available_detectors, set_opencv_threads
from dhc_ros.core.tracker_gates import gate_failure

cv2.setNumThreads(1)
PHOTOS = ('motorcycle_left', 'astronaut', 'coffee')
CAMS = ('tum_freiburg1', 'tum_freiburg3')


@functools.cache
def renderer(photo: str, cam: str = 'tum_freiburg1') -> PlaneRenderer:
    return PlaneRenderer(Scenario(camera=CAMERAS[cam]), load_texture(photo))


def view(r: PlaneRenderer, pose) -> np.ndarray:
    return cv2.cvtColor(r.render(np.asarray(pose, float)), cv2.COLOR_BGR2GRAY)


def true_h(r: PlaneRenderer, pose) -> np.ndarray:
    sc = r.scenario
    return euclidean_homography(sc.goal, np.asarray(pose, float), sc.plane)


def paper_path(sc: Scenario, n: int = 20) -> list[np.ndarray]:
    """Straight line from start to goal, yaw interpolated, n poses including both ends."""
    s, g = np.array(sc.start), np.array(sc.goal)
    return [s + (g - s) * k / (n - 1) for k in range(n)]


# -- helpers --------------------------------------------------------------------------------

def test_spread_indices_covers_the_grid_deterministically():
    rng = np.random.default_rng(6)
    # Most points crowd one corner; the spread pick must still reach every occupied cell.
    pts = np.vstack([rng.uniform(0, 80, (500, 2)), rng.uniform([80, 80], [640, 480], (60, 2))])
    pick = spread_indices(pts, 100, 640, 480)
    assert len(pick) == 100 and len(set(pick.tolist())) == 100
    assert np.array_equal(pick, spread_indices(pts, 100, 640, 480))
    cells = lambda p: {(int(x * 8 / 640), int(y * 6 / 480)) for x, y in p}  # noqa: E731
    assert cells(pts[pick]) == cells(pts)
    assert np.array_equal(spread_indices(pts[:50], 100, 640, 480), np.arange(50))


def make_fit(**kw):
    base = dict(G=np.eye(3), H=np.eye(3), inliers=np.ones(100, bool), n_inliers=100, inlier_ratio=1.0,
                rms=0.2, condition=2.0, planar_residual=0.01)
    base.update(kw)
    return Fit(**base)


@pytest.mark.parametrize('gate, fit_kw', [
    ('min_inliers', dict(n_inliers=24)),
    ('min_inlier_ratio', dict(inlier_ratio=0.49)),
    ('max_rms_px', dict(rms=1.6)),
    ('max_rms_px', dict(rms=float('nan'))),
    ('max_condition', dict(condition=101.0)),
    ('max_planar_residual', dict(planar_residual=0.11)),
])
def test_each_fit_gate_names_itself(gate, fit_kw):
    assert gate_failure(make_fit(), TrackerConfig()) == (None, '')
    name, reason = gate_failure(make_fit(**fit_kw), TrackerConfig())
    assert name == gate and gate in reason


def test_tracker_params_are_validated_naming_the_parameter():
    for bad, name in [(dict(detector='surf'), 'detector'), (dict(lk_window=16), 'lk_window'),
                      (dict(max_tracks=10), 'max_tracks'), (dict(anchor_corners=10), 'anchor_corners'),
                      (dict(min_inliers=3), 'min_inliers'),
                      (dict(ratio=0.0), 'ratio'), (dict(matcher='flann'), 'matcher'),
                      (dict(min_contrast=float('nan')), 'min_contrast')]:
        with pytest.raises(ValueError, match=name):
            TrackerConfig(**bad)


# -- the tracker on the simulator's images ----------------------------------------------------

def command_error(h_est, h_true, cfg):
    lim = np.array([cfg.limits.vx_max, cfg.limits.vy_max, cfg.limits.wz_max])
    a, b = direct_command(h_est, cfg).as_array(), direct_command(h_true, cfg).as_array()
    return float(np.max(np.abs(a - b) / lim))


@pytest.mark.parametrize('cam', CAMS)
@pytest.mark.parametrize('photo', PHOTOS)
def test_accuracy_along_the_paper_path(photo, cam):
    r = renderer(photo, cam)
    sc = r.scenario
    tracker = Tracker(view(r, sc.goal), sc.camera.K)
    cfg = ControllerConfig()
    errors, cmd_errors, paths = [], [], []
    for pose in paper_path(sc, 20):
        res = tracker.process(view(r, pose))
        assert res.state == 'tracking', (pose, res.gate, res.reason)
        errors.append(np.linalg.norm(res.H - true_h(r, pose)))
        cmd_errors.append(command_error(res.H, true_h(r, pose), cfg))
        paths.append(res.path)
    assert np.median(errors) <= 0.01, errors
    assert np.max(errors) <= 0.05, errors
    assert np.max(cmd_errors) <= 0.05, cmd_errors
    # One detection at the start, then optical flow (with anchoring when it drifts).
    assert paths[0] == 'detect' and paths.count('track') >= 15


@pytest.mark.parametrize('photo', ['motorcycle_left', 'coffee'])
def test_accuracy_with_sensor_noise(photo):
    r = renderer(photo)
    sc = r.scenario
    rng = np.random.default_rng(11)

    def noisy(pose):
        img = view(r, pose).astype(float) + rng.normal(0.0, 3.0, (480, 640))
        return np.clip(np.round(img), 0, 255).astype(np.uint8)

    tracker = Tracker(noisy(sc.goal), sc.camera.K)
    errors = []
    for pose in paper_path(sc, 20):
        res = tracker.process(noisy(pose))
        assert res.state == 'tracking', res.reason
        errors.append(np.linalg.norm(res.H - true_h(r, pose)))
    assert np.median(errors) <= 0.01 and np.max(errors) <= 0.05, errors


def test_anchoring_seeks_anchor_corners_and_tracking_carries_max_tracks():
    r = renderer('motorcycle_left')
    sc = r.scenario
    p = TrackerConfig(max_tracks=60, anchor_corners=180)
    tracker = Tracker(view(r, sc.goal), sc.camera.K, p)
    s, g = np.array(sc.start), np.array(sc.goal)
    first = tracker.process(view(r, 0.5 * (s + g)))
    assert first.path == 'detect' and first.anchored
    assert p.max_tracks < first.n_points <= p.anchor_corners
    nxt = tracker.process(view(r, 0.5 * (s + g) + (0.01, 0.0, 0.0)))
    assert nxt.path == 'track' and not nxt.anchored and nxt.n_points <= p.max_tracks


def test_most_frames_take_the_tracking_path_at_camera_rate():
    r = renderer('motorcycle_left')
    sc = r.scenario
    tracker = Tracker(view(r, sc.goal), sc.camera.K)
    # 1.5 m of the path in 60 frames: 2.5 cm per frame, about 30 Hz at 0.75 m/s.
    s, g = np.array(sc.start), np.array(sc.goal)
    d = (g - s) / np.linalg.norm((g - s)[:2])
    results = [tracker.process(view(r, s + 0.025 * k * d)) for k in range(60)]
    assert all(res.state == 'tracking' for res in results)
    plain = [res for res in results if res.path == 'track' and not res.anchored]
    assert len(plain) >= 50
    assert [res.path for res in results].count('detect') == 1
    # Anchoring every anchor_interval tracked frames keeps the drift bounded.
    err = [np.linalg.norm(res.H - true_h(r, s + 0.025 * k * d)) for k, res in enumerate(results)]
    assert max(err) < 0.01


def test_results_are_deterministic_for_an_image_sequence():
    r = renderer('coffee')
    sc = r.scenario
    frames = [view(r, p) for p in paper_path(sc, 8)]
    runs = []
    for _ in range(2):
        tracker = Tracker(view(r, sc.goal), sc.camera.K)
        runs.append([tracker.process(f) for f in frames])
    for a, b in zip(*runs, strict=True):
        assert a.path == b.path and a.n_inliers == b.n_inliers
        assert np.array_equal(a.H, b.H)


def test_tracker_does_not_depend_on_the_callers_frame_buffer():
    r = renderer('motorcycle_left')
    sc = r.scenario
    poses = paper_path(sc, 20)[14:18]
    a, b = Tracker(view(r, sc.goal), sc.camera.K), Tracker(view(r, sc.goal), sc.camera.K)
    buf = np.empty((480, 640), np.uint8)
    for pose in poses:
        img = view(r, pose)
        buf[:] = img  # a driver writing every frame into the same array
        ra, rb = a.process(buf), b.process(img.copy())
        assert np.array_equal(ra.H, rb.H)


@pytest.fixture(scope='module')
def near():
    """A tracker locked on the goal from a pose near it, and that pose's frame."""
    r = renderer('motorcycle_left')
    pose = np.array([1.0, 1.2, 0.1])
    return r, pose, view(r, pose)


def locked_tracker(r, frame):
    tracker = Tracker(view(r, r.scenario.goal), r.scenario.camera.K)
    assert tracker.process(frame).state == 'tracking'
    return tracker


def check_lost(r, frame, good, gates):
    """The frame is refused by a fresh tracker and by one that was tracking; it recovers."""
    for tracker in (Tracker(view(r, r.scenario.goal), r.scenario.camera.K), locked_tracker(r, good)):
        res = tracker.process(frame)
        assert res.state == 'lost' and res.H is None and res.gate in gates, (res.gate, res.reason)
        assert res.reason
        assert tracker.process(good).state == 'tracking'


def test_frame_of_another_scene_is_refused(near):
    r, pose, frame = near
    other = view(renderer('camera'), pose)
    check_lost(r, other, frame, {'min_match_inliers', 'min_inliers'})


def test_strongly_blurred_frame_is_refused_mildly_blurred_still_passes(near):
    r, pose, frame = near
    check_lost(r, cv2.GaussianBlur(frame, (0, 0), 8.0), frame, {'min_match_inliers', 'min_inliers'})
    res = locked_tracker(r, frame).process(cv2.GaussianBlur(frame, (0, 0), 1.5))
    assert res.state == 'tracking' and np.linalg.norm(res.H - true_h(r, pose)) < 0.01


def test_dark_frame_is_refused_by_min_contrast(near):
    r, pose, frame = near
    for gain in (0.1, 0.03, 0.0):
        check_lost(r, (frame * gain).astype(np.uint8), frame, {'min_contrast'})
    # A dimmer exposure is not dark: the anchoring matches brightness to the goal's.
    res = locked_tracker(r, frame).process((frame * 0.5).astype(np.uint8))
    assert res.state == 'tracking' and np.linalg.norm(res.H - true_h(r, pose)) < 0.01


@pytest.mark.parametrize('photo', ['motorcycle_left', 'coffee'])
def test_target_half_out_of_view_still_passes(photo):
    r = renderer(photo)
    sc = r.scenario
    tracker = Tracker(view(r, sc.goal), sc.camera.K)
    goal_view = np.array(sc.goal)
    # Turned right at the goal position: about half of the goal's view leaves the image.
    for dpsi in (-0.35, -0.5):
        pose = goal_view + (0.0, 0.0, dpsi)
        tracker.reset()
        res = tracker.process(view(r, pose))
        assert res.state == 'tracking', res.reason
        assert np.linalg.norm(res.H - true_h(r, pose)) < 0.01
        # Only the goal points in view were used: all of them lie in the image.
        assert np.all((res.pts_cur >= 0) & (res.pts_cur <= [639, 479]))


@pytest.mark.parametrize('gate, value', [
    ('min_inliers', 100000), ('max_rms_px', 1e-6), ('max_condition', 1.0), ('max_planar_residual', 1e-9),
    ('min_match_inliers', 100000),
])
def test_each_gate_parameter_refuses_a_good_frame_when_set_beyond_it(near, gate, value):
    r, _, frame = near
    params = TrackerConfig(**{gate: value, **({'min_tracks': 4} if gate == 'min_inliers' else {})})
    tracker = Tracker(view(r, r.scenario.goal), r.scenario.camera.K, params)
    res = tracker.process(frame)
    assert res.state == 'lost' and res.gate == gate and res.H is None
    assert gate in GATES


def test_goal_with_too_few_features_is_refused_and_bad_images_raise():
    k = Scenario().camera.K
    flat = np.full((480, 640), 128, np.uint8)
    with pytest.raises(ValueError, match='fewer than min_goal_features'):
        Tracker(flat, k)
    r = renderer('motorcycle_left')
    tracker = Tracker(view(r, r.scenario.goal), k)
    with pytest.raises(ValueError, match='fewer than min_goal_features'):
        tracker.set_goal(flat)
    assert tracker.has_goal  # the old goal stays
    with pytest.raises(ValueError, match='8-bit grayscale'):
        tracker.process(np.zeros((480, 640, 3), np.uint8))
    with pytest.raises(ValueError, match='differs from the goal'):
        tracker.process(np.zeros((240, 320), np.uint8))
    res = Tracker(None, k).process(flat)
    assert res.state == 'no_goal' and res.path == 'none' and res.H is None


@pytest.mark.parametrize('detector', available_detectors())
@pytest.mark.parametrize('matcher', ['ratio', 'cross'])
def test_every_detector_and_matcher_tracks(near, detector, matcher):
    r, pose, frame = near
    tracker = Tracker(view(r, r.scenario.goal), r.scenario.camera.K,
                      TrackerConfig(detector=detector, matcher=matcher))
    res = tracker.process(frame)
    assert res.state == 'tracking' and res.path == 'detect'
    assert np.linalg.norm(res.H - true_h(r, pose)) < 0.01


def test_set_opencv_threads_zero_is_the_default_not_sequential():
    before = cv2.getNumThreads()
    try:
        cv2.setNumThreads(-1)
        default = cv2.getNumThreads()
        assert set_opencv_threads(1) == default and cv2.getNumThreads() == 1
        assert set_opencv_threads(0) == 1 and cv2.getNumThreads() == default
        with pytest.raises(ValueError, match='opencv_threads must be >= 0'):
            set_opencv_threads(-2)
    finally:
        cv2.setNumThreads(before)
