"""dhc bag process: the nodes' core code on recorded images, deterministic outputs, parameters."""

import csv
import json
import math

import cv2
import numpy as np
import pytest
import yaml
from bag_helpers import Harness, decoded, dhc
from rclpy.serialization import serialize_message

from dhc_ros.bag.offline import ControllerReplay, ProcessOptions, process_bag, read_camera_info_file
from dhc_ros.bag.storage import BagError, BagReader, BagWriter
from dhc_ros.bag.synth import write_sim_bag
from dhc_ros.core.control import direct_command
from dhc_ros.msgs.images import image_to_msg, msg_to_gray
from dhc_ros.nodes.controller_node import ControllerNode
from dhc_ros.nodes.tracker_node import TrackerNode
from dhc_ros.params import controller_params, tracker_params
from dhc_ros.params.controller_params import ControllerSettings


@pytest.fixture(scope='module')
def cam_bag(tmp_path_factory):
    """1 s of the simulator's camera along the paper's path (30 Hz, mono8)."""
    d = tmp_path_factory.mktemp('cam')
    return write_sim_bag(d / 'cam', 1.0, encoding='mono8')['path']


@pytest.fixture(scope='module')
def processed(cam_bag, tmp_path_factory):
    """cam_bag processed with the nodes' defaults: (summary, output folder)."""
    out = tmp_path_factory.mktemp('processed') / 'default'
    return process_bag(cam_bag, out), out


def _rows(out, event='frame'):
    with open(out / 'results.csv') as f:
        return [r for r in csv.DictReader(f) if event is None or r['event'] == event]


def _files(d):
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob('*')) if p.is_file()}


def test_outputs_and_determinism(cam_bag, processed, tmp_path):
    a, out_a = processed
    b = process_bag(cam_bag, tmp_path / 'b')
    assert a['frames'] == b['frames'] == 30 and a['tracked'] == 30
    fa, fb = _files(out_a), _files(tmp_path / 'b')
    assert set(fa) == {'results/metadata.yaml', 'results/results.mcap', 'results.csv', 'summary.json',
                       'plots.png'}
    for name in fa:
        assert fa[name] == fb[name], f'{name} differs between two runs'
    assert cv2.imdecode(np.frombuffer(fa['plots.png'], np.uint8), cv2.IMREAD_COLOR).shape == (1000, 800, 3)
    with BagReader(out_a / 'results') as r:
        counts = {t: r.topics[t].count for t in r.topics}
    rows = _rows(out_a, None)
    n_cmd = sum(1 for r in rows if r['vx'])
    assert counts == {'/homography': 30, '/tracker/status': 30, '/cmd_vel': n_cmd, '/goal_reached': n_cmd}
    status = decoded(out_a / 'results', '/tracker/status')
    fields = {kv.key: kv.value for kv in status[-1].status[0].values}
    assert fields['state'] == 'tracking' and int(fields['frames']) == 30
    summary = json.loads(fa['summary.json'])
    assert summary['controller']['accepted'] == 30 and summary['controller_parameters']['c1'] == -0.5


def test_commands_are_the_controller_law_of_the_tracked_h(processed):
    _summary, out = processed
    rows = _rows(out)
    law = ControllerSettings.from_parameters(controller_params.TABLE.defaults()).law
    hs = decoded(out / 'results', '/homography')
    assert len(hs) == len(rows)
    for row, hmsg in zip(rows, hs, strict=True):
        h = np.array([float(row[f'h{i}{j}']) for i in range(3) for j in range(3)]).reshape(3, 3)
        np.testing.assert_array_equal(h.reshape(-1), hmsg.data)
        cmd = direct_command(h, law)
        assert (float(row['vx']), float(row['vy']), float(row['wz'])) == (cmd.vx, cmd.vy, cmd.wz)
        assert float(row['h_error']) == pytest.approx(np.linalg.norm(h - np.eye(3)))


def test_parameter_files_change_the_run(cam_bag, processed, tmp_path, capsys):
    ctl = tmp_path / 'controller.yaml'
    ctl.write_text(yaml.safe_dump({'controller_node': {'ros__parameters': {
        'c1': -1.0, 'vx_max': 2.0, 'vy_max': 2.0, 'wz_max': 2.0, 'no_such_parameter': 1}}}))
    trk = tmp_path / 'tracker.yaml'
    trk.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'min_inliers': 10000}}}))
    rc, _out, err = dhc(capsys, 'bag', 'process', cam_bag, '--out', tmp_path / 'fast', '--params', ctl,
                        '--no-plots')
    assert rc == 0, err
    base, base_out = processed
    fast, slow = _rows(tmp_path / 'fast'), _rows(base_out)
    assert abs(float(fast[0]['vx'])) > abs(float(slow[0]['vx']))  # higher gain, looser limits
    assert fast[0]['h00'] == slow[0]['h00']  # the tracker is unchanged
    summary = json.loads((tmp_path / 'fast' / 'summary.json').read_text())
    assert summary['controller_parameters']['c1'] == -1.0
    assert any('no_such_parameter' in w for w in summary['warnings'])
    assert base['tracked'] == 30
    # The tracker's gate from the '/**' section: nothing passes, no command but watchdog zeros.
    r = process_bag(cam_bag, tmp_path / 'strict', ProcessOptions(params_files=(str(trk),), plots=False))
    assert r['tracked'] == 0
    assert {row['gate'] for row in _rows(tmp_path / 'strict')} == {'min_inliers'}
    assert all(float(row['vx']) == 0 for row in _rows(tmp_path / 'strict', 'watchdog'))


def test_opencv_threads_as_the_node_sets_them_for_the_run_only(cam_bag, tmp_path, monkeypatch):
    from dhc_ros.core import feature_tracker

    seen = []
    original = feature_tracker.Tracker.process

    def process(self, gray):
        seen.append(cv2.getNumThreads())
        return original(self, gray)

    monkeypatch.setattr(feature_tracker.Tracker, 'process', process)
    before = cv2.getNumThreads()
    process_bag(cam_bag, tmp_path / 'one', ProcessOptions(plots=False))  # the node's default: 1
    assert set(seen) == {1} and cv2.getNumThreads() == before
    params = tmp_path / 'threads.yaml'
    params.write_text(yaml.safe_dump({'tracker_node': {'ros__parameters': {'opencv_threads': 2}}}))
    seen.clear()
    process_bag(cam_bag, tmp_path / 'two', ProcessOptions(params_files=(str(params),), plots=False))
    assert set(seen) == {2} and cv2.getNumThreads() == before


@pytest.mark.parametrize('body, message', [
    ({'controller_node': {'ros__parameters': {'c1': -1}}}, 'c1 must be double'),
    ({'controller_node': {'ros__parameters': {'c1': 5.0}}}, 'c1 must be in [-100.0, -1e-06]'),
    ({'/**/controller_node': {'ros__parameters': {'n': [0.0, 1.0]}}}, 'n must have 3 elements'),
    ({'controller_node': {'ros__parameters': {'policy': 'best'}}}, 'policy'),
    ({'controller_node': {'ros__parameters': {'n': [0.5, 0.0, -0.5]}}}, 'n[2] must be > 0'),
    ({'tracker_node': {'ros__parameters': {'detector': 7}}}, 'detector must be string'),
    ({'tracker_node': {'parameters': {}}}, 'no ros__parameters'),
    ([1, 2, 3], 'not a ROS parameter file'),
])
def test_bad_parameter_files(cam_bag, tmp_path, capsys, body, message):
    f = tmp_path / 'bad.yaml'
    f.write_text(yaml.safe_dump(body))
    rc, _out, err = dhc(capsys, 'bag', 'process', cam_bag, '--out', tmp_path / 'out', '--params', f)
    assert rc == 2 and message in err, err
    assert not (tmp_path / 'out').exists()


def test_goal_image_and_camera_info_files(cam_bag, processed, tmp_path):
    goal_msg = decoded(cam_bag, '/camera/goal_image')[0]
    cv2.imwrite(str(tmp_path / 'goal.png'), msg_to_gray(goal_msg))
    k = np.array(decoded(cam_bag, '/camera/camera_info')[0].k).reshape(3, 3)
    calib = {'image_width': 640, 'image_height': 480, 'camera_name': 'cam',
             'camera_matrix': {'rows': 3, 'cols': 3, 'data': k.reshape(-1).tolist()},
             'distortion_model': 'plumb_bob',
             'distortion_coefficients': {'rows': 1, 'cols': 5, 'data': [0.0] * 5}}
    (tmp_path / 'cam.yaml').write_text(yaml.safe_dump(calib))
    recorded = processed[1]
    process_bag(cam_bag, tmp_path / 'files', ProcessOptions(goal_image_file=str(tmp_path / 'goal.png'),
                                                            camera_info_file=str(tmp_path / 'cam.yaml'),
                                                            plots=False))
    assert (recorded / 'results.csv').read_bytes() == (tmp_path / 'files' / 'results.csv').read_bytes()
    scaled = k * np.array([[1.2, 1, 1], [1, 1.2, 1], [1, 1, 1]])
    calib['camera_matrix']['data'] = scaled.reshape(-1).tolist()
    (tmp_path / 'other.yaml').write_text(yaml.safe_dump(calib))
    process_bag(cam_bag, tmp_path / 'other', ProcessOptions(camera_info_file=str(tmp_path / 'other.yaml'),
                                                            plots=False))
    assert _rows(tmp_path / 'other')[0]['h02'] != _rows(recorded)[0]['h02']
    for opts, message in ((ProcessOptions(goal_image_file=str(tmp_path / 'none.png')), 'does not exist'),
                          (ProcessOptions(goal_image_file=str(tmp_path / 'cam.yaml')), 'cannot be read'),
                          (ProcessOptions(camera_info_file=str(tmp_path / 'goal.png')), 'not a camera')):
        with pytest.raises(BagError, match=message):
            process_bag(cam_bag, tmp_path / 'x', opts)
        assert not (tmp_path / 'x').exists()


def test_lost_target_and_bad_images(tmp_path):
    """Black frames: lost, then the watchdog's zeros at `rate` after `timeout`; bad images dropped."""
    src = write_sim_bag(tmp_path / 'src', 0.5, encoding='mono8')['path']
    period = 33_333_333
    with BagReader(src) as r, BagWriter(tmp_path / 'lost') as w:
        w.add_topic('/camera/goal_image', 'sensor_msgs/msg/Image')
        w.add_topic('/camera/image_raw', 'sensor_msgs/msg/Image')
        w.add_topic('/camera/camera_info', 'sensor_msgs/msg/CameraInfo')
        last = 0
        for topic, _ty, t, data in r.messages(['/camera/goal_image', '/camera/image_raw',
                                               '/camera/camera_info']):
            w.write(topic, t, data)
            last = t
        black = serialize_message(image_to_msg(np.zeros((480, 640), np.uint8), 'mono8'))
        for i in range(1, 31):  # one second without the target
            w.write('/camera/image_raw', last + i * period, black)
        bad = image_to_msg(np.zeros((480, 640), np.uint8), 'mono8')
        bad.encoding = '16UC1'
        w.write('/camera/image_raw', last + 31 * period, serialize_message(bad))
    res = process_bag(tmp_path / 'lost', tmp_path / 'out', ProcessOptions(plots=False))
    assert res['dropped']['encoding'] == 1 and res['tracked'] == 15
    rows = _rows(tmp_path / 'out', None)
    frames = [r for r in rows if r['event'] == 'frame']
    assert frames[-1]['state'] == 'dropped' and frames[-1]['gate'] == 'encoding'
    assert all(r['state'] == 'lost' for r in frames[15:-1])
    last_valid = float(frames[14]['time_s'])
    ticks = [float(r['time_s']) for r in rows if r['event'] == 'watchdog' and float(r['time_s']) > last_valid]
    assert ticks and ticks[0] > last_valid + 0.5 and ticks[0] <= last_valid + 0.55 + 1e-9
    assert np.allclose(np.diff(ticks), 0.05)


def test_controller_replay_matches_the_node_rules():
    s = ControllerSettings.from_parameters(controller_params.TABLE.defaults())
    rep = ControllerReplay(s, 0)
    ms = 1_000_000
    # Before any homography: zeros at 20 Hz.
    assert [t for t, *_ in rep.advance(120 * ms)] == [0, 50 * ms, 100 * ms]
    h = np.eye(3)
    h[0, 2] = 0.3
    out, reason = rep.on_homography(h, 130 * ms)
    assert reason is None and out[1].vx == direct_command(h, s.law).vx
    assert rep.advance(600 * ms) == []  # fresh for 0.5 s
    zeros = rep.advance(700 * ms)
    assert [t for t, *_ in zeros] == [650 * ms, 700 * ms] and rep.counts['timeouts'] == 1
    bad = np.full((3, 3), math.nan)
    out, reason = rep.on_homography(bad, 710 * ms)
    assert out is None and 'nan' in reason.lower() and rep.counts['dropped'] == 1
    # At the goal, with stop_at_goal, zeros after goal_consecutive identities.
    for i in range(s.goal_consecutive):
        out, _ = rep.on_homography(np.eye(3), (720 + i) * ms)
    assert out[2] is True and (out[1].vx, out[1].vy, out[1].wz) == (0.0, 0.0, 0.0)


def test_offline_defaults_are_the_nodes_parameters():
    """What process takes as defaults is what the running nodes declare."""
    h = Harness()
    try:
        for cls, table in ((TrackerNode, tracker_params.TABLE), (ControllerNode, controller_params.TABLE)):
            node = h.add(cls(context=h.context), spin=False)
            live = {name: node.get_parameter(name).value for name in table.names}
            assert live == table.defaults()
    finally:
        h.close()


def test_camera_info_file_carries_the_distortion(tmp_path):
    calib = {'image_width': 640, 'image_height': 480, 'camera_name': 'cam',
             'camera_matrix': {'rows': 3, 'cols': 3, 'data': [500.0, 0, 320, 0, 500, 240, 0, 0, 1]},
             'distortion_model': 'plumb_bob',
             'distortion_coefficients': {'rows': 1, 'cols': 5, 'data': [-0.28, 0.07, 0.0, 0.0, 0.0]},
             'projection_matrix': {'rows': 3, 'cols': 4,
                                   'data': [450.0, 0, 318, 0, 0, 452, 241, 0, 0, 0, 1, 0]}}
    f = tmp_path / 'cam.yaml'
    f.write_text(yaml.safe_dump(calib))
    cam = read_camera_info_file(str(f))
    assert cam.lens.model == 'plumb_bob' and cam.lens.D.tolist() == [-0.28, 0.07, 0.0, 0.0, 0.0]
    rect = read_camera_info_file(str(f), rectified=True)
    assert rect.lens.is_pinhole and rect.K[0, 0] == 450.0
    for model, d, message in (('fisheye', [0.1] * 4, "unknown distortion model 'fisheye'"),
                              ('plumb_bob', [0.1] * 4, 'takes 5 coefficients, D has 4')):
        calib['distortion_model'], calib['distortion_coefficients']['data'] = model, d
        f.write_text(yaml.safe_dump(calib))
        with pytest.raises(BagError, match=f'{f}: .*{message}'):
            read_camera_info_file(str(f))
def test_controller_replay_ramps_holds_and_falls_silent_as_the_node_does():
    """The limits, zero_hold and start_enabled replay; there is no enable service or e-stop."""
    ms = 1_000_000
    s = ControllerSettings.from_parameters({**controller_params.TABLE.defaults(),
                                            'max_decel': [2.0, 2.0, 4.0], 'zero_hold': 0.2,
                                            'goal_consecutive': 2})
    rep = ControllerReplay(s, 0)
    h = np.eye(3)
    h[0, 2] = 0.3  # vy saturates at 0.5 m/s
    out, _ = rep.on_homography(h, 10 * ms)
    assert abs(out[1].vy) == 0.5  # default max_accel: no limit in practice
    ticks = rep.advance(2000 * ms)
    vy = [abs(c.vy) for t, c, _, _ in ticks if t > 10 * ms]
    # Stale after 0.5 s: 0.1 m/s a tick down to zero, zeros for 0.2 s, then nothing.
    assert vy == pytest.approx([0.4, 0.3, 0.2, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert {state for *_, state in ticks} == {'timed_out'}
    # At the goal: goal_reached with every homography, cmd_vel silent after zero_hold.
    outs = [rep.on_homography(np.eye(3), (2000 + 33 * k) * ms)[0] for k in range(12)]
    assert [o[2] for o in outs] == [False] + [True] * 11
    assert outs[-1][1] is None and outs[2][1] is not None
    off = ControllerReplay(ControllerSettings.from_parameters(
        {**controller_params.TABLE.defaults(), 'start_enabled': False}), 0)
    out, _ = off.on_homography(h, 10 * ms)
    assert out[1] is None and out[2] is False  # replayed as the node starts: disabled


def test_odometry_is_replayed_for_the_normal_estimate_only_when_the_controller_uses_it(cam_bag, tmp_path):
    from nav_msgs.msg import Odometry

    with BagReader(cam_bag) as r, BagWriter(tmp_path / 'with_odom') as w:
        for name, conn in r.topics.items():
            w.add_topic(name, conn.msgtype)
        w.add_topic('/odom', 'nav_msgs/msg/Odometry')
        for topic, _ty, t, data in r.messages(list(r.topics)):
            w.write(topic, t, data)
            if topic == '/camera/image_raw':
                odom = Odometry()
                odom.pose.pose.position.x = 1e-9 * t
                odom.pose.pose.orientation.w = 1.0
                w.write('/odom', t, serialize_message(odom))
    params = tmp_path / 'estimate.yaml'
    estimate = {'n_source': 'estimate', 'use_odom': True}
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': estimate}}))
    on = process_bag(tmp_path / 'with_odom', tmp_path / 'on', ProcessOptions(params_files=(str(params),),
                                                                             plots=False))
    assert on['controller']['odometry'] == 30 and not on['warnings']
    off = process_bag(tmp_path / 'with_odom', tmp_path / 'off', ProcessOptions(plots=False))
    assert off['controller']['odometry'] == 0  # n_source parameter: odometry is not read
    missing = process_bag(cam_bag, tmp_path / 'missing', ProcessOptions(params_files=(str(params),),
                                                                        plots=False))
    assert missing['controller']['odometry'] == 0
    assert any('use_odom is set' in w and '/odom' in w for w in missing['warnings'])
