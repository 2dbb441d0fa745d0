"""sensor_msgs/Image <-> array: every supported encoding, padded rows, and each malformed kind.

The encodings camera drivers emit (yuv422, mono16, Bayer) and CompressedImage are in
test_driver_images.py."""

import array

import cv2
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image

from dhc_ros.msgs.images import IMAGE_ENCODINGS, ImageError, image_to_msg, msg_to_gray

RNG = np.random.default_rng(7)
BGR = RNG.integers(0, 256, (37, 53, 3), dtype=np.uint8)  # odd sizes catch row/step mix-ups
GRAY = cv2.cvtColor(BGR, cv2.COLOR_BGR2GRAY)


def as_encoding(enc: str) -> np.ndarray:
    """BGR in the channel order of enc (alpha = a ramp, which must not leak into the grey)."""
    alpha = np.broadcast_to(np.arange(53, dtype=np.uint8)[None, :, None] * 4, (37, 53, 1))
    return {
        'mono8': GRAY,
        'bgr8': BGR,
        'rgb8': BGR[..., ::-1],
        'bgra8': np.concatenate([BGR, alpha], axis=2),
        'rgba8': np.concatenate([BGR[..., ::-1], alpha], axis=2),
    }[enc]


def raw_msg(img: np.ndarray, enc: str, pad: int = 0) -> Image:
    """An Image with `pad` junk bytes after every row (step > width * channels)."""
    h = img.shape[0]
    rows = img.reshape(h, -1)
    junk = np.full((h, pad), 255, np.uint8)
    msg = Image(height=h, width=img.shape[1], encoding=enc, step=rows.shape[1] + pad)
    msg.data = np.hstack([rows, junk]).tobytes()
    return msg


@pytest.mark.parametrize('enc', IMAGE_ENCODINGS)
@pytest.mark.parametrize('pad', [0, 3, 64])
def test_every_encoding_gives_the_same_grey_with_any_step(enc, pad):
    got = msg_to_gray(raw_msg(as_encoding(enc), enc, pad))
    assert got.dtype == np.uint8 and got.shape == (37, 53) and got.flags['C_CONTIGUOUS']
    # Colour conversions may round differently by one level, never more.
    assert np.max(np.abs(got.astype(int) - GRAY.astype(int))) <= 1


def test_encodings_cover_the_issue_list():
    assert {'mono8', 'bgr8', 'rgb8', 'bgra8', 'rgba8'} <= set(IMAGE_ENCODINGS)


@pytest.mark.parametrize('enc', IMAGE_ENCODINGS)
def test_round_trip_through_image_to_msg_and_serialization(enc):
    msg = image_to_msg(as_encoding(enc), enc, frame_id='cam')
    assert msg.step == 53 * {'mono8': 1, 'bgr8': 3, 'rgb8': 3, 'bgra8': 4, 'rgba8': 4}[enc]
    # What a subscriber gets: data as array.array after (de)serialization.
    back = deserialize_message(serialize_message(msg), Image)
    assert isinstance(back.data, array.array)
    assert np.max(np.abs(msg_to_gray(back).astype(int) - GRAY.astype(int))) <= 1
    assert back.header.frame_id == 'cam'


def test_image_to_msg_of_a_non_contiguous_view_keeps_the_pixels():
    frame = np.dstack([GRAY, GRAY // 2, GRAY // 3])
    view = frame[::-1, ::2]  # flipped and subsampled: strides that are not a plain row order
    msg = image_to_msg(view, 'bgr8')
    assert (msg.height, msg.width, msg.step) == (view.shape[0], view.shape[1], 3 * view.shape[1])
    assert bytes(msg.data) == np.ascontiguousarray(view).tobytes()
    frame[:] = 0  # the message owns its pixels
    assert bytes(msg.data) != np.ascontiguousarray(view).tobytes()


def test_data_as_bytes_list_or_array_is_read_alike():
    msg = raw_msg(GRAY, 'mono8', 2)
    ref = msg_to_gray(msg)
    for data in (bytes(msg.data), list(bytes(msg.data)), array.array('B', bytes(msg.data))):
        msg.data = data
        assert np.array_equal(msg_to_gray(msg), ref)


@pytest.mark.parametrize('enc', IMAGE_ENCODINGS)
def test_result_owns_its_memory(enc):
    msg = image_to_msg(as_encoding(enc), enc)
    msg.data = array.array('B', bytes(msg.data))
    got = msg_to_gray(msg)
    before = got.copy()
    msg.data[:] = array.array('B', bytes(len(msg.data)))  # the publisher reuses its buffer
    assert np.array_equal(got, before)


@pytest.mark.parametrize('mutate, kind, words', [
    (dict(encoding='16UC1'), 'encoding', 'unsupported encoding'),
    (dict(encoding='yuv420'), 'encoding', "unsupported encoding 'yuv420'"),
    (dict(encoding='bayer_rggb16'), 'encoding', "unsupported encoding 'bayer_rggb16'"),
    (dict(encoding=''), 'encoding', 'unsupported encoding'),
    (dict(height=0), 'zero_size', 'zero size'),
    (dict(width=0), 'zero_size', 'zero size'),
    (dict(step=53 * 3 - 1), 'step', 'shorter than a row'),
    (dict(step=53 * 3 + 1), 'data_length', 'data length'),
    (dict(height=38), 'data_length', 'data length'),
    (dict(height=36), 'data_length', 'data length'),
])
def test_each_malformed_kind_raises_image_error_naming_it(mutate, kind, words):
    msg = raw_msg(BGR, 'bgr8')
    for field, value in mutate.items():
        setattr(msg, field, value)
    with pytest.raises(ImageError, match=words) as info:
        msg_to_gray(msg)
    assert info.value.kind == kind and kind in ImageError.KINDS
    assert isinstance(info.value, ValueError)


def test_truncated_data_is_a_data_length_error():
    msg = raw_msg(BGR, 'bgr8')
    msg.data = bytes(msg.data)[:-7]
    with pytest.raises(ImageError) as info:
        msg_to_gray(msg)
    assert info.value.kind == 'data_length'


def test_image_to_msg_refuses_arrays_that_do_not_fit():
    with pytest.raises(ValueError, match='uint8'):
        image_to_msg(BGR.astype(np.float32), 'bgr8')
    with pytest.raises(ValueError, match='does not fit'):
        image_to_msg(GRAY, 'bgr8')
    with pytest.raises(ValueError, match='unsupported'):
        image_to_msg(BGR, 'bgr16')
