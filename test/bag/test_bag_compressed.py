"""Bags of compressed camera images (sensor_msgs/CompressedImage): info, process and play."""

import json

import numpy as np
import pytest
import yaml
from bag_helpers import Harness, dhc, payloads
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CompressedImage

from dhc_ros.bag.info import summary
from dhc_ros.bag.offline import ProcessOptions, process_bag
from dhc_ros.bag.play import Player
from dhc_ros.bag.storage import BagError, BagReader, BagWriter
from dhc_ros.bag.synth import write_sim_bag
from dhc_ros.msgs.images import compressed_to_gray

COMPRESSED = '/camera/image_raw/compressed'


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """The same 1 s of the simulator's camera, raw (bgr8) and as JPEG (quality 90)."""
    d = tmp_path_factory.mktemp('bags')
    return (write_sim_bag(d / 'raw', 1.0)['path'],
            write_sim_bag(d / 'jpeg', 1.0, compressed=True, jpeg_quality=90)['path'])


def test_info_lists_the_compressed_topic(bags, capsys):
    s = summary(bags[1])
    topics = {t['name']: t for t in s['topics']}
    assert topics[COMPRESSED]['type'] == 'sensor_msgs/msg/CompressedImage'
    assert topics[COMPRESSED]['count'] == 30
    assert topics['/camera/goal_image']['type'] == 'sensor_msgs/msg/Image'
    rc, out, _ = dhc(capsys, 'bag', 'info', bags[1])
    assert rc == 0 and COMPRESSED in out and 'sensor_msgs/msg/CompressedImage' in out
    # Far smaller than the raw images.
    assert s['size_bytes'] < summary(bags[0])['size_bytes'] / 3


def test_process_tracks_the_compressed_images_like_the_raw_ones(bags, tmp_path):
    raw = process_bag(bags[0], tmp_path / 'raw', ProcessOptions(plots=False))
    jpeg = process_bag(bags[1], tmp_path / 'jpeg', ProcessOptions(plots=False))
    assert jpeg['image_topic'] == COMPRESSED  # the only camera topic: picked by itself
    assert jpeg['frames'] == 30 and jpeg['tracked'] == raw['tracked'] == 30
    assert sum(jpeg['dropped'].values()) == 0

    def h_of(out):
        import csv
        with open(out / 'results.csv') as f:
            return np.array([[float(r[f'h{i}{j}']) for i in range(3) for j in range(3)]
                             for r in csv.DictReader(f) if r['event'] == 'frame' and r['h00']])

    # JPEG at quality 90 moves the homography by little.
    assert np.max(np.linalg.norm(h_of(tmp_path / 'raw') - h_of(tmp_path / 'jpeg'), axis=1)) < 0.01


def test_image_transport_compressed_picks_the_compressed_stream_of_the_topic(bags, tmp_path):
    params = tmp_path / 'p.yaml'
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'image_transport': 'compressed'}}}))
    # A bag holding both streams: image_transport compressed picks image_topic + /compressed.
    both = tmp_path / 'both'
    with BagReader(bags[0]) as a, BagReader(bags[1]) as b, BagWriter(both, 'mcap') as w:
        for bag in (a, b):
            for t in bag.topics.values():
                if t.name not in w.topics:
                    w.add_topic(t.name, t.msgtype, t.qos)
        msgs = sorted([m for bag in (a, b) for m in bag.messages(list(bag.topics))], key=lambda m: m[2])
        seen_goal = False
        for topic, _ty, t, data in msgs:
            if topic == '/camera/goal_image':
                if seen_goal:
                    continue
                seen_goal = True
            w.write(topic, t, bytes(data))
    s = process_bag(both, tmp_path / 'out', ProcessOptions(params_files=(str(params),), plots=False))
    assert s['image_topic'] == COMPRESSED and s['tracked'] == 30
    s = process_bag(both, tmp_path / 'out_raw', ProcessOptions(plots=False))
    assert s['image_topic'] == '/camera/image_raw'


def test_undecodable_compressed_frames_are_dropped_and_counted(bags, tmp_path):
    from rclpy.serialization import deserialize_message, serialize_message

    bad = tmp_path / 'bad'
    with BagReader(bags[1]) as src, BagWriter(bad, 'mcap') as w:
        for t in src.topics.values():
            w.add_topic(t.name, t.msgtype, t.qos)
        k = 0
        for topic, _ty, t, data in src.messages(list(src.topics)):
            if topic == COMPRESSED:
                k += 1
                if k in (5, 6):
                    msg = deserialize_message(bytes(data), CompressedImage)
                    msg.data = bytes(msg.data)[:len(msg.data) // 2] if k == 5 else b'not an image'
                    data = serialize_message(msg)
            w.write(topic, t, bytes(data))
    s = process_bag(bad, tmp_path / 'out', ProcessOptions(plots=False))
    assert s['dropped']['decode'] == 2 and s['frames'] == 28
    summary_file = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    assert summary_file['dropped']['decode'] == 2


def test_a_topic_of_another_type_is_refused(bags, tmp_path):
    with pytest.raises(BagError, match='CompressedImage'):
        process_bag(bags[1], tmp_path / 'x', ProcessOptions(image_topic='/camera/camera_info', plots=False))


def test_play_republishes_compressed_images_with_their_type(bags):
    h = Harness()
    try:
        got = []
        # Best effort as recorded; deep enough to hold the whole bag while play_once publishes.
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)
        h.node('listener').create_subscription(CompressedImage, COMPRESSED, got.append, qos)
        with BagReader(bags[1]) as bag:
            player = h.add(Player(bag, [COMPRESSED], context=h.context), spin=False)
            pub = player.publishers_by_topic[COMPRESSED]
            assert player.qos[COMPRESSED].reliability == ReliabilityPolicy.BEST_EFFORT
            assert h.spin_until(lambda: pub.get_subscription_count() > 0, 5.0)
            h.spin_for(0.2)
            player.play_once(rate=5.0)
        assert h.spin_until(lambda: len(got) >= 25, 5.0), len(got)
        assert got[0].format == 'bgr8; jpeg compressed bgr8'
        assert bytes(got[0].data) == bytes(deserialize(payloads(bags[1], COMPRESSED)[0]).data)
        assert compressed_to_gray(got[0]).shape == (480, 640)
    finally:
        h.close()


def deserialize(data):
    from rclpy.serialization import deserialize_message

    return deserialize_message(bytes(data), CompressedImage)
