"""Compressed frames as image_transport writes them: format string and decodable bytes."""

import cv2
import numpy as np
import pytest

from dhc_ros.core.image_compression import compress, compressed_format
from dhc_ros.core.render import load_texture

IMG = cv2.resize(load_texture('motorcycle_left'), (320, 240))


@pytest.mark.parametrize('encoding', ['mono8', 'bgr8'])
def test_jpeg_format_string_and_bytes(encoding):
    img = cv2.cvtColor(IMG, cv2.COLOR_BGR2GRAY) if encoding == 'mono8' else IMG
    fmt, data = compress(img, encoding, 'jpeg', 90)
    assert fmt == f'{encoding}; jpeg compressed {encoding}'
    assert data[:2] == b'\xff\xd8'  # JPEG SOI marker
    back = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert back.shape == img.shape
    # Lossy, but the same picture: PSNR above 30 dB (a shifted image scores far below).
    assert cv2.PSNR(back, img) > 30.0
    assert cv2.PSNR(np.roll(back, 3, axis=1), img) < 25.0
    # Lower quality: fewer bytes, more error.
    _, small = compress(img, encoding, 'jpeg', 20)
    assert len(small) < 0.6 * len(data)


@pytest.mark.parametrize('encoding', ['mono8', 'bgr8'])
def test_png_is_lossless(encoding):
    img = cv2.cvtColor(IMG, cv2.COLOR_BGR2GRAY) if encoding == 'mono8' else IMG
    fmt, data = compress(img, encoding, 'png', png_level=1)
    assert fmt == f'{encoding}; png compressed {encoding}'
    assert data[:8] == b'\x89PNG\r\n\x1a\n'
    np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED), img)


def test_bad_inputs_are_refused_by_name():
    with pytest.raises(ValueError, match='rgb16'):
        compressed_format('rgb16', 'jpeg')
    with pytest.raises(ValueError, match='webp'):
        compress(IMG, 'bgr8', 'webp')
    with pytest.raises(ValueError, match='mono8 image'):
        compress(IMG, 'mono8')
    with pytest.raises(ValueError, match='jpeg_quality'):
        compress(IMG, 'bgr8', 'jpeg', 0)
    with pytest.raises(ValueError, match='png_level'):
        compress(IMG, 'bgr8', 'png', png_level=10)
