import math
import os

import cv2
import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from rclpy_harness import Harness
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_srvs.srv import Trigger

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.lens import Lens
from dhc_ros.core.render import DEFAULT_TEXTURE, load_texture, resized_camera
from dhc_ros.core.scenario import CAMERAS, paper_scenario
from dhc_ros.core.simulator import Simulator
from dhc_ros.msgs.images import msg_to_gray
from dhc_ros.nodes import sim_node as sim_node_module
from dhc_ros.nodes.qos import LATCHED
from dhc_ros.nodes.sim_node import SimNode

SC = paper_scenario()


@pytest.fixture
def rig(request):
    overrides = getattr(request, 'param', [])
    h = Harness()
    sim = h.add(SimNode(context=h.context, parameter_overrides=overrides))
    peer = h.node('peer')
    stamped = sim.get_parameter('use_stamped_cmd_vel').value
    got = {'odom': [], 'image': [], 'info': [], 'goal': [], 'goal_pose': []}
    peer.create_subscription(Odometry, 'odom', got['odom'].append, 10)
    peer.create_subscription(Image, 'camera/image_raw', got['image'].append, qos_profile_sensor_data)
    peer.create_subscription(CameraInfo, 'camera/camera_info', got['info'].append, qos_profile_sensor_data)
    peer.create_subscription(Image, 'camera/goal_image', got['goal'].append, LATCHED)
    peer.create_subscription(PoseStamped, 'goal_pose', got['goal_pose'].append, LATCHED)
    pub = peer.create_publisher(TwistStamped if stamped else Twist, 'cmd_vel', 10)
    assert h.spin_until(lambda: pub.get_subscription_count() > 0 and got['odom'] and got['image'], 5.0)
    yield h, sim, peer, pub, got
    h.close()


def pose_of(m: Odometry):
    q = m.pose.pose.orientation
    return np.array([m.pose.pose.position.x, m.pose.pose.position.y, 2 * math.atan2(q.z, q.w)])


def stamp_s(header):
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def drive(h, pub, twist, seconds, stamped=False):
    """Publish the command at 20 Hz for `seconds` while spinning."""
    msg = Twist()
    msg.linear.x, msg.linear.y, msg.angular.z = twist
    if stamped:
        msg = TwistStamped(twist=msg)
    n = int(round(seconds * 20))
    for _ in range(n):
        pub.publish(msg)
        h.spin_for(0.05)


def test_twist_moves_odometry_then_timeout_stops_it(rig):
    h, sim, _, pub, got = rig
    start = pose_of(got['odom'][-1])
    np.testing.assert_allclose(start, SC.start, atol=1e-9)
    got['odom'].clear()
    drive(h, pub, (0.4, 0.0, 0.0), 1.0)
    moving = [m for m in got['odom'] if m.twist.twist.linear.x > 0]
    assert len(moving) > 15
    a, b = moving[2], moving[-2]
    dp = pose_of(b) - pose_of(a)
    dt = stamp_s(b.header) - stamp_s(a.header)
    # Straight along the heading pi/4 at exactly the commanded speed (ground truth).
    assert math.hypot(dp[0], dp[1]) / dt == pytest.approx(0.4, rel=1e-6)
    assert math.atan2(dp[1], dp[0]) == pytest.approx(SC.start[2], abs=1e-9)
    assert b.child_frame_id == 'base_link' and b.header.frame_id == 'odom'
    # No more commands: still after cmd_timeout (0.5 s) plus scheduling slack.
    h.spin_for(0.7)
    got['odom'].clear()
    h.spin_for(0.5)
    poses = np.array([pose_of(m) for m in got['odom']])
    assert len(poses) > 8  # odom_rate 30 Hz
    np.testing.assert_array_equal(poses, np.repeat(poses[:1], len(poses), axis=0))
    assert all(m.twist.twist.linear.x == 0.0 for m in got['odom'])


def test_nan_commands_are_ignored(rig):
    h, sim, _, pub, got = rig
    drive(h, pub, (float('nan'), 0.0, 0.3), 0.5)
    drive(h, pub, (0.2, float('inf'), 0.0), 0.3)
    assert sim.sim.rejected_commands >= 10
    np.testing.assert_allclose(pose_of(got['odom'][-1]), SC.start, atol=1e-9)


def test_yaw_rate_turns_in_place(rig):
    h, sim, _, pub, got = rig
    drive(h, pub, (0.0, 0.0, 0.3), 0.6)
    p = pose_of(got['odom'][-1])
    np.testing.assert_allclose(p[:2], SC.start[:2], atol=1e-9)
    assert p[2] > SC.start[2] + 0.1


@pytest.mark.parametrize('rig', [[Parameter('use_stamped_cmd_vel', value=True)]], indirect=True)
def test_twist_stamped_commands(rig):
    h, sim, _, pub, got = rig
    drive(h, pub, (0.0, 0.3, 0.0), 0.5, stamped=True)
    p = pose_of(got['odom'][-1])
    # Left of the heading pi/4 is the direction 3 pi/4.
    d = p[:2] - np.array(SC.start[:2])
    assert np.linalg.norm(d) > 0.05
    assert math.atan2(d[1], d[0]) == pytest.approx(3 * math.pi / 4, abs=1e-9)


def test_reset_restores_the_start_pose_and_republishes_the_goal(rig):
    h, sim, peer, pub, got = rig
    assert h.spin_until(lambda: got['goal'] and got['goal_pose'], 2.0)
    drive(h, pub, (0.5, 0.0, 0.2), 0.4)
    assert np.linalg.norm(pose_of(got['odom'][-1]) - SC.start) > 0.05
    new_start = [-1.0, 0.5, 0.3]
    assert sim.set_parameters([Parameter('start_pose', value=new_start)])[0].successful
    client = peer.create_client(Trigger, 'reset')
    assert h.spin_until(client.service_is_ready, 3.0)
    goals_before = len(got['goal'])
    future = client.call_async(Trigger.Request())
    assert h.spin_until(future.done, 3.0) and future.result().success
    got['odom'].clear()
    assert h.spin_until(lambda: len(got['odom']) > 5, 2.0)
    np.testing.assert_allclose(pose_of(got['odom'][-1]), new_start, atol=1e-9)
    assert h.spin_until(lambda: len(got['goal']) > goals_before, 2.0)


def test_goal_image_reaches_a_late_subscriber_and_camera_info_matches(rig):
    h, sim, peer, pub, got = rig
    h.spin_for(0.3)
    late = []
    peer.create_subscription(Image, 'camera/goal_image', late.append, LATCHED)
    assert h.spin_until(lambda: late, 3.0)
    goal = late[0]
    assert goal.encoding == 'mono8' and goal.header.frame_id == 'camera_optical_frame'
    expected = sim.sim.renderer.render(SC.goal, mono=True)
    np.testing.assert_array_equal(np.frombuffer(bytes(goal.data), np.uint8).reshape(expected.shape), expected)
    gp = got['goal_pose'][-1]
    assert (gp.pose.position.x, gp.pose.position.y) == SC.goal[:2] and gp.header.frame_id == 'odom'
    assert h.spin_until(lambda: got['info'], 2.0)
    info = got['info'][-1]
    k = np.array(info.k).reshape(3, 3)
    np.testing.assert_array_equal(k, sim.sim.renderer.K)
    np.testing.assert_array_equal(k, CAMERAS['tum_freiburg1'].K)
    assert (info.width, info.height) == (640, 480) and info.header.frame_id == 'camera_optical_frame'
    np.testing.assert_array_equal(np.array(info.p).reshape(3, 4)[:, :3], k)
    # The live image at rest is the render of the start pose, stamped like its CameraInfo.
    img = got['image'][-1]
    assert img.header.frame_id == 'camera_optical_frame'
    assert any(i.header.stamp == img.header.stamp for i in got['info'])
    np.testing.assert_array_equal(msg_to_gray(img), sim.sim.renderer.render(SC.start, mono=True))


def test_run_time_parameters_encoding_occlusion_and_refusals(rig):
    h, sim, _, pub, got = rig
    ok = sim.set_parameters([Parameter('encoding', value='bgr8'), Parameter('occlude_target', value=True)])
    assert all(r.successful for r in ok)
    got['image'].clear()
    assert h.spin_until(lambda: len(got['image']) >= 2, 2.0)
    img = got['image'][-1]
    assert img.encoding == 'bgr8' and len(img.data) == 480 * 640 * 3 and np.all(msg_to_gray(img) == 0)
    assert h.spin_until(lambda: got['goal'] and got['goal'][-1].encoding == 'bgr8', 2.0)
    goal = got['goal'][-1]
    np.testing.assert_array_equal(np.frombuffer(bytes(goal.data), np.uint8).reshape(480, 640, 3),
                                  sim.sim.renderer.render(SC.goal))
    bad = sim.set_parameters([Parameter('encoding', value='rgb16')])[0]
    assert not bad.successful and 'encoding' in bad.reason
    bad = sim.set_parameters([Parameter('start_pose', value=[1.0, 2.0])])[0]
    assert not bad.successful and 'start_pose' in bad.reason
    bad = sim.set_parameters([Parameter('drop_probability', value=1.5)])[0]
    assert not bad.successful
    bad = sim.set_parameters([Parameter('physics_rate', value=50.0)])[0]
    assert not bad.successful  # read-only
    assert sim.set_parameters([Parameter('drop_probability', value=1.0)])[0].successful
    h.spin_for(0.1)
    got['image'].clear()
    h.spin_for(0.3)
    assert not got['image']


def test_bad_start_parameters_refuse_to_start():
    h = Harness()
    try:
        with pytest.raises(ValueError, match='wall_center'):
            SimNode(context=h.context, parameter_overrides=[Parameter('wall_center', value=[0.0, 0.0, 0.0])])
        with pytest.raises(FileNotFoundError, match='no_such_photo'):
            SimNode(context=h.context, parameter_overrides=[Parameter('texture', value='no_such_photo.png')])
    finally:
        h.close()


def test_config_file_loads_with_the_declared_types():
    # rclpy's YAML parser is strict about 1 vs 1.0; the shipped file must load as is.
    path = __file__.rsplit('/test/', 1)[0] + '/config/sim.yaml'
    h = Harness()
    try:
        node = h.add(SimNode(context=h.context, cli_args=['--ros-args', '--params-file', path]))
        assert node.get_parameter('camera').value == 'tum_freiburg1'
        assert list(node.get_parameter('start_pose').value) == list(SC.start)
        assert node.get_parameter('physics_rate').value == 100.0
    finally:
        h.close()


@pytest.mark.parametrize('rig', [[Parameter('odom_rate', value=100.0)]], indirect=True)
def test_odom_rate_of_its_own(rig):
    h, sim, _, pub, got = rig
    got['odom'].clear()
    h.spin_for(1.0)
    # 100 expected; a loaded machine delays timers, but a 30 Hz camera tick could not reach this.
    assert len(got['odom']) > 45
    stamps = [stamp_s(m.header) for m in got['odom']]
    # Stamped with the physics time of the pose: never backwards (equal within one step).
    assert all(b >= a for a, b in zip(stamps, stamps[1:], strict=False))


def test_bgr8_frames_all_arrive_with_the_large_images_profile(monkeypatch):
    """config/fastdds_large_images.xml on sim_node alone: a best-effort subscriber in another
    process gets every 900 KiB bgr8 frame (with Fast DDS's defaults most of them are lost)."""
    import time

    from dhc_ros.bench.peer import node_with_peer
    from dhc_ros.nodes.fastdds_large_samples import LARGE_IMAGES_PROFILE
    from dhc_ros.params.package_files import config_file

    for var in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE'):
        monkeypatch.setenv(var, os.environ[var])  # node_with_peer moves this process to its domain
    profile = {'FASTRTPS_DEFAULT_PROFILES_FILE': str(config_file(LARGE_IMAGES_PROFILE))}
    args = ['-p', 'encoding:=bgr8', '-p', 'camera_rate:=30.0']
    with node_with_peer('dhc_ros.nodes.sim_node', args, 'profile_peer', profile) as (child, node, executor):
        stamps = []
        node.create_subscription(Image, 'camera/image_raw', lambda m: stamps.append(m.header.stamp),
                                 qos_profile_sensor_data)
        deadline = time.monotonic() + 30.0
        while len(stamps) < 5 and time.monotonic() < deadline and child.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        assert len(stamps) >= 5, 'sim_node sent no bgr8 image'
        first = len(stamps)
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        got = stamps[first - 1:]
    # Frames published in the window, from their stamps (30 Hz): all of them arrived.
    span = (got[-1].sec - got[0].sec) + (got[-1].nanosec - got[0].nanosec) * 1e-9
    published = round(span * 30.0) + 1
    assert len(got) >= 0.95 * published and published >= 80, (len(got), published)


@pytest.mark.parametrize('rig', [[Parameter('max_accel', value=[1.0, 1.0, 1.0]),
                                  Parameter('actuation_delay', value=0.1)]], indirect=True)
def test_odom_reports_the_bases_actual_velocity(rig):
    h, sim, _, pub, got = rig
    got['odom'].clear()
    drive(h, pub, (0.4, 0.0, 0.0), 1.0)
    h.spin_for(1.0)  # timed out: ramps down at 1 m/s^2
    msgs = [(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.twist.twist.linear.x)
            for m in got['odom']]
    speeds = [v for _, v in msgs]
    assert max(speeds) == pytest.approx(0.4) and speeds[-1] == 0.0
    ramps = [v for v in speeds if 0.0 < v < 0.4]
    assert len(ramps) >= 6  # up and down, at 30 Hz over 0.4 s each
    for (ta, va), (tb, vb) in zip(msgs, msgs[1:], strict=False):
        assert abs(vb - va) <= 1.0 * (tb - ta) * 1e-9 + 1e-9  # 1 m/s^2, stamps in ns
# --- camera realism -------------------------------------------------------------------------
BARREL_D = [-0.28, 0.07, 0.0005, -0.0003, 0.0]
REALISTIC = [Parameter('camera_mount', value=[0.2, 0.0, 0.3, 0.0, 0.12, 0.0]),
             Parameter('distortion_model', value='plumb_bob'), Parameter('distortion', value=BARREL_D),
             Parameter('resolution', value='1280x720'), Parameter('blur_sigma', value=0.7)]


@pytest.mark.parametrize('rig', [REALISTIC], indirect=True)
def test_camera_info_carries_the_rendered_distortion_and_the_resized_camera(rig):
    h, sim, _, _, got = rig
    assert h.spin_until(lambda: got['info'] and got['goal'], 3.0)
    info = got['info'][-1]
    assert info.distortion_model == 'plumb_bob'
    assert list(info.d) == BARREL_D
    assert (info.width, info.height) == (1280, 720)
    k = np.array(info.k).reshape(3, 3)
    np.testing.assert_allclose(k, resized_camera(CAMERAS['tum_freiburg1'], 1280, 720).K)
    # P = [K 0]: image_proc's rectified image is the ideal pinhole view with K.
    np.testing.assert_array_equal(np.array(info.p).reshape(3, 4), np.hstack([k, np.zeros((3, 1))]))
    np.testing.assert_array_equal(np.array(info.r).reshape(3, 3), np.eye(3))
    img = got['image'][-1]
    assert (img.width, img.height) == (1280, 720)
    # What is published is the distorted, blurred render of the mounted camera.
    lens = Lens.from_camera_info(info)
    expected = Simulator(sim.sim.scenario, load_texture(DEFAULT_TEXTURE), sim.sim.config,
                         mount=CameraMount(0.2, 0.0, 0.3, 0.0, 0.12, 0.0), lens=lens)
    np.testing.assert_array_equal(msg_to_gray(img), expected.render(SC.start, mono=True))


def test_default_camera_info_is_the_ideal_pinhole(rig):
    h, _, _, _, got = rig
    assert h.spin_until(lambda: got['info'], 2.0)
    info = got['info'][-1]
    assert info.distortion_model == 'plumb_bob' and list(info.d) == [0.0] * 5


def test_compressed_frames_only_while_someone_listens(rig, monkeypatch):
    h, sim, peer, _, got = rig
    calls = []
    real = sim_node_module.compress

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(sim_node_module, 'compress', counting)
    h.spin_for(0.4)
    assert not calls  # no subscriber: nothing encoded
    frames = []
    sub = peer.create_subscription(CompressedImage, 'camera/image_raw/compressed', frames.append,
                                   qos_profile_sensor_data)
    got['image'].clear()
    assert h.spin_until(lambda: len(frames) >= 3, 3.0)
    msg = frames[-1]
    assert msg.format == 'mono8; jpeg compressed mono8'
    assert msg.header.frame_id == 'camera_optical_frame'
    decoded = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_UNCHANGED)
    raw = next(m for m in got['image'] if m.header.stamp == msg.header.stamp)  # the same frame
    assert cv2.PSNR(decoded, msg_to_gray(raw)) > 35.0
    # png, set at run time: lossless.
    assert sim.set_parameters([Parameter('compressed_codec', value='png')])[0].successful
    frames.clear()
    assert h.spin_until(lambda: frames and frames[-1].format == 'mono8; png compressed mono8', 3.0)
    msg = frames[-1]
    raw = None
    assert h.spin_until(lambda: any(m.header.stamp == msg.header.stamp for m in got['image']), 1.0)
    raw = next(m for m in got['image'] if m.header.stamp == msg.header.stamp)
    np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8),
                                               cv2.IMREAD_UNCHANGED), msg_to_gray(raw))
    peer.destroy_subscription(sub)
    bad = sim.set_parameters([Parameter('jpeg_quality', value=0)])[0]
    assert not bad.successful and 'jpeg_quality' in bad.reason


@pytest.mark.parametrize('rig', [[Parameter('publish_compressed', value=False)]], indirect=True)
def test_compressed_topic_can_be_switched_off(rig):
    h, sim, _, _, _ = rig
    assert sim.count_publishers('camera/image_raw/compressed') == 0
    assert sim.count_publishers('camera/image_raw') == 1


def test_distortion_coefficients_must_match_the_model():
    h = Harness()
    try:
        with pytest.raises(ValueError, match='rational_polynomial takes 8'):
            SimNode(context=h.context, parameter_overrides=[
                Parameter('distortion_model', value='rational_polynomial'),
                Parameter('distortion', value=BARREL_D)])
    finally:
        h.close()


# --- worlds (world_file) --------------------------------------------------------------------
def test_default_world_publishes_todays_images_bit_for_bit(rig):
    import hashlib

    from dhc_ros.core.render import PlaneRenderer

    h, sim, _, _, got = rig
    assert sim.get_parameter('world_file').value == '' and sim.world is None
    assert type(sim.sim.renderer) is PlaneRenderer
    # The start view's grey frame before worlds existed (test/core/test_render.py, BEFORE_WORLDS).
    frame = msg_to_gray(got['image'][-1])
    assert hashlib.sha256(frame.tobytes()).hexdigest()[:16] == '5b41cc15a179c9d2'


L_START = [2.0, 0.0, 0.0]  # on leg 1 of the L route, looking along it at the corner's far wall


def texture_seen_from_l_start(img, tex_shape):
    """Sample `img` where the pinhole camera at L_START sees each pixel of corner_far's texture.

    From first principles: the wall is x = 8, 4 x 4 m centred at (8, 0, 1), textured toward -x;
    its texture's columns run along -y (the right of a viewer looking along +x) and its rows
    downward. The camera at (2, 0, 0) looks along +x: a wall point (8, y, z) is at camera
    (x, y, z) = (-y, -z, 6).
    """
    cam = CAMERAS['tum_freiburg1']
    th, tw = tex_shape
    tu, tv = np.meshgrid(np.arange(tw, dtype=float), np.arange(th, dtype=float))
    y = 2.0 - (tu + 0.5) * 4.0 / tw
    z = 3.0 - (tv + 0.5) * 4.0 / th
    u = cam.fx * (-y) / 6.0 + cam.cx
    v = cam.fy * (-z) / 6.0 + cam.cy
    return cv2.remap(img, u.astype(np.float32), v.astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0), v >= 0


@pytest.mark.parametrize('rig', [[Parameter('world_file', value='l_route'),
                                  Parameter('start_pose', value=L_START)]], indirect=True)
def test_the_l_world_shows_the_expected_wall_from_a_pose_on_the_route(rig):
    from dhc_ros.core.render import WorldRenderer

    h, sim, _, _, got = rig
    assert isinstance(sim.sim.renderer, WorldRenderer)
    assert sim.world.source.endswith('config/worlds/l_route.yaml')
    frame = msg_to_gray(got['image'][-1])
    # Exactly the core's render of the world at the pose.
    np.testing.assert_array_equal(frame, sim.sim.renderer.render(L_START, mono=True))
    # The wall ahead is corner_far: its photo, rectified from where a pinhole camera sees it,
    # matches that photo and no other wall's.
    names = [r.name for r in sim.world.rectangles]
    textures = {r.name: cv2.cvtColor(r.texture, cv2.COLOR_BGR2GRAY) for r in sim.world.textured_rects()}
    ahead = textures['corner_far']
    seen, valid = texture_seen_from_l_start(frame, ahead.shape)
    small = (slice(None, None, 4), slice(None, None, 4))  # texture detail finer than the image's pixels
    scores = {}
    for name in names:
        tex = cv2.resize(textures[name], (ahead.shape[1], ahead.shape[0]), interpolation=cv2.INTER_AREA)
        a = cv2.GaussianBlur(seen, (0, 0), 2.0)[small][valid[small]].astype(float)
        b = cv2.GaussianBlur(tex, (0, 0), 2.0)[small][valid[small]].astype(float)
        a, b = a - a.mean(), b - b.mean()
        scores[name] = float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))
    assert scores['corner_far'] > 0.95, scores
    assert max(v for k, v in scores.items() if k != 'corner_far') < 0.5, scores
    # The side walls are in view too, and the default wall's image is not.
    assert sim.sim.renderer.coverage(L_START)['leg1_right'] > 0.05
    assert not np.array_equal(frame, Simulator(SC, load_texture(DEFAULT_TEXTURE)).render(L_START, mono=True))


def test_a_bad_world_file_refuses_to_start_naming_file_rectangle_and_field(tmp_path):
    path = tmp_path / 'broken_world.yaml'
    path.write_text('rectangles:\n  - {name: north, position: [1.0, 0.0, 0.0], size: [2.0, -1.0], '
                    'image: coffee}\n')
    h = Harness()
    try:
        with pytest.raises(ValueError, match=r'broken_world.yaml: rectangle 0 \(north\): size'):
            SimNode(context=h.context, parameter_overrides=[Parameter('world_file', value=str(path))])
        with pytest.raises(FileNotFoundError, match='no_such_world'):
            SimNode(context=h.context, parameter_overrides=[Parameter('world_file', value='no_such_world')])
    finally:
        h.close()
