"""What camera drivers send: yuv422, mono16 and Bayer images, and sensor_msgs/CompressedImage.

Each encoding is built here from a known BGR image by its definition (byte layout, Bayer
pattern), independently of the decoder, and the grey image compared with OpenCV's BGR -> grey
conversion of the original.
"""

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sensor_msgs.msg import CompressedImage, Image

from dhc_ros.msgs.images import (
    GRAY_ENCODINGS,
    ImageError,
    compressed_to_gray,
    image_msg_to_gray,
    image_msg_to_gray_for_width,
    jpeg_reduction,
    jpeg_size,
    msg_to_gray,
)

RNG = np.random.default_rng(11)
BGR = RNG.integers(0, 256, (37, 54, 3), dtype=np.uint8)  # odd height; yuv422 needs an even width
GRAY = cv2.cvtColor(BGR, cv2.COLOR_BGR2GRAY)


def image(data: bytes, enc: str, h: int, w: int, step: int, big: int = 0) -> Image:
    msg = Image(height=h, width=w, encoding=enc, step=step, is_bigendian=big)
    msg.data = data
    return msg


def padded(rows: np.ndarray, pad: int) -> tuple[bytes, int]:
    """Bytes of (H, row bytes) with `pad` junk bytes after each row, and the step."""
    junk = np.full((rows.shape[0], pad), 0xAB, np.uint8)
    return np.hstack([rows, junk]).tobytes(), rows.shape[1] + pad


# --- yuv422 -------------------------------------------------------------------------------

def yuv422(bgr: np.ndarray, order: str) -> np.ndarray:
    """(H, 2W) bytes: 4:2:2 with chroma averaged over pixel pairs, UYVY or YUYV."""
    yuv = cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV).astype(np.float64)
    y = yuv[..., 0]
    u = (yuv[:, 0::2, 1] + yuv[:, 1::2, 1]) / 2
    v = (yuv[:, 0::2, 2] + yuv[:, 1::2, 2]) / 2
    h, w = y.shape
    out = np.empty((h, w // 2, 4))
    if order == 'uyvy':
        out[..., 0], out[..., 1], out[..., 2], out[..., 3] = u, y[:, 0::2], v, y[:, 1::2]
    else:
        out[..., 0], out[..., 1], out[..., 2], out[..., 3] = y[:, 0::2], u, y[:, 1::2], v
    return np.round(out).astype(np.uint8).reshape(h, 2 * w)


@pytest.mark.parametrize('enc, order', [('yuv422', 'uyvy'), ('uyvy', 'uyvy'),
                                        ('yuv422_yuy2', 'yuyv'), ('yuyv', 'yuyv')])
@pytest.mark.parametrize('pad', [0, 6])
def test_yuv422_grey_is_the_luma_of_the_original(enc, order, pad):
    data, step = padded(yuv422(BGR, order), pad)
    got = msg_to_gray(image(data, enc, 37, 54, step))
    assert got.shape == (37, 54) and got.dtype == np.uint8
    # Y is BT.601 luma, the weights of BGR2GRAY: equal up to rounding.
    assert np.max(np.abs(got.astype(int) - GRAY.astype(int))) <= 1
    # The other byte order reads chroma as luma: far off (the test would catch a swap).
    other = {'uyvy': 'yuyv', 'yuyv': 'uyvy'}[order]
    wrong = msg_to_gray(image(padded(yuv422(BGR, other), pad)[0], enc, 37, 54, step))
    assert np.mean(np.abs(wrong.astype(int) - GRAY.astype(int))) > 10


def test_yuv422_refuses_an_odd_width():
    data = yuv422(BGR, 'uyvy')[:, :106].tobytes()
    with pytest.raises(ImageError, match='even') as info:
        msg_to_gray(image(data, 'yuv422', 37, 53, 106))
    assert info.value.kind == 'layout'


# --- mono16 -------------------------------------------------------------------------------

@pytest.mark.parametrize('big', [0, 1])
@pytest.mark.parametrize('pad', [0, 4])
def test_mono16_keeps_the_upper_byte_in_either_byte_order(big, pad):
    words = RNG.integers(0, 65536, (37, 53), dtype=np.uint16)
    raw = words.astype('>u2' if big else '<u2').view(np.uint8).reshape(37, 106)
    data, step = padded(raw, pad)
    got = msg_to_gray(image(data, 'mono16', 37, 53, step, big))
    np.testing.assert_array_equal(got, (words >> 8).astype(np.uint8))
    # The same bytes with the other byte-order flag give other grey levels.
    assert not np.array_equal(msg_to_gray(image(data, 'mono16', 37, 53, step, 1 - big)), got)


# --- Bayer ---------------------------------------------------------------------------------

def mosaic(bgr: np.ndarray, pattern: str) -> np.ndarray:
    """The Bayer image of `bgr` for a ROS pattern ('rggb': R G on row 0, G B on row 1)."""
    channel = {'b': 0, 'g': 1, 'r': 2}
    out = np.empty(bgr.shape[:2], np.uint8)
    for k, colour in enumerate(pattern):
        dy, dx = divmod(k, 2)
        out[dy::2, dx::2] = bgr[dy::2, dx::2, channel[colour]]
    return out


def patches() -> np.ndarray:
    """A 64x64 BGR image of flat colour patches: pure red, green, blue, and two mixtures."""
    img = np.zeros((64, 96, 3), np.uint8)
    colours = [(0, 0, 255), (0, 255, 0), (255, 0, 0), (40, 200, 120), (220, 30, 90), (128, 128, 128)]
    for k, c in enumerate(colours):
        y, x = divmod(k, 3)
        img[32 * y:32 * y + 32, 32 * x:32 * x + 32] = c
    return img


@pytest.mark.parametrize('pattern', ['rggb', 'bggr', 'gbrg', 'grbg'])
def test_bayer_patterns_give_the_grey_of_the_colour(pattern):
    bgr = patches()
    ref = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(int)
    got = msg_to_gray(image(mosaic(bgr, pattern).tobytes(), f'bayer_{pattern}8', 64, 96, 96)).astype(int)
    assert got.shape == (64, 96)
    # Inside each flat patch (demosaicing blurs 2 px across the patch borders).
    for y in range(2):
        for x in range(3):
            sl = np.s_[32 * y + 3:32 * y + 29, 32 * x + 3:32 * x + 29]
            assert np.max(np.abs(got[sl] - ref[sl])) <= 2, (pattern, y, x, got[sl].mean(), ref[sl].mean())
    # Pure red is 0.299 * 255 = 76 grey levels; read with R and B swapped it would be 29.
    assert abs(got[16, 16] - 76) <= 1


def test_bayer_needs_two_by_two():
    with pytest.raises(ImageError) as info:
        msg_to_gray(image(b'\x00' * 8, 'bayer_rggb8', 1, 8, 8))
    assert info.value.kind == 'layout'


def test_every_supported_encoding_is_listed():
    assert {'yuv422', 'uyvy', 'yuv422_yuy2', 'yuyv', 'mono16', 'bayer_rggb8', 'bayer_bggr8',
            'bayer_gbrg8', 'bayer_grbg8', 'mono8', 'bgr8', 'rgb8'} <= set(GRAY_ENCODINGS)


@pytest.mark.parametrize('enc', ['bayer_rggb16', '16UC1', '32FC1', 'yuv420', 'nv12', 'BGR8', ''])
def test_other_encodings_are_refused_by_name(enc):
    with pytest.raises(ImageError, match=f'unsupported encoding {enc!r}') as info:
        msg_to_gray(image(bytes(37 * 54 * 2), enc, 37, 54, 108))
    assert info.value.kind == 'encoding'


# --- CompressedImage -------------------------------------------------------------------------

def compressed(data: bytes, fmt: str) -> CompressedImage:
    msg = CompressedImage(format=fmt)
    msg.data = data
    return msg


def encode(img: np.ndarray, codec: str, quality: int = 95) -> bytes:
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if codec == 'jpeg' else []
    ok, buf = cv2.imencode('.jpg' if codec == 'jpeg' else '.png', img, params)
    assert ok
    return buf.tobytes()


SMOOTH = cv2.GaussianBlur(cv2.resize(BGR, (160, 120), interpolation=cv2.INTER_CUBIC), (0, 0), 2)
SMOOTH_GRAY = cv2.cvtColor(SMOOTH, cv2.COLOR_BGR2GRAY)


@pytest.mark.parametrize('fmt, array, codec', [
    ('bgr8; jpeg compressed bgr8', 'bgr', 'jpeg'),
    ('rgb8; jpeg compressed bgr8', 'bgr', 'jpeg'),  # compressed_image_transport converted rgb8 to bgr8
    ('rgb8; jpeg compressed rgb8', 'rgb', 'jpeg'),  # an RGB array compressed as it is
    ('bgr8; png compressed bgr8', 'bgr', 'png'),
    ('rgb8; png compressed rgb8', 'rgb', 'png'),
    ('rgb8; png compressed', 'rgb', 'png'),  # no packed encoding: the image's own
    ('mono8; jpeg compressed mono8', 'mono', 'jpeg'),
    ('mono8; png compressed mono8', 'mono', 'png'),
    ('jpeg', 'bgr', 'jpeg'),  # old bags: BGR or mono by the channel count
    ('jpeg', 'mono', 'jpeg'),
    ('png', 'bgr', 'png'),
    ('png', 'mono', 'png'),
    ('bgra8; png compressed bgra8', 'bgra', 'png'),
])
def test_compressed_images_decode_to_the_grey_of_the_original(fmt, array, codec):
    img = {'bgr': SMOOTH, 'rgb': SMOOTH[..., ::-1], 'mono': SMOOTH_GRAY,
           'bgra': cv2.cvtColor(SMOOTH, cv2.COLOR_BGR2BGRA)}[array]
    got = compressed_to_gray(compressed(encode(img, codec), fmt))
    assert got.shape == (120, 160) and got.dtype == np.uint8
    err = np.abs(got.astype(int) - SMOOTH_GRAY.astype(int))
    if codec == 'png':
        assert np.max(err) <= 1  # lossless
    else:
        assert np.mean(err) < 1.5 and np.max(err) <= 12


def test_rgb_order_matters_and_is_honoured():
    # The same RGB-ordered PNG read as BGR would weigh red and blue wrongly.
    data = encode(SMOOTH[..., ::-1], 'png')
    right = compressed_to_gray(compressed(data, 'rgb8; png compressed rgb8'))
    wrong = compressed_to_gray(compressed(data, 'bgr8; png compressed bgr8'))
    assert np.max(np.abs(right.astype(int) - SMOOTH_GRAY.astype(int))) <= 1
    assert np.mean(np.abs(wrong.astype(int) - SMOOTH_GRAY.astype(int))) > 3


def test_sixteen_bit_png_keeps_the_upper_byte():
    words = RNG.integers(0, 65536, (20, 30), dtype=np.uint16)
    got = compressed_to_gray(compressed(encode(words, 'png'), 'mono16; png compressed mono16'))
    np.testing.assert_array_equal(got, (words >> 8).astype(np.uint8))


def test_image_msg_to_gray_tells_the_two_messages_apart():
    raw = Image(height=120, width=160, encoding='mono8', step=160)
    raw.data = SMOOTH_GRAY.tobytes()
    np.testing.assert_array_equal(image_msg_to_gray(raw), SMOOTH_GRAY)
    png = compressed(encode(SMOOTH_GRAY, 'png'), 'mono8; png compressed mono8')
    np.testing.assert_array_equal(image_msg_to_gray(png), SMOOTH_GRAY)


JPEG = encode(SMOOTH, 'jpeg')
PNG = encode(SMOOTH, 'png')


@pytest.mark.parametrize('fmt, data, kind, words', [
    ('16UC1; compressedDepth png', PNG, 'format', 'compressedDepth'),
    ('compressedDepth', PNG, 'format', 'compressedDepth'),
    ('bgr8; webp compressed bgr8', PNG, 'format', 'unsupported compressed format'),
    ('tiff', PNG, 'format', 'unsupported compressed format'),
    ('', JPEG, 'format', 'unsupported compressed format'),
    ('bgr8; jpeg compressed yuv422', JPEG, 'encoding', "unsupported encoding 'yuv422'"),
    ('bgr8; jpeg compressed bgr8', b'', 'decode', 'no data'),
    ('bgr8; jpeg compressed bgr8', PNG, 'decode', 'not a JPEG stream'),
    ('bgr8; png compressed bgr8', JPEG, 'decode', 'not a PNG stream'),
    ('bgr8; jpeg compressed bgr8', JPEG[:len(JPEG) // 2], 'decode', 'end-of-image'),
    ('bgr8; png compressed bgr8', PNG[:len(PNG) // 2], 'decode', 'does not decode'),
    ('bgr8; jpeg compressed bgr8', b'\xff\xd8' + bytes(200) + b'\xff\xd9', 'decode', 'does not decode'),
])
def test_bad_compressed_images_are_refused_naming_the_problem(fmt, data, kind, words):
    with pytest.raises(ImageError, match=words) as info:
        compressed_to_gray(compressed(data, fmt))
    assert info.value.kind == kind and kind in ImageError.KINDS


# --- fuzzing: whatever arrives, the decoder returns a grey image or raises ImageError -----------

FORMATS = st.one_of(
    st.sampled_from(['bgr8; jpeg compressed bgr8', 'rgb8; jpeg compressed rgb8',
                     'mono8; png compressed mono8', 'jpeg', 'png', 'rgb8; png compressed', 'bgr8;',
                     ';', ' ; jpeg compressed', 'jpg']),
    st.text(max_size=40),
)


def check_decoder(data: bytes, fmt: str) -> None:
    for decode in (compressed_to_gray, lambda m: image_msg_to_gray_for_width(m, 8)[0]):
        try:
            got = decode(compressed(data, fmt))
        except ImageError as exc:
            assert exc.kind in ImageError.KINDS
            continue
        assert got.dtype == np.uint8 and got.ndim == 2 and got.size > 0


FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(data=st.binary(max_size=2000), fmt=FORMATS)
def test_fuzz_random_bytes(data, fmt):
    check_decoder(data, fmt)


@FUZZ
@given(cut=st.integers(0, len(JPEG)), which=st.sampled_from(['jpeg', 'png']), fmt=FORMATS)
def test_fuzz_truncated_streams(cut, which, fmt):
    check_decoder((JPEG if which == 'jpeg' else PNG)[:cut], fmt)


@FUZZ
@given(flips=st.lists(st.tuples(st.integers(0, len(PNG) - 1), st.integers(0, 255)), min_size=1, max_size=8),
       which=st.sampled_from(['jpeg', 'png']),
       fmt=st.sampled_from(['bgr8; jpeg compressed bgr8', 'bgr8; png compressed bgr8', 'jpeg', 'png']))
def test_fuzz_corrupted_streams(flips, which, fmt):
    data = bytearray(JPEG if which == 'jpeg' else PNG)
    for pos, value in flips:
        data[pos % len(data)] = value
    check_decoder(bytes(data), fmt)


# --- JPEG decoded no larger than the processing needs --------------------------------------------

@pytest.mark.parametrize('progressive', [0, 1])
def test_jpeg_size_reads_the_frame_header(progressive):
    ok, buf = cv2.imencode('.jpg', BGR, [cv2.IMWRITE_JPEG_PROGRESSIVE, progressive])
    assert ok and jpeg_size(buf.tobytes()) == (54, 37)
    assert jpeg_size(encode(BGR, 'png')) is None and jpeg_size(b'\xff\xd8junk') is None
    header_end = buf.tobytes().index(b'\xff\xc2' if progressive else b'\xff\xc0')
    assert jpeg_size(buf.tobytes()[:header_end]) is None  # cut before the frame header


@pytest.mark.parametrize('native, width, r', [
    ((1280, 720), 640, 2), ((2560, 1440), 640, 4), ((5120, 2880), 640, 8), ((1280, 720), 320, 4),
    ((1282, 720), 640, 2),   # 641 px: still at least 640 wide
    ((1281, 720), 640, 1),   # 2 does not divide 1281: decoded whole
    ((1280, 722), 320, 2),   # 4 does not divide 722
    ((640, 480), 640, 1), ((1280, 720), 0, 1), ((1279, 720), 640, 1)])
def test_jpeg_reduction_keeps_the_processing_width_and_exact_blocks(native, width, r):
    assert jpeg_reduction(native, width) == r


def test_a_wide_jpeg_is_decoded_reduced_like_a_full_decoding_downscaled():
    big = cv2.resize(SMOOTH, (1280, 720), interpolation=cv2.INTER_CUBIC)
    msg = compressed(encode(big, 'jpeg', 90), 'bgr8; jpeg compressed bgr8')
    got, native = image_msg_to_gray_for_width(msg, 640)
    assert native == (1280, 720) and got.shape == (360, 640)
    area = cv2.resize(compressed_to_gray(msg), (640, 360), interpolation=cv2.INTER_AREA).astype(int)
    diff = np.abs(got.astype(int) - area)
    assert diff.mean() < 0.5 and diff.max() <= 3  # libjpeg's scaled IDCT: the same block means
    whole, native = image_msg_to_gray_for_width(msg, 0)
    assert whole.shape == (720, 1280) and native == (1280, 720)
    png = compressed(encode(big, 'png'), 'bgr8; png compressed bgr8')
    assert image_msg_to_gray_for_width(png, 640)[0].shape == (720, 1280)  # PNG: always whole
