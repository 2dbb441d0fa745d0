"""cdr: sensor_msgs/Image to and from its CDR bytes, against rclpy's and rosbags' serializers."""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image

from dhc_ros.bag.storage import typestore
from dhc_ros.cdr import image_from_cdr
from dhc_ros.cdr import image_to_cdr as encode_image
from dhc_ros.conversions import image_to_cdr, image_to_msg, msg_to_gray

IMAGE = 'sensor_msgs/msg/Image'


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


@pytest.mark.parametrize('frame_id', ['', 'c', 'cam', 'camera_optical', 'kamera_ß'])
@pytest.mark.parametrize('encoding', ['mono8', 'bgr8', 'rgba8'])
def test_encoder_writes_the_bytes_of_the_serializers(frame_id, encoding):
    """The same bytes as rosbags (zero padding); rclpy reads them back to the same message."""
    rng = np.random.default_rng(len(frame_id))
    channels = {'mono8': 1, 'bgr8': 3, 'rgba8': 4}[encoding]
    img = rng.integers(0, 256, (5, 7, channels), dtype=np.uint8).squeeze()
    msg = image_to_msg(img, encoding, frame_id=frame_id)
    msg.header.stamp.sec, msg.header.stamp.nanosec = -3, 999_999_999
    data = image_to_cdr(img, encoding, msg.header.stamp, frame_id)
    ts = typestore()
    assert data == bytes(ts.serialize_cdr(ts.deserialize_cdr(serialize_message(msg), IMAGE), IMAGE))
    assert _fields(deserialize_message(data, Image)) == _fields(msg)
    assert _fields(image_from_cdr(data)) == _fields(msg)


def test_encoder_takes_a_strided_array_and_copies_it():
    big = np.arange(6 * 10, dtype=np.uint8).reshape(6, 10)
    view = big[1:5, 2:9]  # not contiguous
    expected = view.copy()
    data = image_to_cdr(view, 'mono8')
    big[:] = 0  # the bytes do not alias the array
    assert np.array_equal(msg_to_gray(image_from_cdr(data)), expected)


def test_encoder_refuses_what_no_image_is():
    with pytest.raises(ValueError, match='does not fit encoding'):
        image_to_cdr(np.zeros((4, 4, 3), np.uint8), 'mono8')
    with pytest.raises(ValueError, match='uint8'):
        image_to_cdr(np.zeros((4, 4), np.float32), 'mono8')
    with pytest.raises(ValueError, match='data length 15 does not match height 4 x step 4'):
        encode_image(bytes(15), 4, 4, 'mono8', 4)
    with pytest.raises(ValueError, match='does not fit builtin_interfaces/Time'):
        encode_image(bytes(16), 4, 4, 'mono8', 4, sec=1 << 31)
