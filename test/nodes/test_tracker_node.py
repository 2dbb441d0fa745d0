"""tracker_node with real rclpy in one process: images in, homography and status out."""

import functools
import threading
import time

import cv2
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, qos_profile_sensor_data
from rclpy_harness import Harness
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from dhc_ros.behavior.tracker_pipeline import DROP_KINDS
from dhc_ros.core.homography import euclidean_homography
from dhc_ros.core.lens import Lens
from dhc_ros.core.render import PlaneRenderer, load_texture
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.msgs.homography_msg import msg_to_homography
from dhc_ros.msgs.images import image_to_msg
from dhc_ros.nodes import tracker_node as tn
from dhc_ros.nodes.qos import LATCHED
from dhc_ros.nodes.tracker_node import TrackerNode

SC = paper_scenario()
POSES = [np.array(SC.goal) + d for d in ([-0.6, -0.5, 0.08], [-0.4, -0.3, 0.05], [-0.2, -0.2, 0.03])]


@functools.cache
def renderer() -> PlaneRenderer:
    return PlaneRenderer(SC, load_texture('motorcycle_left'))


@functools.cache
def frame(i: int) -> np.ndarray:
    """BGR view at POSES[i] (-1: the goal)."""
    return renderer().render(SC.goal if i < 0 else POSES[i])


def camera_info(width=640, height=480) -> CameraInfo:
    info = CameraInfo(width=width, height=height, distortion_model='plumb_bob')
    info.k = SC.camera.K.reshape(-1).tolist()
    return info


# The test camera's intrinsics as the (opt-in) parameter, so that a test about something else
# can send images before any camera_info; WITHOUT_INTRINSICS is the shipped default (none).
TEST_INTRINSICS = Parameter('intrinsics', value=[SC.camera.fx, SC.camera.fy, SC.camera.cx, SC.camera.cy])
WITHOUT_INTRINSICS = Parameter('intrinsics', value=[0.0, 0.0, 0.0, 0.0])


class Rig:
    """tracker_node plus a peer that feeds it and listens to it."""

    def __init__(self, overrides=()):
        self.h = Harness()
        overrides = list(overrides)
        if not any(p.name == 'intrinsics' for p in overrides):
            overrides.insert(0, TEST_INTRINSICS)
        self.node = self.h.add(TrackerNode(context=self.h.context, parameter_overrides=overrides))
        self.peer = self.h.node('peer')
        self.homographies, self.status, self.debug = [], [], []
        self.peer.create_subscription(Float64MultiArray, 'homography', self.homographies.append, 10)
        self.peer.create_subscription(DiagnosticArray, 'tracker/status', self.status.append, 10)
        self.image_pub = self.peer.create_publisher(Image, 'camera/image_raw', qos_profile_sensor_data)
        self.info_pub = self.peer.create_publisher(CameraInfo, 'camera/camera_info', qos_profile_sensor_data)
        self.goal_pub = self.peer.create_publisher(Image, 'camera/goal_image', LATCHED)
        self.capture = self.peer.create_client(Trigger, 'capture_goal')
        self.seq = 0
        assert self.h.spin_until(lambda: self.image_pub.get_subscription_count() > 0
                                 and self.info_pub.get_subscription_count() > 0, 5.0)

    def send(self, msg: Image, wait=True) -> dict | None:
        """Publish an image with a fresh stamp; return the status values stamped with it."""
        self.seq += 1
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1000 + self.seq, 0
        msg.header.frame_id = 'camera_optical_frame'
        seen = len(self.status)
        self.image_pub.publish(msg)
        if not wait:
            return None

        def mine():
            return [s for s in self.status[seen:] if s.header.stamp.sec == 1000 + self.seq]

        # Best-effort QoS may lose a large sample: publish again (same stamp) if need be.
        for _ in range(3):
            if self.h.spin_until(lambda: mine(), 3.0):
                return status_values(mine()[0])
            self.image_pub.publish(msg)
        raise AssertionError('no status for the image')

    def send_later(self, msg: Image, delay: float = 0.2) -> int:
        """Publish an image from another thread after `delay` s (this one waits on a service); its stamp."""
        self.seq += 1
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1000 + self.seq, 0
        msg.header.frame_id = 'camera_optical_frame'
        threading.Timer(delay, lambda: self.image_pub.publish(msg)).start()
        return 1000 + self.seq

    def status_of(self, sec: int) -> dict | None:
        """The status values stamped with an image's stamp, or None."""
        mine = [s for s in self.status if s.header.stamp.sec == sec]
        return status_values(mine[0]) if mine else None

    def send_info(self, info=None):
        self.info_pub.publish(info or camera_info())
        self.h.spin_for(0.1)

    def dropped(self, kind=None) -> int:
        return self.node.dropped[kind] if kind else sum(self.node.dropped.values())

    def close(self):
        self.h.close()


def status_values(arr: DiagnosticArray) -> dict:
    (st,) = arr.status
    values = {kv.key: kv.value for kv in st.values}
    values['_level'] = st.level
    values['_message'] = st.message
    return values


@pytest.fixture
def rig(request):
    r = Rig(getattr(request, 'param', []))
    yield r
    r.close()


def bgr_msg(img, enc='bgr8'):
    return image_to_msg(img, enc)


def test_images_in_homographies_and_stamped_status_out(rig):
    rig.goal_pub.publish(bgr_msg(frame(-1)))
    assert rig.h.spin_until(lambda: rig.node.pipeline.tracker.has_goal, 5.0)
    rig.send_info()
    for i, pose in enumerate(POSES):
        n_before = len(rig.homographies)
        enc = ('bgr8', 'rgb8', 'mono8')[i]
        img = {'bgr8': frame(i), 'rgb8': frame(i)[..., ::-1],
               'mono8': cv2.cvtColor(frame(i), cv2.COLOR_BGR2GRAY)}
        st = rig.send(bgr_msg(img[enc], enc))
        assert st['state'] == 'tracking' and st['_level'] == DiagnosticStatus.OK, st
        assert int(st['inliers']) >= 25 and float(st['rms_px']) < 1.5
        assert float(st['processing_ms']) > 0 and st['intrinsics'] == 'camera_info'
        assert st['goal'] == 'camera/goal_image'
        assert rig.h.spin_until(lambda n=n_before: len(rig.homographies) > n, 2.0)
        h = msg_to_homography(rig.homographies[-1])
        assert np.linalg.norm(h - euclidean_homography(SC.goal, pose, SC.plane)) < 0.01
    assert st['path'] == 'track'  # after the first frame, optical flow
    assert rig.status[-1].header.frame_id == 'camera_optical_frame'
    assert int(st['frames']) == 3 and int(st['frames_tracking']) == 3 and int(st['dropped']) == 0


@pytest.mark.parametrize('rig', [[WITHOUT_INTRINSICS]], indirect=True)
def test_without_intrinsics_nothing_is_tracked_until_a_camera_info_of_the_image_size(rig):
    rig.goal_pub.publish(bgr_msg(frame(-1)))
    assert rig.h.spin_until(lambda: rig.node.pipeline.tracker.has_goal, 5.0)

    def warned(text):
        # The images are dropped, so the 1 Hz status says why (WARN).
        def seen():
            for arr in rig.status:
                st = status_values(arr)
                if st['_level'] == DiagnosticStatus.WARN and text in st['_message']:
                    return st
            return None
        for i in range(30):
            rig.send(bgr_msg(frame(i % 3)), wait=False)
            if rig.h.spin_until(seen, 0.1):
                return seen()
        raise AssertionError(f'no WARN status saying {text!r}')

    st = warned('no camera_info yet')
    assert st['intrinsics'] == 'none' and int(st['frames_tracking']) == 0
    rig.send_info(camera_info(320, 240))  # another size than the images: still nothing
    rig.status.clear()
    st = warned('camera_info says 320x240')
    assert int(st['frames_tracking']) == 0 and not rig.homographies
    rig.send_info()
    st = rig.send(bgr_msg(frame(2)))
    assert st['state'] == 'tracking' and st['intrinsics'] == 'camera_info'
    # >= 1: a frame of the loop above still in flight may be tracked too once K fits.
    assert rig.h.spin_until(lambda: len(rig.homographies) >= 1, 2.0)


def test_no_goal_then_lost_publish_status_but_no_homography(rig):
    st = rig.send(bgr_msg(frame(0)))
    assert st['state'] == 'no_goal' and st['_level'] == DiagnosticStatus.WARN
    assert st['intrinsics'] == 'parameters'
    rig.goal_pub.publish(bgr_msg(frame(-1)))
    assert rig.h.spin_until(lambda: rig.node.pipeline.tracker.has_goal, 5.0)
    st = rig.send(bgr_msg(np.zeros((480, 640, 3), np.uint8)))
    assert st['state'] == 'lost' and st['gate'] == 'min_contrast' and st['_message'].startswith('lost')
    rig.h.spin_for(0.2)
    assert not rig.homographies


@pytest.mark.parametrize('rig', [[Parameter('goal_source', value='capture'),
                                  Parameter('capture_timeout', value=0.5)]], indirect=True)
def test_capture_goal_takes_the_next_frame_and_refuses_a_featureless_one(rig):
    # The simulator's goal topic is ignored with goal_source capture.
    rig.goal_pub.publish(bgr_msg(frame(-1)))
    rig.h.spin_for(0.3)
    assert not rig.node.pipeline.tracker.has_goal
    assert rig.capture.wait_for_service(timeout_sec=5.0)

    # No camera image: the request fails after capture_timeout.
    fut = rig.capture.call_async(Trigger.Request())
    assert rig.h.spin_until(fut.done, 5.0)
    assert not fut.result().success and 'no camera image' in fut.result().message

    # A featureless frame is refused, with the reason. (The service waits synchronously: the
    # image comes from another thread meanwhile, as from a camera driver.)
    fut = rig.capture.call_async(Trigger.Request())
    rig.send_later(bgr_msg(np.full((480, 640, 3), 90, np.uint8)))
    assert rig.h.spin_until(fut.done, 5.0)
    assert not fut.result().success and 'fewer than min_goal_features' in fut.result().message
    assert not rig.node.pipeline.tracker.has_goal

    fut = rig.capture.call_async(Trigger.Request())
    sec = rig.send_later(bgr_msg(frame(1)))
    assert rig.h.spin_until(fut.done, 5.0)
    assert fut.result().success and 'goal captured' in fut.result().message, fut.result().message
    # The captured frame is the goal: it and its successor give H = I.
    assert rig.h.spin_until(lambda: rig.status_of(sec), 2.0)
    st = rig.status_of(sec)
    assert st['state'] == 'tracking' and st['goal'] == 'capture_goal'
    rig.send(bgr_msg(frame(1)))
    assert rig.h.spin_until(lambda: len(rig.homographies) >= 2, 2.0)
    assert np.linalg.norm(msg_to_homography(rig.homographies[-1]) - np.eye(3)) < 1e-3


def malformed(kind: str) -> Image:
    good = bgr_msg(frame(0))
    if kind == 'encoding':
        good.encoding = '16UC1'
    elif kind == 'zero_size':
        good.height, good.width, good.step, good.data = 0, 0, 0, b''
    elif kind == 'step':
        good.step = 100
    elif kind == 'data_length':
        good.data = bytes(good.data)[:-640 * 3]
    elif kind == 'size':
        good = bgr_msg(cv2.resize(frame(0), (320, 240)))
    return good


def test_each_malformed_image_is_dropped_counted_and_the_node_keeps_serving(rig):
    rig.goal_pub.publish(bgr_msg(frame(-1)))
    assert rig.h.spin_until(lambda: rig.node.pipeline.tracker.has_goal, 5.0)
    rig.send_info()
    for kind in ('encoding', 'zero_size', 'step', 'data_length', 'size'):
        before = rig.dropped(kind)
        rig.send(malformed(kind), wait=False)
        assert rig.h.spin_until(lambda k=kind, b=before: rig.dropped(k) > b, 3.0), kind
    st = rig.send(bgr_msg(frame(0)))
    assert st['state'] == 'tracking'
    for kind in ('encoding', 'zero_size', 'step', 'data_length', 'size'):
        assert int(st[f'dropped_{kind}']) >= 1, kind
    assert int(st['dropped']) == rig.dropped() >= 5
    assert set(DROP_KINDS) <= {k[len('dropped_'):] for k in st if k.startswith('dropped_')}
    assert rig.homographies


def test_heartbeat_reports_a_camera_whose_images_are_all_dropped(rig):
    got = []
    for _ in range(15):  # 1.5 s of undecodable images
        rig.send(malformed('encoding'), wait=False)
        rig.h.spin_for(0.1)
        got += [status_values(s) for s in rig.status if s.status[0].level == DiagnosticStatus.STALE]
    assert got and 'every camera image dropped' in got[-1]['_message'] and 'encoding' in got[-1]['_message']
    assert int(got[-1]['dropped_encoding']) >= 5


def test_a_failure_inside_the_tracker_is_dropped_not_fatal(rig, monkeypatch):
    rig.goal_pub.publish(bgr_msg(frame(-1)))
    assert rig.h.spin_until(lambda: rig.node.pipeline.tracker.has_goal, 5.0)

    def boom(gray):
        raise cv2.error('simulated OpenCV failure')

    monkeypatch.setattr(rig.node.pipeline.tracker, 'process', boom)
    rig.send(bgr_msg(frame(0)), wait=False)
    assert rig.h.spin_until(lambda: rig.dropped('processing') == 1, 3.0)
    monkeypatch.undo()
    assert rig.send(bgr_msg(frame(0)))['state'] == 'tracking'


def test_camera_info_sets_intrinsics_and_bad_ones_are_ignored(rig):
    bad = camera_info()
    bad.k = [0.0] * 9
    rig.send_info(bad)
    assert rig.node.pipeline.camera is None
    info = camera_info()
    info.k = [600.0, 0.0, 320.0, 0.0, 600.0, 240.0, 0.0, 0.0, 1.0]
    rig.send_info(info)
    assert rig.h.spin_until(lambda: rig.node.pipeline.camera is not None, 2.0)
    np.testing.assert_allclose(rig.node.pipeline.tracker.K, np.reshape(info.k, (3, 3)))


BARREL = [-0.28, 0.07, 0.0005, -0.0003, 0.0]


@functools.cache
def distorted(i: int) -> np.ndarray:
    """frame(i) as a barrel lens (BARREL, k1 = -0.28) delivers it."""
    lens = Lens.from_fields(640, 480, 'plumb_bob', BARREL, SC.camera.K.ravel())
    mx, my = lens.distortion_maps()
    return cv2.remap(frame(i), mx, my, cv2.INTER_LINEAR)


def test_a_distorted_stream_is_tracked_with_d_and_an_unknown_model_publishes_nothing(rig):
    rig.goal_pub.publish(bgr_msg(distorted(-1)))
    assert rig.h.spin_until(lambda: rig.node.pipeline.tracker.has_goal, 5.0)
    unknown = camera_info()
    unknown.distortion_model, unknown.d = 'kannala_brandt', [0.1, 0.0, 0.0, 0.0]
    rig.send_info(unknown)
    rig.send(bgr_msg(distorted(0)), wait=False)
    assert rig.h.spin_until(lambda: rig.dropped('camera_info') >= 1, 3.0)
    for _ in range(15):  # images keep coming: the 1 Hz status names why every one is dropped
        rig.send(bgr_msg(distorted(0)), wait=False)
        rig.h.spin_for(0.1)
    st = status_values(rig.status[-1])
    assert "unknown distortion model 'kannala_brandt'" in st['_message'], st
    assert "unknown distortion model 'kannala_brandt'" in st['camera_error']
    assert not rig.homographies
    info = camera_info()
    info.d = BARREL
    rig.send_info(info)
    for i, pose in enumerate(POSES):
        st = rig.send(bgr_msg(distorted(i)))
        assert st['state'] == 'tracking' and st['camera_error'] == '', st
        assert st['lens'].startswith('plumb_bob [-0.28')
        assert rig.h.spin_until(lambda: rig.homographies, 2.0)
        h = msg_to_homography(rig.homographies[-1])
        assert np.linalg.norm(h - euclidean_homography(SC.goal, pose, SC.plane)) < 0.01


def test_rectified_takes_p_and_ignores_d():
    r = Rig([Parameter('rectified', value=True)])
    try:
        info = camera_info()
        info.d = BARREL
        info.p = [600.0, 0.0, 320.0, 0.0, 0.0, 601.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0]
        r.send_info(info)
        assert r.h.spin_until(lambda: r.node.pipeline.camera is not None, 2.0)
        assert r.node.pipeline.camera.lens.is_pinhole and r.node.pipeline.tracker.lens is None
        np.testing.assert_array_equal(r.node.pipeline.tracker.K, [[600, 0, 320], [0, 601, 240], [0, 0, 1]])
    finally:
        r.close()


def test_debug_image_is_computed_only_while_subscribed(rig, monkeypatch):
    calls = []
    real = tn.draw_debug
    monkeypatch.setattr(tn, 'draw_debug', lambda *a: calls.append(1) or real(*a))
    rig.goal_pub.publish(bgr_msg(frame(-1)))
    assert rig.h.spin_until(lambda: rig.node.pipeline.tracker.has_goal, 5.0)
    rig.send(bgr_msg(frame(0)))
    assert not calls
    got = []
    rig.peer.create_subscription(Image, 'tracker/debug_image', got.append, qos_profile_sensor_data)
    assert rig.h.spin_until(lambda: rig.node._debug_pub.get_subscription_count() > 0, 3.0)
    for _ in range(3):
        rig.send(bgr_msg(frame(1)))
        if rig.h.spin_until(lambda: got, 1.0):
            break
    assert calls and got
    assert (got[-1].width, got[-1].height, got[-1].encoding) == (1280, 480, 'bgr8')


def test_parameters_are_validated_and_applied(rig):
    res = rig.node.set_parameters([Parameter('lk_window', value=16)])
    assert not res[0].successful and 'lk_window' in res[0].reason
    res = rig.node.set_parameters([Parameter('max_tracks', value=10)])
    assert not res[0].successful and 'max_tracks' in res[0].reason
    rig.goal_pub.publish(bgr_msg(frame(-1)))
    assert rig.h.spin_until(lambda: rig.node.pipeline.tracker.has_goal, 5.0)
    # A change that would refuse the current goal is itself refused.
    res = rig.node.set_parameters([Parameter('min_goal_features', value=50000),
                                   Parameter('goal_corners', value=50000)])
    assert not res[0].successful and 'min_goal_features' in res[0].reason
    assert rig.node.set_parameters([Parameter('min_inliers', value=10000)])[0].successful
    st = rig.send(bgr_msg(frame(0)))
    assert st['state'] == 'lost' and st['gate'] == 'min_inliers'
    assert rig.node.pipeline.tracker.has_goal


def test_goal_file_problems_stop_the_node_naming_the_file(tmp_path, capsys):
    h = Harness()
    try:
        missing = tmp_path / 'nope.png'
        garbage = tmp_path / 'garbage.png'
        garbage.write_text('not an image')
        flat = tmp_path / 'flat.png'
        cv2.imwrite(str(flat), np.full((480, 640), 100, np.uint8))
        for path, words in [(missing, 'does not exist'), (garbage, 'cannot be read'),
                            (flat, 'fewer than min_goal_features')]:
            with pytest.raises(ValueError, match=words) as info:
                TrackerNode(context=h.context, parameter_overrides=[
                    Parameter('goal_source', value='file'), Parameter('goal_image_file', value=str(path))])
            assert str(path) in str(info.value)
        good = tmp_path / 'goal.png'
        cv2.imwrite(str(good), frame(-1))
        node = h.add(TrackerNode(context=h.context, parameter_overrides=[
            Parameter('goal_source', value='file'), Parameter('goal_image_file', value=str(good))]))
        assert node.pipeline.tracker.has_goal
    finally:
        h.close()
    # The executable: exit status 1 and the file named on stderr.
    assert tn.main(['--ros-args', '-p', 'goal_source:=file', '-p', f'goal_image_file:={missing}']) == 1
    assert str(missing) in capsys.readouterr().err


# --- image input: compressed transport, the newest frame only, the saved goal ---------------

def jpeg_msg(img) -> CompressedImage:
    ok, buf = cv2.imencode('.jpg', img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    msg = CompressedImage(format='bgr8; jpeg compressed bgr8')
    msg.data = buf.tobytes()
    return msg


def test_compressed_transport_follows_the_remapped_base_topic():
    h = Harness()
    try:
        node = h.add(TrackerNode(context=h.context, cli_args=['--ros-args', '-r',
                                                                'camera/image_raw:=/front/image_raw'],
                                 parameter_overrides=[TEST_INTRINSICS,
                                                      Parameter('image_transport', value='compressed')]))
        assert node.image_topic == '/front/image_raw/compressed'
        peer = h.node('peer')
        status = []
        peer.create_subscription(DiagnosticArray, 'tracker/status', status.append, 10)
        goal_pub = peer.create_publisher(Image, 'camera/goal_image', LATCHED)
        pub = peer.create_publisher(CompressedImage, '/front/image_raw/compressed', qos_profile_sensor_data)
        goal_pub.publish(bgr_msg(frame(-1)))  # the goal topic stays raw
        assert h.spin_until(lambda: node.pipeline.tracker.has_goal and pub.get_subscription_count() > 0, 5.0)
        bad = CompressedImage(format='bgr8; jpeg compressed bgr8')
        bad.data = b'\xff\xd8 not a jpeg \xff\xd9'
        for msg in (jpeg_msg(frame(0)), bad):
            pub.publish(msg)
            n = len(status)
            assert h.spin_until(lambda n=n: len(status) > n or node.pipeline.dropped['decode'], 3.0)
        assert h.spin_until(lambda: node.pipeline.dropped['decode'] == 1, 3.0)
        values = {kv.key: kv.value for kv in status[0].status[0].values}
        assert values['state'] == 'tracking', values
    finally:
        h.close()


def test_a_slow_step_processes_the_newest_frame_and_counts_the_skipped(rig, monkeypatch):
    # The graph does not report a subscription's depth: the profile the node subscribes with.
    assert tn.IMAGE_QOS.depth == 1 and tn.IMAGE_QOS.history == HistoryPolicy.KEEP_LAST
    rig.goal_pub.publish(bgr_msg(frame(-1)))
    assert rig.h.spin_until(lambda: rig.node.pipeline.tracker.has_goal, 5.0)
    processed = []
    real = rig.node.pipeline.tracker.process

    def slow(gray):
        time.sleep(0.3)
        processed.append(gray)
        return real(gray)

    monkeypatch.setattr(rig.node.pipeline.tracker, 'process', slow)
    msgs = [bgr_msg(frame(i % 3)) for i in range(8)]
    for m in msgs:  # 8 frames at 20 Hz while each step takes 0.3 s
        rig.image_pub.publish(m)
        rig.h.spin_for(0.05)
    assert rig.h.spin_until(lambda: rig.node._latest is None and len(rig.status) >= len(processed) > 0, 5.0)
    rig.h.spin_for(0.4)
    st = status_values(rig.status[-1])
    # What the node received was either processed or skipped (best effort on localhost loses none
    # here; a sample DDS overwrote in the one-deep queue would be neither).
    assert int(st['skipped']) >= 3 and int(st['frames']) == len(processed) <= 5
    assert int(st['frames']) + int(st['skipped']) <= len(msgs)
    assert int(st['frames']) + int(st['skipped']) >= len(msgs) - 1


def test_a_captured_goal_survives_a_restart(tmp_path):
    path = str(tmp_path / 'goal.png')
    rig = Rig([Parameter('goal_source', value='capture'), Parameter('goal_save_file', value=path)])
    try:
        rig.send_info()
        assert rig.capture.wait_for_service(timeout_sec=5.0)
        fut = rig.capture.call_async(Trigger.Request())
        rig.send_later(bgr_msg(frame(-1)))
        assert rig.h.spin_until(fut.done, 5.0)
        assert fut.result().success and 'saved to' in fut.result().message, fut.result().message
    finally:
        rig.close()  # the node is gone; only the files remain
    rig = Rig([Parameter('goal_source', value='file'), Parameter('goal_image_file', value=path)])
    try:
        assert rig.node.pipeline.goal_calibration is not None
        rig.send_info()
        st = rig.send(bgr_msg(frame(0)))
        assert st['state'] == 'tracking' and st['goal'] == f'file {path}', st
        assert rig.h.spin_until(lambda: rig.homographies, 2.0)
        h = msg_to_homography(rig.homographies[-1])
        assert np.linalg.norm(h - euclidean_homography(SC.goal, POSES[0], SC.plane)) < 0.01
    finally:
        rig.close()


def test_a_camera_info_flood_of_alternating_sizes_logs_a_few_lines_not_one_per_message(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    exe = Path(sys.executable).parent / 'tracker_node'
    log = tmp_path / 'tracker.log'
    with open(log, 'w') as out:
        proc = subprocess.Popen([str(exe), '--ros-args', '-r', '__ns:=/flood'], stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True)
    h = Harness()
    try:
        peer = h.node('flooder')
        pub = peer.create_publisher(CameraInfo, '/flood/camera/camera_info', qos_profile_sensor_data)
        assert h.spin_until(lambda: pub.get_subscription_count() > 0, 30.0)
        for i in range(200):  # 200 messages in about 2 s, the size changing every message
            pub.publish(camera_info(*((640, 480) if i % 2 else (320, 240))))
            h.spin_for(0.01)
    finally:
        h.close()
        from dhc_ros.system.processes import stop_group
        stop_group(proc)
    lines = [ln for ln in log.read_text().splitlines() if 'camera_info' in ln or 'intrinsics' in ln]
    # warn_period 5 s: the first change is logged, the rest throttled.
    assert 1 <= len(lines) <= 3, lines


def test_diagnostics_come_about_once_a_second_named_by_the_node(rig):
    diag = []
    rig.peer.create_subscription(DiagnosticArray, '/diagnostics', diag.append, 50)
    rig.goal_pub.publish(bgr_msg(frame(-1)))
    assert rig.h.spin_until(lambda: rig.node.pipeline.tracker.has_goal, 5.0)
    rig.send_info()
    t0 = time.monotonic()
    sent = 0
    while time.monotonic() - t0 < 2.5:
        rig.send(bgr_msg(frame(sent % 3)))
        sent += 1
    rig.h.spin_for(0.2)
    mine = [a.status[0] for a in diag if a.status[0].name == '/tracker_node']
    assert sent >= 10 and 2 <= len(mine) <= 5, (sent, len(mine))  # not one per frame
    assert mine[-1].hardware_id == 'camera_optical_frame' and mine[-1].level == DiagnosticStatus.OK
    assert {kv.key for kv in mine[-1].values} >= {'state', 'frames', 'dropped', 'processing_ms'}


@pytest.mark.parametrize('rig', [[Parameter('status_every_frame', value=False)]], indirect=True)
def test_without_status_every_frame_the_status_comes_on_a_change_and_homographies_for_every_frame(rig):
    rig.goal_pub.publish(bgr_msg(frame(-1)))
    assert rig.h.spin_until(lambda: rig.node.pipeline.tracker.has_goal, 5.0)
    rig.send_info()
    for i in range(6):
        n = len(rig.homographies)
        rig.send(bgr_msg(frame(i % 3)), wait=False)
        assert rig.h.spin_until(lambda n=n: len(rig.homographies) > n, 3.0)
    # Six frames tracked within a second or so: one status, the first (a new state).
    states = [status_values(a)['state'] for a in rig.status]
    assert states[:1] == ['tracking'] and len(states) <= 2, states
    rig.send(bgr_msg(np.zeros((480, 640, 3), np.uint8)), wait=False)  # lost: a change, at once
    assert rig.h.spin_until(lambda: status_values(rig.status[-1])['state'] == 'lost', 3.0)
