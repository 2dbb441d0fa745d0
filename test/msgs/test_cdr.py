"""msgs.cdr: sensor_msgs/Image read in place from its CDR bytes, as rclpy and rosbags write them."""

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from dhc_ros.bag.storage import typestore
from dhc_ros.msgs.cdr import image_from_cdr
from dhc_ros.msgs.images import image_to_msg, msg_to_gray


def _fields(m):
    return (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id, m.height, m.width,
            m.encoding, m.is_bigendian, m.step, bytes(m.data))


@pytest.mark.parametrize('frame_id', ['', 'c', 'cam', 'camera_optical', 'kamera_ß'])
@pytest.mark.parametrize('encoding', ['mono8', 'bgr8', 'rgba8'])
def test_fields_equal_the_deserializers(frame_id, encoding):
    """Every field, for string lengths that put the following fields at each alignment."""
    rng = np.random.default_rng(len(frame_id))
    channels = {'mono8': 1, 'bgr8': 3, 'rgba8': 4}[encoding]
    img = rng.integers(0, 256, (5, 7, channels), dtype=np.uint8).squeeze()
    msg = image_to_msg(img, encoding, frame_id=frame_id)
    msg.header.stamp.sec, msg.header.stamp.nanosec = -3, 999_999_999
    data = serialize_message(msg)
    view = image_from_cdr(data)
    ref = typestore().deserialize_cdr(data, 'sensor_msgs/msg/Image')
    assert _fields(view) == _fields(ref)
    assert np.array_equal(msg_to_gray(view), msg_to_gray(msg))


def test_big_endian_cdr():
    ts = typestore()
    ref = ts.deserialize_cdr(serialize_message(image_to_msg(np.eye(4, dtype=np.uint8) * 9, 'mono8',
                                                            frame_id='be')), 'sensor_msgs/msg/Image')
    data = ts.serialize_cdr(ref, 'sensor_msgs/msg/Image', little_endian=False)
    assert data[1] == 0
    assert _fields(image_from_cdr(data)) == _fields(ref)


def test_pixels_are_a_view_not_a_copy():
    data = bytearray(serialize_message(image_to_msg(np.zeros((2, 3), np.uint8), 'mono8')))
    view = image_from_cdr(data)
    data[-1] = 77
    assert view.data[-1] == 77


def test_every_truncation_is_an_error_naming_a_field():
    data = serialize_message(image_to_msg(np.zeros((2, 3), np.uint8), 'mono8', frame_id='cam'))
    for n in range(len(data)):
        with pytest.raises(ValueError) as err:
            image_from_cdr(data[:n])
        text = str(err.value)
        assert any(w in text for w in ('header', 'height', 'width', 'encoding', 'is_bigendian',
                                       'step', 'data', 'encapsulation')), (n, text)


def test_malformed_strings():
    good = bytearray(serialize_message(image_to_msg(np.zeros((2, 3), np.uint8), 'mono8', frame_id='cam')))
    no_nul = bytearray(good)
    no_nul[4 + 8 + 4 + 3] = ord('x')  # the NUL of frame_id 'cam'
    with pytest.raises(ValueError, match='header.frame_id is not NUL-terminated'):
        image_from_cdr(no_nul)
    bad_header = bytearray(good)
    bad_header[0] = 7
    with pytest.raises(ValueError, match='encapsulation'):
        image_from_cdr(bad_header)
