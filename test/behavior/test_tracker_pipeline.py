"""TrackerPipeline's image input: compressed messages, processing at a reduced width, the saved goal."""

import dataclasses
import functools
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
import yaml

from dhc_ros.behavior.tracker_pipeline import DROP_KINDS, CameraIntrinsics, TrackerPipeline, goal_sidecar_path
from dhc_ros.bench.tracker_bench import camera_720p
from dhc_ros.core.homography import euclidean_homography
from dhc_ros.core.image_scale import scale_intrinsics
from dhc_ros.core.render import PlaneRenderer, load_texture
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.params.files import load_parameter_files, overrides_for
from dhc_ros.params.tracker_params import TABLE, TrackerSettings

SC = paper_scenario()
POSE = np.array(SC.goal) + [-0.5, -0.4, 0.06]


def settings(**overrides) -> TrackerSettings:
    return TrackerSettings.from_parameters(TABLE.resolve(overrides))


@functools.cache
def renderer(hd: bool = False) -> PlaneRenderer:
    sc = dataclasses.replace(SC, camera=camera_720p()) if hd else SC
    return PlaneRenderer(sc, load_texture('motorcycle_left'))


def gray(pose, hd=False) -> np.ndarray:
    return cv2.cvtColor(renderer(hd).render(pose), cv2.COLOR_BGR2GRAY)


def raw(img: np.ndarray):
    return SimpleNamespace(header=None, height=img.shape[0], width=img.shape[1], encoding='mono8',
                           is_bigendian=0, step=img.shape[1], data=img.tobytes())


def jpeg(img: np.ndarray, fmt='mono8; jpeg compressed mono8'):
    ok, buf = cv2.imencode('.jpg', img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return SimpleNamespace(header=None, format=fmt, data=buf.tobytes())


def truth(pose) -> np.ndarray:
    return euclidean_homography(SC.goal, pose, SC.plane)


def test_compressed_frames_track_and_bad_ones_are_dropped_by_kind():
    assert {'format', 'decode', 'layout'} <= set(DROP_KINDS)
    pipe = TrackerPipeline(settings())
    pipe.set_camera(CameraIntrinsics.from_matrix(SC.camera.K, 640, 480))
    assert pipe.set_goal(gray(SC.goal), 'test') is None
    out = pipe.on_image(jpeg(gray(POSE)))
    assert out.H is not None and np.linalg.norm(out.H - truth(POSE)) < 0.01
    junk = SimpleNamespace(header=None, format='jpeg', data=b'\xff\xd8junk')
    assert pipe.on_image(junk).dropped[0] == 'decode'
    assert pipe.on_image(jpeg(gray(POSE), '16UC1; compressedDepth png')).dropped[0] == 'format'
    st = pipe.status(None).fields
    assert st['dropped_decode'] == '1' and st['dropped_format'] == '1' and st['dropped'] == '2'
    assert st['skipped'] == '0'


def test_a_720p_camera_processed_at_640_gives_the_full_resolution_h():
    cam = camera_720p()
    full = TrackerPipeline(settings())
    half = TrackerPipeline(settings(process_width=640))
    for pipe in (full, half):
        pipe.set_camera(CameraIntrinsics.from_matrix(cam.K, 1280, 720))
        assert pipe.set_goal(gray(SC.goal, hd=True), 'test') is None
    assert half.tracker.goal_image.shape == (360, 640) and half.goal_native.shape == (720, 1280)
    np.testing.assert_allclose(half.tracker.K, scale_intrinsics(cam.K, 0.5, 0.5))
    np.testing.assert_allclose(full.tracker.K, cam.K)
    for d in ([-0.8, -0.6, 0.1], [-0.5, -0.4, 0.06], [-0.2, -0.1, 0.02]):
        pose = np.array(SC.goal) + d
        a, b = full.on_image(jpeg(gray(pose, hd=True))), half.on_image(jpeg(gray(pose, hd=True)))
        assert a.H is not None and b.H is not None
        assert b.gray.shape == (360, 640)
        assert np.linalg.norm(a.H - truth(pose)) < 0.01 and np.linalg.norm(b.H - truth(pose)) < 0.01
    # A frame of another native size is refused in native pixels, before any scaling.
    out = half.on_image(raw(gray(POSE)))
    assert out.dropped[0] == 'size' and '640x480' in out.dropped[1] and '1280x720' in out.dropped[1]


@pytest.mark.parametrize('width', [1282, 1281])
def test_a_jpeg_a_pixel_wider_than_camera_info_is_refused_in_native_pixels(width):
    # Decoded reduced (1282) or whole (1281, no exact 1/2): the size check sees the native size.
    cam = camera_720p()
    pipe = TrackerPipeline(settings(process_width=640))
    pipe.set_camera(CameraIntrinsics.from_matrix(cam.K, 1280, 720))
    assert pipe.set_goal(gray(SC.goal, hd=True), 'test') is None
    wide = cv2.copyMakeBorder(gray(POSE, hd=True), 0, 0, 0, width - 1280, cv2.BORDER_REPLICATE)
    out = pipe.on_image(jpeg(wide))
    assert out.dropped[0] == 'size' and f'{width}x720' in out.dropped[1] and '1280x720' in out.dropped[1]


def test_intrinsics_parameter_is_scaled_too_until_camera_info_comes():
    cam = camera_720p()
    pipe = TrackerPipeline(settings(process_width=320, intrinsics=[cam.fx, cam.fy, cam.cx, cam.cy]))
    assert pipe.set_goal(gray(SC.goal, hd=True), 'test') is None
    np.testing.assert_allclose(pipe.tracker.K, scale_intrinsics(cam.K, 0.25, 0.25))


def test_capture_saves_the_goal_and_a_new_pipeline_loads_it(tmp_path):
    path = str(tmp_path / 'goal.png')
    pipe = TrackerPipeline(settings(goal_source='capture', goal_save_file=path, process_width=320))
    pipe.set_camera(CameraIntrinsics.from_matrix(SC.camera.K, 640, 480))
    out = pipe.on_image(raw(gray(SC.goal)), capture=True)
    assert out.capture[0] and 'saved to' in out.capture[1], out.capture
    assert sorted(p.name for p in tmp_path.iterdir()) == ['goal.png', 'goal.yaml']  # no temporary left
    # Saved at its native size, whatever the processing width.
    np.testing.assert_array_equal(cv2.imread(path, cv2.IMREAD_GRAYSCALE), gray(SC.goal))
    doc = yaml.safe_load(open(goal_sidecar_path(path)))
    assert (doc['image_width'], doc['image_height']) == (640, 480) and doc['intrinsics'] == 'camera_info'
    np.testing.assert_allclose(np.reshape(doc['camera_matrix']['data'], (3, 3)), SC.camera.K)
    assert pipe.status(None).fields['goal_saved'] == path

    again = TrackerPipeline(settings(goal_source='file', goal_image_file=path))
    again.load_goal_file(path)
    assert again.goal_calibration is not None and again.goal_calibration.width == 640
    again.set_camera(CameraIntrinsics.from_matrix(SC.camera.K, 640, 480))
    assert again.goal_camera_problem() is None
    out = again.on_image(raw(gray(POSE)))
    assert out.H is not None and np.linalg.norm(out.H - truth(POSE)) < 0.01


def saved(tmp_path) -> str:
    path = str(tmp_path / 'goal.png')
    pipe = TrackerPipeline(settings(goal_save_file=path))
    pipe.set_camera(CameraIntrinsics.from_matrix(SC.camera.K, 640, 480))
    assert pipe.on_image(raw(gray(SC.goal)), capture=True).capture[0]
    return path


def test_a_goal_file_whose_calibration_does_not_match_is_refused(tmp_path):
    path = saved(tmp_path)
    side = goal_sidecar_path(path)
    doc = yaml.safe_load(open(side))
    # Another image under the same name: its SHA-256 is not the recorded one.
    cv2.imwrite(path, cv2.flip(gray(SC.goal), 1))
    with pytest.raises(ValueError, match='SHA-256'):
        TrackerPipeline(settings()).load_goal_file(path)
    cv2.imwrite(path, cv2.resize(gray(SC.goal), (320, 240)))
    with pytest.raises(ValueError, match='320x240 but its calibration .* says 640x480'):
        TrackerPipeline(settings()).load_goal_file(path)
    open(side, 'w').write('image_width: [')
    with pytest.raises(ValueError, match='cannot be read'):
        TrackerPipeline(settings()).load_goal_file(path)
    assert doc['image_sha256']


def test_a_camera_other_than_the_goals_is_named(tmp_path):
    path = saved(tmp_path)
    pipe = TrackerPipeline(settings())
    pipe.load_goal_file(path)
    k = SC.camera.K.copy()
    k[0, 0] *= 1.2
    pipe.set_camera(CameraIntrinsics.from_matrix(k, 640, 480))
    assert 'differs from the K the goal was saved with' in pipe.goal_camera_problem()
    pipe.set_camera(CameraIntrinsics.from_matrix(SC.camera.K, 1280, 960))
    assert 'saved from a 640x480 camera' in pipe.goal_camera_problem()


def test_a_failed_save_keeps_the_goal_and_says_so(tmp_path):
    path = str(tmp_path / 'missing' / 'goal.png')
    pipe = TrackerPipeline(settings(goal_save_file=path))
    ok, message = pipe.on_image(raw(gray(SC.goal)), capture=True).capture
    assert ok and pipe.tracker.has_goal and 'NOT saved' in message
    assert pipe.status(None).fields['goal_saved'].startswith('failed:')


def test_goal_save_file_must_be_png():
    with pytest.raises(ValueError, match='goal_save_file must name a .png'):
        settings(goal_save_file='/tmp/goal.jpg')


def test_the_saved_calibration_carries_the_lens_distortion(tmp_path):
    path = str(tmp_path / 'goal.png')
    pipe = TrackerPipeline(settings(goal_source='capture', goal_save_file=path))
    pipe.set_camera(CameraIntrinsics.from_matrix(SC.camera.K, 640, 480, 'plumb_bob',
                                                 [-0.28, 0.07, 0.0, 0.0, 0.0]))
    assert pipe.on_image(raw(gray(SC.goal)), capture=True).capture[0]
    doc = yaml.safe_load(open(goal_sidecar_path(path)))
    assert doc['distortion_model'] == 'plumb_bob'
    assert doc['distortion_coefficients']['data'] == [-0.28, 0.07, 0.0, 0.0, 0.0]


# -- fail-safe defaults: the shipped parameter files never track without a calibration ------------
CONFIG = Path(__file__).resolve().parents[2] / 'config'
SHIPPED = ['tracker.yaml', 'controller.yaml', 'sim.yaml', 'robot/tracker.yaml', 'robot/controller.yaml']


def _shipped_settings(names) -> TrackerSettings:
    sections = load_parameter_files([CONFIG / n for n in names])
    return TrackerSettings.from_parameters(TABLE.resolve(overrides_for('/tracker_node', sections)))


COMBINED = [SHIPPED, ['sim.yaml', 'tracker.yaml', 'controller.yaml'],
            ['robot/tracker.yaml', 'robot/controller.yaml']]


@pytest.mark.parametrize('names', [[n] for n in SHIPPED] + COMBINED, ids='+'.join)
def test_no_shipped_parameter_file_tracks_before_a_camera_info(names):
    s = _shipped_settings(names)
    assert s.intrinsics is None
    pipe = TrackerPipeline(s)
    assert pipe.set_goal(gray(SC.goal), 'test') is None
    for _ in range(3):
        out = pipe.on_image(raw(gray(POSE)))
        assert out.result is None and out.dropped[0] == 'camera_info'
        assert 'no camera_info yet' in out.dropped[1]
    assert pipe.frames_tracking == 0 and pipe.awaiting_calibration
    assert pipe.status(None, stale='every camera image dropped').level == 'warn'
    # A camera_info of the image size: from the next frame on, tracked.
    pipe.set_camera(CameraIntrinsics.from_matrix(SC.camera.K, 640, 480))
    assert pipe.on_image(raw(gray(POSE))).result.state == 'tracking'


def test_the_intrinsics_parameter_is_an_explicit_opt_in():
    s = settings(intrinsics=[SC.camera.fx, SC.camera.fy, SC.camera.cx, SC.camera.cy])
    pipe = TrackerPipeline(s)
    assert pipe.set_goal(gray(SC.goal), 'test') is None
    assert pipe.on_image(raw(gray(POSE))).result.state == 'tracking'
    with pytest.raises(ValueError, match='intrinsics must be'):
        settings(intrinsics=[0.0, 500.0, 320.0, 240.0])


def test_a_repeated_camera_info_keeps_the_lens_and_a_refusal_is_not_remembered_as_taken():
    from sensor_msgs.msg import CameraInfo

    def info(model='plumb_bob', fx=None):
        msg = CameraInfo(width=640, height=480, distortion_model=model)
        k = SC.camera.K.copy()
        if fx is not None:
            k[0, 0] = fx
        msg.k = k.reshape(-1).tolist()
        return msg

    pipe = TrackerPipeline(settings())
    assert pipe.on_camera_info(info()) is True
    assert pipe.on_camera_info(info()) is False and pipe.camera_error == ''
    with pytest.raises(ValueError, match='fisheye_x'):
        pipe.on_camera_info(info('fisheye_x'))
    assert pipe.camera_error.startswith('camera_info refused')
    # The same good calibration again lifts the refusal (it is not skipped as already taken).
    assert pipe.on_camera_info(info()) is False and pipe.camera_error == ''
    assert pipe.on_camera_info(info(fx=600.0)) is True and pipe.camera.K[0, 0] == 600.0
    pipe.set_camera(CameraIntrinsics.from_matrix(SC.camera.K, 640, 480))
    assert pipe.on_camera_info(info(fx=600.0)) is True  # set_camera replaced it: taken again


def test_serialized_images_from_a_raw_subscription_track_like_messages_and_bad_bytes_drop():
    from rclpy.serialization import serialize_message

    from dhc_ros.msgs.images import image_to_msg

    pipe = TrackerPipeline(settings())
    pipe.set_camera(CameraIntrinsics.from_matrix(SC.camera.K, 640, 480))
    assert pipe.set_goal(gray(SC.goal), 'test') is None
    msg = image_to_msg(renderer().render(POSE), 'bgr8', frame_id='cam')
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
    out = pipe.on_image(serialize_message(msg))
    assert out.H is not None and np.linalg.norm(out.H - truth(POSE)) < 0.01
    assert (out.header.stamp.sec, out.header.stamp.nanosec, out.header.frame_id) == (12, 345, 'cam')
    cut = pipe.on_image(serialize_message(msg)[:5000])
    assert cut.dropped[0] == 'decode' and 'serialized sensor_msgs/Image unreadable' in cut.dropped[1]
    assert cut.header is None and pipe.dropped['decode'] == 1
