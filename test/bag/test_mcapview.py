"""bag.mcapview: an MCAP bag's messages as views of the mapped file, the same as rosbags reads them."""

import struct
from pathlib import Path

import numpy as np
import pytest
from bag_helpers import string_bag

from dhc_ros.bag.mcapview import McapView, McapViewError
from dhc_ros.bag.storage import BagError, BagReader
from dhc_ros.bag.synth import write_sim_bag


def _mcap(bag: Path) -> Path:
    return next(bag.glob('*.mcap'))


def _rosbags_messages(bag: Path):
    from rosbags.rosbag2 import Reader

    with Reader(bag) as r:
        return [(c.topic, int(t), bytes(d)) for c, t, d in r.messages()]


@pytest.fixture(scope='module')
def cam_bag(tmp_path_factory):
    return Path(write_sim_bag(tmp_path_factory.mktemp('mv') / 'cam', 0.3, storage='mcap')['path'])


def test_same_messages_and_order_as_rosbags(cam_bag, tmp_path):
    for bag in (cam_bag, string_bag(tmp_path / 'strings', n=9)):
        view = McapView(_mcap(bag))
        try:
            assert view.supported
            got = [(topic, t, bytes(d)) for topic, t, d in view.messages()]
        finally:
            view.close()
        assert got == _rosbags_messages(bag)


def test_topic_and_time_filters(tmp_path):
    bag = string_bag(tmp_path / 's', n=10, period_ns=10)
    view = McapView(_mcap(bag))
    t0 = 1_700_000_000 * 10**9
    assert [t - t0 for _topic, t, _d in view.messages({'/chatter'}, t0 + 30, t0 + 60)] == [30, 40, 50]
    assert [topic for topic, _t, _d in view.messages({'/latched'})] == ['/latched']
    view.close()


def test_bag_reader_views_equal_its_bytes(cam_bag):
    with BagReader(cam_bag) as b:
        as_bytes = list(b.messages())
    with BagReader(cam_bag) as b:
        as_views = [(topic, ty, t, bytes(d)) for topic, ty, t, d in b.messages(views=True)]
        kinds = {type(d) for _topic, _ty, _t, d in b.messages(views=True)}
    assert as_views == as_bytes and kinds == {memoryview}
    assert {type(d) for *_x, d in as_bytes} == {bytes}


def test_a_view_held_past_close_stays_readable(cam_bag):
    with BagReader(cam_bag) as b:
        _topic, _ty, _t, data = next(iter(b.messages(['/camera/image_raw'], views=True)))
        pixels = np.frombuffer(data, dtype=np.uint8)
    assert pixels.size == len(data) and int(pixels[1]) == 1  # CDR little-endian header 00 01


def _first_chunk_crc_offset(path: Path) -> int:
    buf = path.read_bytes()
    pos = 8
    while buf[pos] != 0x06:
        pos += 9 + struct.unpack_from('<Q', buf, pos + 1)[0]
    return pos + 9 + 24


def test_chunk_crc_is_checked(tmp_path):
    import zlib

    bag = string_bag(tmp_path / 's', n=5)
    path = _mcap(bag)
    off = _first_chunk_crc_offset(path)
    with open(path, 'r+b') as f:
        f.seek(off - 24 + 16)
        (size,) = struct.unpack('<Q', f.read(8))
        f.seek(off + 4)
        (clen,) = struct.unpack('<I', f.read(4))
        f.seek(off + 4 + 4 + clen + 8)
        crc = zlib.crc32(f.read(size))
        f.seek(off)
        f.write(struct.pack('<I', crc))
    view = McapView(path)
    assert len(list(view.messages())) == 6  # the right CRC passes
    view.close()
    with open(path, 'r+b') as f:
        f.seek(off)
        f.write(struct.pack('<I', crc ^ 1))
    view = McapView(path)
    with pytest.raises(McapViewError, match='fails its CRC'):
        list(view.messages())
    view.close()
    with pytest.raises(BagError, match='fails its CRC'):
        with BagReader(bag) as b:
            list(b.messages())


def test_broken_framing_is_an_error_naming_the_file(tmp_path):
    bag = string_bag(tmp_path / 's', n=5)
    path = _mcap(bag)
    data = bytearray(path.read_bytes())
    struct.pack_into('<Q', data, 9, 2**40)  # the header record's length runs past the end
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(data)
    with pytest.raises(McapViewError, match='runs past its end') as err:
        McapView(bad)
    assert str(bad) in str(err.value)
    (tmp_path / 'nomagic.mcap').write_bytes(b'x' * 64)
    with pytest.raises(McapViewError, match='no MCAP magic'):
        McapView(tmp_path / 'nomagic.mcap')


def test_compressed_chunks_are_read_by_rosbags(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    from dhc_ros.bag.storage import typestore

    ts = typestore()
    payloads = [bytes(ts.serialize_cdr(ts.types['std_msgs/msg/String'](data=f'zstd {i}' * 20),
                                       'std_msgs/msg/String')) for i in range(4)]
    w = Writer(tmp_path / 'z', version=9, storage_plugin=StoragePlugin.MCAP)
    w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    w.open()
    conn = w.add_connection('/s', 'std_msgs/msg/String', typestore=ts)
    for i, p in enumerate(payloads):
        w.write(conn, 10 + i, p)
    w.close()
    view = McapView(_mcap(tmp_path / 'z'))
    assert not view.supported
    view.close()
    with BagReader(tmp_path / 'z') as b:
        assert [bytes(d) for *_x, d in b.messages(views=True)] == payloads


def test_a_cut_off_message_record_is_an_error(tmp_path):
    bag = string_bag(tmp_path / 's', n=3)
    path = _mcap(bag)
    data = bytearray(path.read_bytes())
    chunk_records = _first_chunk_crc_offset(path) + 4 + 4 + 8  # crc, empty compression, length
    pos = chunk_records
    while data[pos] != 0x05:  # the first message record of the chunk
        pos += 9 + struct.unpack_from('<Q', data, pos + 1)[0]
    old = struct.unpack_from('<Q', data, pos + 1)[0]
    struct.pack_into('<Q', data, pos + 1, 5)  # shorter than a message header (22 bytes)
    bad = tmp_path / 'cut.mcap'
    bad.write_bytes(data)
    with pytest.raises(McapViewError, match='message record .* is cut off') as err:
        McapView(bad)
    assert old > 22 and str(bad) in str(err.value)
