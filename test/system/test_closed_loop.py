"""The closed loop: sim, tracker and controller converge, and survive faults (ground truth).

Runs use c1 = c2 = -1 (twice the default gains) so that each takes ~15 s instead of ~25 s;
saturation stays at the defaults (0.5 m/s, 0.5 rad/s).
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from rclpy_harness import Harness
from sensor_msgs.msg import Image

from dhc_ros.core.paper import L_E
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.nodes.controller_node import ControllerNode
from dhc_ros.nodes.sim_node import SimNode
from dhc_ros.nodes.tracker_node import TrackerNode
from dhc_ros.system.closed_loop import ClosedLoop, LoopOptions
from dhc_ros.system.run_monitor import RunMonitor

pytestmark = pytest.mark.slow
SC = paper_scenario()
FAST = {'c1': -1.0, 'c2': -1.0}
T_MAX = 60.0  # s, per run; the runs here take 10-20 s
WATCHDOG = 0.5 + 1.0 / 20.0  # controller timeout + one watchdog period
# The fault tests run with acceleration limits on (nav2 velocity_smoother's defaults): a stop
# ramps down, from the 0.5 m/s saturation, within RAMP.
LIMITS = {'max_accel': [2.5, 2.5, 3.2], 'max_decel': [2.5, 2.5, 3.2]}
RAMP = max(0.5 / a for a in LIMITS['max_decel'])
STARTS = [SC.start, (-2.0, 0.0, 0.3), (0.0, -3.0, 0.6), (3.0, -1.0, 0.9)]


@pytest.mark.parametrize('start', STARTS, ids=lambda s: 'start=' + ','.join(f'{v:.2f}' for v in s))
def test_three_nodes_in_one_executor_converge(start):
    h = Harness()
    try:
        h.add(SimNode(context=h.context, parameter_overrides=[
            Parameter('start_pose', value=[float(v) for v in start])]))
        h.add(TrackerNode(context=h.context))
        h.add(ControllerNode(context=h.context, parameter_overrides=[
            Parameter(k, value=v) for k, v in FAST.items()]))
        mon = h.add(RunMonitor(context=h.context))
        arrived = h.spin_until(lambda: mon.distance() < L_E and mon.rec.goal_reached, T_MAX)
        assert arrived, (start, mon.error(), mon.rec.tracker)
        assert mon.rec.tracker['state'] == 'tracking'
    finally:
        h.close()


def fast_loop(**sim) -> LoopOptions:
    return LoopOptions(t_max=T_MAX, sim=sim, controller=dict(FAST, **LIMITS))


def run_until_moving(loop: ClosedLoop, distance: float = 6.0) -> None:
    assert loop.spin_until(lambda: loop.monitor.distance() < distance, 30.0), loop.monitor.error()


def first_zero_after(loop: ClosedLoop, t: float) -> float:
    return next(tc for tc, *u in loop.monitor.rec.cmds if tc > t and not any(u))


def test_tracker_killed_stops_the_vehicle_and_a_restart_resumes(tmp_path):
    with ClosedLoop(fast_loop(), log_dir=tmp_path) as loop:
        run_until_moving(loop)
        t_kill = loop.monitor.now()
        loop.procs.kill('tracker_node')
        loop.spin(2.5)
        assert first_zero_after(loop, t_kill) - t_kill <= WATCHDOG + RAMP + 0.25
        assert not any(any(u) for tc, *u in loop.monitor.rec.cmds if tc > t_kill + WATCHDOG + RAMP + 0.25)
        # The ramp down: no step between published commands beyond max_decel.
        cmds = [(tc, np.array(u)) for tc, *u in loop.monitor.rec.cmds if tc > t_kill]
        for (t0, u0), (t1, u1) in zip(cmds, cmds[1:], strict=False):
            assert np.all(np.abs(u1 - u0) <= np.array(LIMITS['max_decel']) * (t1 - t0 + 0.06) + 1e-9)
        # Ground truth: still after the watchdog (and the simulator's own 0.5 s command timeout).
        assert loop.monitor.moved_since(t_kill + 1.0) < 0.005
        assert loop.monitor.distance() > 1.0  # it stopped on the way, not at the goal
        loop.start('tracker_node')
        assert loop.run_to_goal(), loop.summary(False)


def test_thirty_percent_of_frames_dropped_still_converges(tmp_path):
    with ClosedLoop(fast_loop(drop_probability=0.3), log_dir=tmp_path) as loop:
        assert loop.run_to_goal(), loop.summary(False)


def test_target_hidden_for_two_seconds_stops_then_continues(tmp_path):
    with ClosedLoop(fast_loop(), log_dir=tmp_path) as loop:
        run_until_moving(loop)
        t_hide = loop.monitor.now()
        loop.set_parameters('sim_node', {'occlude_target': True})
        loop.spin(2.0 - (loop.monitor.now() - t_hide))
        assert loop.monitor.moved_since(t_hide + 1.0) < 0.005  # stopped while hidden
        assert loop.monitor.rec.tracker.get('state') != 'tracking'
        d_hidden = loop.monitor.distance()
        loop.set_parameters('sim_node', {'occlude_target': False})
        loop.spin(2.0)
        assert loop.monitor.distance() < d_hidden - 0.1  # moving again
        assert loop.run_to_goal(), loop.summary(False)


def test_converges_on_a_base_with_dynamics(tmp_path):
    """`dhc demo --realistic-base`'s base: 80 ms delay, 0.15 s lag, 1 m/s^2 and 2 rad/s^2, noise."""
    from nav_msgs.msg import Odometry

    from dhc_ros.params.presets import REALISTIC_BASE

    with ClosedLoop(fast_loop(**REALISTIC_BASE), log_dir=tmp_path) as loop:
        twists = []  # (physics time in ns, body velocity): what the base actually did
        loop.monitor.create_subscription(Odometry, 'odom', lambda m: twists.append((
            m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
            (m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.angular.z))), 100)
        assert loop.run_to_goal(), loop.summary(False)
    assert 'actuation_delay=0.08' in (tmp_path / 'sim_node.log').read_text()
    v = np.array([u for _, u in twists])
    assert len(v) > 100 and np.abs(v[:, 0]).max() > 0.4  # it drove (saturation 0.5 m/s)
    dt = np.diff([t for t, _ in twists]) * 1e-9
    dv = np.abs(np.diff(v, axis=0))
    limit = np.array(REALISTIC_BASE['max_accel'])
    assert np.all(dv <= limit * dt[:, None] + 1e-9), (dv / dt[:, None]).max(axis=0)


def malformed_images():
    good = dict(height=480, width=640, encoding='bgr8', is_bigendian=0, step=640 * 3)
    kinds = [
        dict(good, encoding='16UC1'),  # unsupported encoding (a depth image)
        dict(good, step=100),  # step shorter than a row
        dict(good, height=0, width=0, step=0),  # zero size
        dict(good, data_len=640 * 3 * 100),  # data length does not match height * step
        dict(good, height=240, width=320, step=320 * 3),  # size differs from CameraInfo
    ]
    out = []
    for k in kinds:
        n = k.pop('data_len', k['height'] * k['step'])
        msg = Image(**k)
        msg.header.frame_id = 'camera_optical_frame'
        msg.data = bytes(np.random.default_rng(0).integers(0, 255, n, dtype=np.uint8))
        out.append(msg)
    return out


def tracker_dropped(loop: ClosedLoop) -> int:
    return int(loop.monitor.rec.tracker.get('dropped', 0))


def tracker_discarded(loop: ClosedLoop) -> int:
    """Images the tracker dropped, or replaced by a newer one before it looked at them."""
    return tracker_dropped(loop) + int(loop.monitor.rec.tracker.get('skipped', 0))


def test_burst_of_malformed_images_no_crash_no_motion(tmp_path):
    with ClosedLoop(fast_loop(), log_dir=tmp_path) as loop:
        run_until_moving(loop)
        # Hide the real target so that only the malformed images could cause motion.
        loop.set_parameters('sim_node', {'occlude_target': True})
        loop.spin(1.5)
        pub = loop.monitor.create_publisher(Image, 'camera/image_raw', qos_profile_sensor_data)
        before, dropped_before = tracker_discarded(loop), tracker_dropped(loop)
        t_burst = loop.monitor.now()
        for _ in range(40):
            for msg in malformed_images():
                msg.header.stamp = loop.monitor.get_clock().now().to_msg()
                pub.publish(msg)
            loop.spin(0.025)
        loop.spin(1.5)  # the tracker status comes at its own rate
        assert loop.procs.alive('tracker_node') and not loop.dead()
        # The tracker works on the newest image only (a depth-1 queue): of each group of five
        # sent at once, DDS keeps the last, and the node may replace one more (skipped). At
        # least one a group reaches it, and every one it looks at is refused.
        assert tracker_discarded(loop) - before >= 30
        assert tracker_dropped(loop) - dropped_before >= 25
        assert not any(any(u) for tc, *u in loop.monitor.rec.cmds if tc > t_burst)
        assert loop.monitor.moved_since(t_burst) < 0.005
        loop.set_parameters('sim_node', {'occlude_target': False})
        assert loop.run_to_goal(), loop.summary(False)


def test_demo_converges_through_installed_executables_and_writes_its_run_folder(tmp_path):
    exe = Path(sys.executable).parent / 'dhc'
    proc = subprocess.run([str(exe), 'demo', '--out', str(tmp_path), '--t-max', '90'], capture_output=True,
                          text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    run = next(tmp_path.iterdir())
    summary = json.loads((run / 'summary.json').read_text())
    assert summary['reached'] and summary['final_distance'] < L_E
    assert summary['dead_processes'] == [] and all(c == 0 for c in summary['exit_codes'].values())
    assert (run / 'fig5.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    counts = summary['bag']['messages']
    for topic in ('/cmd_vel', '/homography', '/odom', '/tracker/status', '/camera/image_raw'):
        assert counts.get(topic, 0) > 0, (topic, counts)
    # The bag holds the whole run: the odometry messages and commands the demo's own monitor
    # saw from the (re)start on (both drained at either end), give or take one message that
    # reached one subscriber and not yet the other at each end.
    assert abs(counts['/odom'] - summary['odom_messages']) <= 2, (counts, summary['odom_messages'])
    assert abs(counts['/cmd_vel'] - summary['commands']) <= 2, (counts, summary['commands'])
    assert (run / 'bag' / 'metadata.yaml').is_file()
    assert not math.isnan(summary['time_s'])
    assert 'GOAL REACHED' in proc.stdout
    # After its reset the demo always knows when the motion started (from the ground truth, or
    # the reset if the first pose heard was already off the start), and times the law from it.
    a = summary['arrival']
    assert a['motion_start_from'] in ('ground truth', 'reset') and a['motion_start_s'] < 1.0, a
    assert a['motion_to_goal_s'] == pytest.approx(summary['time_s'] - a['motion_start_s'], abs=1e-3)
    assert 'from the start of the motion' in proc.stdout


@pytest.mark.parametrize('sig', ['SIGINT', 'SIGTERM'])
def test_demo_interrupted_leaves_no_process_behind(tmp_path, sig):
    import signal
    import time

    import psutil

    exe = Path(sys.executable).parent / 'dhc'
    proc = subprocess.Popen([str(exe), 'demo', '--out', str(tmp_path), '--no-bag'], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 30.0
        kids = []
        while time.monotonic() < deadline and len(kids) < 3:
            time.sleep(0.5)
            kids = psutil.Process(proc.pid).children(recursive=True)
        assert len(kids) >= 3
        time.sleep(3.0)  # nodes up and talking
        proc.send_signal(getattr(signal, sig))
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, out[-2000:]
    gone, alive = psutil.wait_procs(kids, timeout=5)
    assert not alive, [p.cmdline() for p in alive]
    summary = json.loads(next(tmp_path.iterdir()).joinpath('summary.json').read_text())
    assert summary['interrupted'] and not summary['reached']


def test_drain_takes_every_queued_message_not_one_per_subscription():
    """rclpy yields one message per subscription per round: a backlog needs many rounds."""
    import time

    from std_msgs.msg import Int32

    from dhc_ros.system.closed_loop import drain_executor

    h = Harness()
    try:
        got = {'a': [], 'b': []}
        node = h.node('drain_test')
        for name in got:
            node.create_subscription(Int32, name, lambda m, n=name: got[n].append(m.data), 100)
        pubs = {name: node.create_publisher(Int32, name, 100) for name in got}
        assert h.spin_until(lambda: all(p.get_subscription_count() for p in pubs.values()), 5.0)
        for i in range(20):
            for p in pubs.values():
                p.publish(Int32(data=i))
        time.sleep(0.5)  # delivered to the readers, not yet taken
        assert drain_executor(h.executor)
        assert got == {'a': list(range(20)), 'b': list(range(20))}
    finally:
        h.close()


# --- a camera like a real one (issue 14) ------------------------------------------------------
def test_lever_arm_compensation_against_none_on_the_same_camera(tmp_path):
    """A camera 0.5 m ahead of the rotation centre, pitched down: the controller with its mount
    (the lever arm compensated) and without the lever arm (camera_mount's x, y zeroed in the
    controller only), same start, same camera. Both converge; what the compensation changes is
    printed (pytest -s): time to goal and the base's path length.
    """
    mount = [0.5, 0.0, 0.3, 0.0, 0.12, 0.0]
    out = {}
    for name, ctrl_mount in (('compensated', mount), ('no lever arm', [0.0, 0.0] + mount[2:])):
        opts = LoopOptions(t_max=90.0, controller=dict(FAST, camera_mount=ctrl_mount))
        opts.sim['camera_mount'] = opts.tracker['camera_mount'] = mount
        # n and d of the level goal camera, 0.5 m ahead of the goal (2.5, 2.0), heading 0.
        opts.controller.update(n=[-0.7071067811865476, 0.0, 0.7071067811865476],
                               d=(10.0 - 2.5 - 2.0) / np.sqrt(2.0))
        with ClosedLoop(opts, log_dir=tmp_path / name.replace(' ', '_')) as loop:
            reached = loop.run_to_goal()
            summary = loop.summary(reached)
            poses = np.array(loop.monitor.rec.poses)
        assert reached, (name, summary)
        length = float(np.sum(np.linalg.norm(np.diff(poses[:, 1:3], axis=0), axis=1)))
        out[name] = (summary['time_s'], length)
    print('\nlever arm 0.5 m: ' + '; '.join(f'{k}: goal after {t:.1f} s, path {m:.2f} m'
                                            for k, (t, m) in out.items()))


def _realistic(only_mount: bool) -> LoopOptions:
    from dhc_ros.params.presets import REALISTIC

    opts = LoopOptions(t_max=90.0, controller=dict(FAST))
    if only_mount:
        mount = REALISTIC['sim']['camera_mount']
        opts.sim['camera_mount'] = opts.tracker['camera_mount'] = mount
        opts.controller.update({k: REALISTIC['controller'][k] for k in ('camera_mount', 'n', 'd')})
    else:
        for node in ('sim', 'tracker', 'controller'):
            getattr(opts, node).update(REALISTIC[node])
        opts.controller.update(FAST)
    return opts


def test_tilted_and_offset_camera_converges(tmp_path):
    with ClosedLoop(_realistic(only_mount=True), log_dir=tmp_path) as loop:
        assert loop.run_to_goal(), loop.summary(False)


def test_every_camera_realism_feature_at_once_converges(tmp_path):
    with ClosedLoop(_realistic(only_mount=False), log_dir=tmp_path) as loop:
        assert loop.run_to_goal(), loop.summary(False)
def test_n_source_estimate_from_a_wrong_guess_converges(tmp_path):
    """n_source estimate with odometry, from a 40 % wrong normal and d = 1 (the true d is 4.24 m).

    Without the estimate the translation gain is a quarter of the set one (d = 1); with it the
    run takes about as long as with the exact n and d (docs/normal-estimation.md).
    """
    n_true, d_true = SC.goal_normal()
    guess = [0.6 * float(n_true[0]), 0.0, 1.4 * float(n_true[2])]
    ctrl = dict(FAST, n_source='estimate', use_odom=True, n=guess, d=1.0)
    with ClosedLoop(LoopOptions(t_max=T_MAX, controller=ctrl), log_dir=tmp_path) as loop:
        reached = loop.run_to_goal()
        summary = loop.summary(reached)
        assert reached, summary
        loop.spin(1.5)  # one more 1 Hz status
        st = loop.monitor.rec.controller
        assert st.get('trustworthy') == 'True', st
        n_est = np.array([float(v) for v in st['n_estimate'].split()])
        angle = math.degrees(math.acos(min(1.0, float(n_est @ n_true))))
        assert angle < 2.0, st
        assert float(st['d_estimate']) == pytest.approx(d_true, rel=0.05), st
        print(json.dumps({'time_s': summary['time_s'], 'n_error_deg': angle,
                          'd_estimate': float(st['d_estimate'])}))
