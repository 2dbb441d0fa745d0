"""Bags written by dhc_ros: rosbag2 format (metadata v9), MCAP and sqlite3 readers, bad input."""

import json
import shutil
import sqlite3
from pathlib import Path

import pytest
import yaml
from bag_helpers import decoded, dhc, payloads, run_dhc, string_bag
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CameraInfo

from dhc_ros.bag.info import format_info, summary
from dhc_ros.bag.storage import BagError, BagReader, BagWriter, atomic_output_dir, ensure_type, typestore
from dhc_ros.bag.synth import write_sim_bag
from dhc_ros.msgs.images import image_to_msg


@pytest.fixture(scope='module')
def sim_bags(tmp_path_factory):
    """A short camera bag in each storage (0.5 s at 30 Hz, like sim_node's topics)."""
    d = tmp_path_factory.mktemp('bags')
    return {s: Path(write_sim_bag(d / f'cam_{s}', 0.5, storage=s, encoding='mono8')['path'])
            for s in ('mcap', 'sqlite3')}


def test_round_trip_bytes_and_metadata(tmp_path):
    for storage in ('mcap', 'sqlite3'):
        bag = string_bag(tmp_path / storage, storage, n=7)
        assert payloads(bag, '/chatter') == [
            serialize_message(__import__('std_msgs.msg', fromlist=['String']).String(data=f'msg {i}'))
            for i in range(7)]
        meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        assert meta['version'] == 9
        assert meta['storage_identifier'] == storage
        assert meta['message_count'] == 8
        topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
        latched = topics['/latched']['topic_metadata']
        # Version 9 (Jazzy): a YAML list with named policies, not a string of enum numbers.
        assert latched['offered_qos_profiles'][0]['durability'] == 'transient_local'
        assert latched['offered_qos_profiles'][0]['reliability'] == 'reliable'
        assert latched['type_description_hash'] == typestore().hash_rihs01('std_msgs/msg/String')
        assert topics['/chatter']['message_count'] == 7
        with BagReader(bag) as b:
            assert b.topics['/latched'].qos[0].durability.name == 'TRANSIENT_LOCAL'
            assert b.duration_s == pytest.approx(7 * 0.05)


def test_mcap_library_reads_and_decodes(sim_bags):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = sim_bags['mcap']
    files = list(path.glob('*.mcap'))
    assert len(files) == 1
    with open(files[0], 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        s = reader.get_summary()
        schemas = {sc.name: sc for sc in s.schemas.values()}
        assert set(schemas) == {'sensor_msgs/msg/Image', 'sensor_msgs/msg/CameraInfo'}
        assert {sc.encoding for sc in schemas.values()} == {'ros2msg'}
        for ch in s.channels.values():
            assert ch.message_encoding == 'cdr'
            qos = yaml.safe_load(ch.metadata['offered_qos_profiles'])
            assert qos[0]['reliability'] in ('reliable', 'best_effort')
        counts = {}
        for _schema, channel, _message, msg in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == '/camera/camera_info':
                assert (msg.width, msg.height) == (640, 480)
                assert msg.k[0] == pytest.approx(517.3)
            else:
                assert msg.encoding == 'mono8' and len(msg.data) == msg.height * msg.step
        assert counts == {'/camera/goal_image': 1, '/camera/image_raw': 15, '/camera/camera_info': 15}
        assert s.statistics.message_count == 31
        meta = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
        assert yaml.safe_load(meta[0].metadata['serialized_metadata'])['version'] == 9


def test_sqlite3_has_the_rosbag2_schema(sim_bags):
    db = next(sim_bags['sqlite3'].glob('*.db3'))
    con = sqlite3.connect(db)
    try:
        def columns(table):
            return [(r[1], r[2]) for r in con.execute(f'PRAGMA table_info({table})')]

        assert columns('messages') == [('id', 'INTEGER'), ('topic_id', 'INTEGER'), ('timestamp', 'INTEGER'),
                                       ('data', 'BLOB')]
        assert columns('topics') == [('id', 'INTEGER'), ('name', 'TEXT'), ('type', 'TEXT'),
                                     ('serialization_format', 'TEXT'), ('offered_qos_profiles', 'TEXT'),
                                     ('type_description_hash', 'TEXT')]
        assert columns('schema') == [('schema_version', 'INTEGER'), ('ros_distro', 'TEXT')]
        assert columns('metadata') == [('id', 'INTEGER'), ('metadata_version', 'INTEGER'),
                                       ('metadata', 'TEXT')]
        assert columns('message_definitions') == [('id', 'INTEGER'), ('topic_type', 'TEXT'),
                                                  ('encoding', 'TEXT'),
                                                  ('encoded_message_definition', 'TEXT'),
                                                  ('type_description_hash', 'TEXT')]
        assert con.execute('SELECT schema_version FROM schema').fetchone()[0] == 4
        assert con.execute('SELECT metadata_version FROM metadata').fetchone()[0] == 9
        n = dict(con.execute('SELECT t.name, COUNT(*) FROM messages m JOIN topics t ON m.topic_id = t.id '
                             'GROUP BY t.name'))
        assert n == {'/camera/goal_image': 1, '/camera/image_raw': 15, '/camera/camera_info': 15}
        qos = con.execute("SELECT offered_qos_profiles FROM topics WHERE name = '/camera/goal_image'")
        assert yaml.safe_load(qos.fetchone()[0])[0]['durability'] == 'transient_local'
        # The stored bytes are the CDR the ROS 2 type support produces.
        raw = con.execute("SELECT data FROM messages m JOIN topics t ON m.topic_id = t.id "
                          "WHERE t.name = '/camera/camera_info' ORDER BY timestamp LIMIT 1").fetchone()[0]
    finally:
        con.close()
    from rclpy.serialization import deserialize_message
    assert deserialize_message(raw, CameraInfo).width == 640


def test_info(sim_bags, capsys):
    s = summary(sim_bags['mcap'])
    assert s['storage'] == 'mcap' and s['message_count'] == 31
    assert {t['name']: t['count'] for t in s['topics']} == {
        '/camera/camera_info': 15, '/camera/goal_image': 1, '/camera/image_raw': 15}
    goal = next(t for t in s['topics'] if t['name'] == '/camera/goal_image')
    assert goal['qos'] == 'reliable transient_local' and goal['type'] == 'sensor_msgs/msg/Image'
    text = format_info(s)
    assert 'sensor_msgs/msg/CameraInfo' in text and 'Duration:' in text
    r = run_dhc('bag', 'info', sim_bags['sqlite3'], '--json')
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)['message_count'] == 31


def test_writer_never_shows_a_partial_bag(tmp_path):
    out = tmp_path / 'bag'
    w = BagWriter(out)
    w.add_topic('/chatter', 'std_msgs/msg/String')
    w.write('/chatter', 1, b'\x00\x01\x00\x00\x02\x00\x00\x00a\x00')
    assert not out.exists()
    hidden = [p for p in tmp_path.iterdir() if p.name.startswith('.bag.')]
    assert len(hidden) == 1
    w.close()
    assert out.is_dir() and not [p for p in tmp_path.iterdir() if p.name.startswith('.bag.')]
    assert summary(out)['message_count'] == 1
    # An exception inside the block leaves nothing at all.
    with pytest.raises(RuntimeError), BagWriter(tmp_path / 'failed') as w2:
        w2.add_topic('/chatter', 'std_msgs/msg/String')
        raise RuntimeError('boom')
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bag']
    with pytest.raises(BagError, match='exists already'):
        BagWriter(out)
    with pytest.raises(BagError, match='parent folder'):
        BagWriter(tmp_path / 'no' / 'such' / 'dir')


def test_atomic_output_dir(tmp_path):
    out = tmp_path / 'out'
    with pytest.raises(ValueError), atomic_output_dir(out) as d:
        (d / 'half.csv').write_text('x')
        raise ValueError('bad input found late')
    assert list(tmp_path.iterdir()) == []
    out.mkdir()  # an empty folder may be the target
    with atomic_output_dir(out) as d:
        (d / 'a.txt').write_text('1')
    assert (out / 'a.txt').read_text() == '1'
    with pytest.raises(BagError, match='exists already'):
        atomic_output_dir(out)


def test_custom_types_come_from_installed_msg_files(tmp_path, monkeypatch):
    share = tmp_path / 'prefix' / 'share' / 'dhc_test_msgs' / 'msg'
    share.mkdir(parents=True)
    (share / 'Sample.msg').write_text('std_msgs/Header header\nPoint[] points\nfloat64 score\n')
    (share / 'Point.msg').write_text('float64 x\nfloat64 y\n')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path / 'prefix'))
    ensure_type('dhc_test_msgs/msg/Sample')
    ts = typestore()
    assert 'dhc_test_msgs/msg/Point' in ts.fielddefs
    msgdef, _ = ts.generate_msgdef('dhc_test_msgs/msg/Sample', ros_version=2)
    assert 'MSG: dhc_test_msgs/Point' in msgdef
    with pytest.raises(BagError, match="unknown message type 'dhc_test_msgs/msg/Missing'"):
        ensure_type('dhc_test_msgs/msg/Missing')
    with pytest.raises(BagError, match='expected the form pkg/msg/Type'):
        ensure_type('not_a_type')


# --- bad input -----------------------------------------------------------------------------

def _corrupt_copies(src, tmp_path):
    """Broken variants of a good bag: (name, path)."""
    out = []
    storage_file = next(f for f in src.iterdir() if f.suffix in ('.mcap', '.db3'))
    size = storage_file.stat().st_size
    for frac in (0.5, 0.98):
        d = tmp_path / f'trunc{int(frac * 100)}_{storage_file.suffix[1:]}'
        shutil.copytree(src, d)
        with open(d / storage_file.name, 'r+b') as f:
            f.truncate(int(size * frac))
        out.append((f'truncated to {frac:.0%}', d))
    # Structural damage (record headers, index); neither MCAP nor sqlite3 bags carry a checksum
    # of the message payloads (rosbag2 writes MCAP without chunk CRCs too), so bytes changed
    # inside an image cannot be detected by any reader.
    second = ('index', size - 400) if storage_file.suffix == '.mcap' else ('schema page', 100)
    for name, offset in (('head', 8), second):
        d = tmp_path / f'garbage_{name.replace(" ", "_")}_{storage_file.suffix[1:]}'
        shutil.copytree(src, d)
        with open(d / storage_file.name, 'r+b') as f:
            f.seek(offset)
            f.write(bytes(range(256)) * 1)
        out.append((f'overwritten at the {name}', d))
    d = tmp_path / f'badmeta_{storage_file.suffix[1:]}'
    shutil.copytree(src, d)
    (d / 'metadata.yaml').write_text('rosbag2_bagfile_information: [not, a, mapping\n')
    out.append(('bad metadata.yaml', d))
    d = tmp_path / f'nofile_{storage_file.suffix[1:]}'
    shutil.copytree(src, d)
    (d / storage_file.name).unlink()
    out.append(('storage file missing', d))
    return out


def _read_all(path):
    with BagReader(path) as b:
        for _ in b.messages():
            pass


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_corrupt_bags_are_errors_naming_the_bag(sim_bags, tmp_path, storage, capsys):
    for what, path in _corrupt_copies(sim_bags[storage], tmp_path):
        with pytest.raises(BagError) as err:
            _read_all(path)
        assert str(path) in str(err.value), what
        out = tmp_path / f'out_{path.name}'
        rc, _out, err_text = dhc(capsys, 'bag', 'process', path, '--out', out, '--no-plots')
        assert rc != 0, what
        assert str(path) in err_text and 'error' in err_text, (what, err_text)
        assert not out.exists(), what
        assert not [p for p in tmp_path.iterdir() if p.name.startswith(f'.out_{path.name}')], what


def test_paths_that_are_not_bags(tmp_path, capsys):
    with pytest.raises(BagError, match='does not exist'):
        BagReader(tmp_path / 'nothing')
    (tmp_path / 'folder').mkdir()
    with pytest.raises(BagError, match='no metadata.yaml'):
        BagReader(tmp_path / 'folder')
    (tmp_path / 'notes.txt').write_text('hello')
    with pytest.raises(BagError, match='expected a bag folder'):
        BagReader(tmp_path / 'notes.txt')
    (tmp_path / 'fake.mcap').write_bytes(b'not an mcap file at all')
    with pytest.raises(BagError, match='cannot read the bag'):
        BagReader(tmp_path / 'fake.mcap')
    for args in (['info', tmp_path / 'nothing'], ['info', tmp_path / 'folder'],
                 ['play', tmp_path / 'notes.txt'],
                 ['process', tmp_path / 'folder', '--out', tmp_path / 'out']):
        rc, _out, err = dhc(capsys, 'bag', *args)
        assert rc == 2, (args, err)
        assert str(args[1]) in err, err
    assert not (tmp_path / 'out').exists()


def test_process_needs_images(tmp_path, capsys):
    bag = string_bag(tmp_path / 'strings')
    rc, _out, err = dhc(capsys, 'bag', 'process', bag, '--out', tmp_path / 'out')
    assert rc == 2
    assert 'has no image topic (sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage)' in err
    assert not (tmp_path / 'out').exists()


def test_unknown_types_in_a_bag(tmp_path, capsys):
    """A bag with a type this machine does not have: info works, play names the type."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    path = tmp_path / 'custom'
    msgdef = 'float64 x\n'
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection('/thing', 'nowhere_msgs/msg/Thing', msgdef=msgdef,
                             rihs01='RIHS01_' + '1' * 64)
        w.write(c, 5, b'\x00\x01\x00\x00' + b'\x00' * 8)
    assert summary(path)['topics'][0]['type'] == 'nowhere_msgs/msg/Thing'
    rc, _out, err = dhc(capsys, 'bag', 'play', path)
    assert rc == 2
    assert "unknown message type 'nowhere_msgs/msg/Thing'" in err
    # An image topic of an unknown type cannot be processed either.
    rc, _out, err = dhc(capsys, 'bag', 'process', path, '--out', tmp_path / 'out', '--image-topic', '/thing')
    assert rc == 2 and 'not sensor_msgs/msg/Image' in err


def test_image_messages_as_the_node_builds_them(tmp_path):
    """Bytes written through BagWriter come back identical (no conversion anywhere)."""
    import numpy as np

    img = (np.arange(48 * 64) % 251).astype(np.uint8).reshape(48, 64)
    data = serialize_message(image_to_msg(img, 'mono8', frame_id='cam'))
    with BagWriter(tmp_path / 'one', 'sqlite3') as w:
        w.add_topic('/camera/image_raw', 'sensor_msgs/msg/Image')
        w.write('/camera/image_raw', 42, data)
    assert payloads(tmp_path / 'one', '/camera/image_raw') == [data]
    msg = decoded(tmp_path / 'one', '/camera/image_raw')[0]
    assert msg.header.frame_id == 'cam' and bytes(msg.data) == img.tobytes()
