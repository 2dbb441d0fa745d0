"""record and play through DDS: round trip from the simulator, closed loop vs offline, the CLI.

In-process runs (one context, one executor) deliver every message, images included: that is
what makes exact counts a fair expectation. Between processes, best-effort images can be lost
by DDS on a loaded machine, so the CLI tests use small reliable messages.
"""

import os
import signal
import subprocess
import threading
import time

import numpy as np
import pytest
from bag_helpers import DHC, Harness, decoded, payloads, string_bag
from std_msgs.msg import String

from dhc_ros.bag.info import summary
from dhc_ros.bag.offline import ProcessOptions, process_bag
from dhc_ros.bag.play import Player
from dhc_ros.bag.record import Recorder
from dhc_ros.bag.storage import BagReader, BagWriter
from dhc_ros.msgs.cdr import image_from_cdr
from dhc_ros.msgs.stamps import stamp_text
from dhc_ros.nodes.qos import LATCHED

pytestmark = pytest.mark.slow

@pytest.fixture
def harness():
    h = Harness()
    yield h
    h.close()


def _record_sim(h: Harness, out, seconds: float) -> dict:
    from dhc_ros.nodes.sim_node import SimNode

    sim = h.add(SimNode(context=h.context), spin=False)
    writer = BagWriter(out)
    rec = h.add(Recorder(writer, context=h.context))
    sim_topics = {'/camera/image_raw', '/camera/camera_info', '/camera/goal_image', '/goal_pose', '/odom'}
    # The recorder subscribes before the simulator's clock starts, so it sees every frame.
    assert h.spin_until(lambda: sim_topics <= set(rec.recorded_topics), 10.0), rec.recorded_topics
    h.executor.add_node(sim)
    h.spin_for(seconds)
    h.executor.remove_node(sim)
    h.spin_for(0.2)
    writer.close()
    return writer.topics


def test_record_play_record_round_trip(harness, tmp_path):
    counts1 = _record_sim(harness, tmp_path / 'first', 2.0)
    assert counts1['/camera/image_raw'] >= 20 and counts1['/camera/goal_image'] == 1
    for n in list(harness.nodes):
        harness.executor.remove_node(n)
        n.destroy_node()
    harness.nodes.clear()

    h = harness
    writer = BagWriter(tmp_path / 'second')
    h.add(Recorder(writer, context=h.context, node_name='recorder_two'))
    with BagReader(tmp_path / 'first') as bag:
        player = h.add(Player(bag, context=h.context), spin=False)
        stop = threading.Event()
        done = threading.Event()

        def play():
            try:
                assert not player.wait_for_subscribers(10.0, stop)
                player.play_once(rate=2.0, stop=stop)
            finally:
                done.set()

        th = threading.Thread(target=play, daemon=True)
        th.start()
        assert h.spin_until(done.is_set, 30.0)
        th.join(5.0)
        h.spin_for(0.3)
    writer.close()

    first, second = summary(tmp_path / 'first'), summary(tmp_path / 'second')
    assert [(t['name'], t['type'], t['count']) for t in first['topics']] == \
        [(t['name'], t['type'], t['count']) for t in second['topics']]
    # The player offered the recorded reliability and durability, so the second recorder
    # recorded the same QoS (the goal image stays transient-local).
    assert [t['qos'] for t in first['topics']] == [t['qos'] for t in second['topics']]
    for t in counts1:
        assert payloads(tmp_path / 'first', t) == payloads(tmp_path / 'second', t), t


def test_closed_loop_bag_processed_offline_gives_the_live_commands(harness, tmp_path):
    """sim + tracker + controller live; the recorded images, processed offline, give the same H and cmd."""
    from dhc_ros.nodes.controller_node import ControllerNode
    from dhc_ros.nodes.sim_node import SimNode
    from dhc_ros.nodes.tracker_node import TrackerNode

    h = harness
    sim = h.add(SimNode(context=h.context), spin=False)
    tracker = h.add(TrackerNode(context=h.context))
    ctrl = h.add(ControllerNode(context=h.context))
    writer = BagWriter(tmp_path / 'live')
    topics = ['/camera/image_raw', '/camera/camera_info', '/camera/goal_image', '/homography', '/cmd_vel',
              '/tracker/status']
    rec = h.add(Recorder(writer, topics, context=h.context))
    assert h.spin_until(lambda: set(topics) <= set(rec.recorded_topics) and tracker.pipeline.tracker.has_goal
                        and writer.counts['/camera/goal_image'] == 1, 10.0)
    h.executor.add_node(sim)
    h.spin_for(2.5)
    h.executor.remove_node(sim)
    h.spin_for(0.2)
    writer.close()
    n_images = writer.counts['/camera/image_raw']
    assert n_images >= 20
    # The live tracker processed or skipped (newest frame only) the recorded images; none dropped.
    # Its best-effort, depth-1 subscription may also lose a sample on a loaded machine before
    # the node sees it (uncounted).
    seen = tracker.pipeline.frames + tracker.pipeline.skipped
    assert 0.9 * n_images <= seen <= n_images
    assert sum(tracker.dropped.values()) == 0 and ctrl.counts['timeouts'] == 0

    # Offline, the frames the live tracker processed (its status names them): what the node saw.
    # The others it skipped (a newer one replaced them) or never received (best effort, loaded
    # machine); replaying them would start the offline tracks differently.
    processed = {stamp_text(m.header.stamp) for m in decoded(tmp_path / 'live', '/tracker/status')}
    with BagReader(tmp_path / 'live') as r, BagWriter(tmp_path / 'seen') as w:
        for topic, info in r.topics.items():
            w.add_topic(topic, info.msgtype)
        for topic, _ty, t, data in r.messages(list(r.topics)):
            image = topic == '/camera/image_raw'
            if not image or stamp_text(image_from_cdr(bytes(data)).header.stamp) in processed:
                w.write(topic, t, bytes(data))
    result = process_bag(tmp_path / 'seen', tmp_path / 'offline', ProcessOptions(plots=False))
    assert result['frames'] == len(processed) >= 0.5 * n_images

    import csv
    with open(tmp_path / 'offline' / 'results.csv') as f:
        frames = [r for r in csv.DictReader(f) if r['event'] == 'frame']
    h_live = np.array([m.data for m in decoded(tmp_path / 'live', '/homography')])
    h_off = np.array([m.data for m in decoded(tmp_path / 'offline' / 'results', '/homography')])
    n_h = sum(1 for r in frames if r['h00'])
    assert n_h >= 0.9 * len(frames) and len(h_live) == len(h_off) == n_h
    np.testing.assert_allclose(h_off, h_live, rtol=0, atol=1e-12)
    rows = [r for r in frames if r['controller'] == 'accepted']
    off = np.array([[float(r['vx']), float(r['vy']), float(r['wz'])] for r in rows])
    live = np.array([[m.linear.x, m.linear.y, m.angular.z] for m in decoded(tmp_path / 'live', '/cmd_vel')])
    # The live controller published zeros (watchdog) until the first homography, then one
    # command per homography. Far from the goal no command is zero.
    assert np.all(np.any(off != 0, axis=1))
    first = int(np.argmax(np.any(live != 0, axis=1)))
    assert np.all(live[:first] == 0)
    assert len(live) - first >= len(off)
    np.testing.assert_allclose(live[first:first + len(off)], off, rtol=0, atol=1e-12)
    assert np.all(live[first + len(off):] == 0)  # after the last homography: the watchdog's zeros


@pytest.mark.parametrize('sig, storage', [(signal.SIGINT, 'mcap'), (signal.SIGTERM, 'sqlite3')])
def test_cli_record_finishes_the_bag_on_a_signal(harness, tmp_path, sig, storage):
    node = harness.node('talker')
    chatter = node.create_publisher(String, 'chatter', 10)
    latched = node.create_publisher(String, 'latched', LATCHED)
    latched.publish(String(data='goal'))  # before the recorder exists
    out = tmp_path / 'rec'
    proc = subprocess.Popen([*DHC, 'bag', 'record', str(out), '--topics', 'chatter', '/latched',
                             '--storage', storage], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(os.environ))
    try:
        assert harness.spin_until(lambda: chatter.get_subscription_count() > 0
                                  and latched.get_subscription_count() > 0, 30.0)
        for i in range(20):
            chatter.publish(String(data=f'msg {i}'))
            harness.spin_for(0.02)
        # While recording, only a hidden temporary folder exists.
        assert not out.exists()
        assert [p.name for p in tmp_path.iterdir() if p.name.startswith('.rec.')]
        harness.spin_for(0.5)
        proc.send_signal(sig)
        _out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ['rec']
    s = summary(out)
    assert s['storage'] == storage
    assert {t['name']: t['count'] for t in s['topics']} == {'/chatter': 20, '/latched': 1}
    assert [m.data for m in decoded(out, '/chatter')] == [f'msg {i}' for i in range(20)]
    assert next(t for t in s['topics'] if t['name'] == '/latched')['qos'] == 'reliable transient_local'


def test_cli_play_timing_rate_and_latched_topic(harness, tmp_path):
    bag = string_bag(tmp_path / 'strings', n=20, period_ns=50_000_000)  # 0.95 s of /chatter
    got, stamps = [], []
    node = harness.node('listener')
    node.create_subscription(String, 'chatter',
                             lambda m: (got.append(m.data), stamps.append(time.monotonic())), 10)
    early = []
    node.create_subscription(String, 'latched', lambda m: early.append(m.data), LATCHED)
    proc = subprocess.Popen([*DHC, 'bag', 'play', str(bag), '--rate', '0.5', '--wait-for-subscribers', '20',
                             '--topics', 'chatter', 'latched'], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ))
    late = []
    try:
        assert harness.spin_until(lambda: len(got) >= 2, 30.0), got
        # This subscriber starts after the latched message went out (with the bag's first
        # message); transient-local durability still delivers it.
        harness.node('late').create_subscription(String, 'latched', lambda m: late.append(m.data), LATCHED)
        assert harness.spin_until(lambda: len(got) == 20 and late, 10.0), (got, late)
        proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, proc.stderr.read()
    assert got == [f'msg {i}' for i in range(20)]
    assert early == ['goal'] and late == ['goal']
    # Gaps of 50 ms at rate 0.5: 100 ms. The first messages are left out of the span: the
    # listener may match the player's writer only after its first sample, which then comes late
    # with the next (reliable delivery keeps the order, not the time). 15 gaps: 1.5 s.
    gaps = np.diff(stamps)
    assert 0.08 < float(np.median(gaps)) < 0.12, gaps
    assert 1.35 < stamps[-1] - stamps[4] < 1.8, stamps[-1] - stamps[4]


def test_record_with_duration_gets_latched_messages_published_before(harness, tmp_path):
    from dhc_ros.bag.record import record

    node = harness.node('latcher')
    pub = node.create_publisher(String, 'goal_text', LATCHED)
    pub.publish(String(data='the goal'))
    t0 = time.monotonic()
    result = record(tmp_path / 'dur', ['goal_text', 'never_published'], 'sqlite3', duration=1.5,
                    log=lambda _text: None)
    assert 1.5 <= time.monotonic() - t0 < 10
    assert result['topics'] == {'/goal_text': 1}
    assert [m.data for m in decoded(tmp_path / 'dur', '/goal_text')] == ['the goal']
    assert summary(tmp_path / 'dur')['storage'] == 'sqlite3'


def test_player_warns_of_best_effort_images_too_big_for_shared_memory(harness, tmp_path, monkeypatch):
    from dhc_ros.bag.synth import write_sim_bag

    colour = write_sim_bag(tmp_path / 'bgr8', 0.2, 30.0)['path']  # 900 KiB frames, best effort
    grey = write_sim_bag(tmp_path / 'mono8', 0.2, 30.0, encoding='mono8')['path']  # 300 KiB

    def warnings(path):
        with BagReader(path) as bag:
            player = Player(bag, context=harness.context)
            try:
                return player.transport_warnings()
            finally:
                player.destroy_node()

    monkeypatch.delenv('FASTRTPS_DEFAULT_PROFILES_FILE', raising=False)
    (why,) = warnings(colour)  # the camera topic; the goal image is reliable, so it arrives
    assert 'messages on /camera/image_raw of 900 KiB' in why and 'fastdds_large_images.xml' in why
    assert warnings(grey) == []
    monkeypatch.setenv('FASTRTPS_DEFAULT_PROFILES_FILE', '/some/profile.xml')
    assert warnings(colour) == []
