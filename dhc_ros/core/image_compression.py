"""Encoding frames as image_transport's `compressed` publisher does (no ROS imports).

A sensor_msgs/CompressedImage on `<image topic>/compressed` carries the encoded bytes and a
`format` string `<encoding>; <codec> compressed <encoding>`, e.g. `bgr8; jpeg compressed bgr8`
or `mono8; png compressed mono8` (compressed_image_transport's compressed_publisher writes it
so; its subscriber splits it at ';'). The default qualities are that publisher's: JPEG quality
95, PNG level 3.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ['CODECS', 'DEFAULT_JPEG_QUALITY', 'DEFAULT_PNG_LEVEL', 'compress', 'compressed_format']

# The codecs encoded here and decoded by msgs/images.compressed_to_gray: one list for both sides.
CODECS = ('jpeg', 'png')
DEFAULT_JPEG_QUALITY = 95
DEFAULT_PNG_LEVEL = 3
_CHANNELS = {'mono8': 1, 'bgr8': 3}


def compressed_format(encoding: str, codec: str) -> str:
    """The CompressedImage format string, e.g. 'mono8; jpeg compressed mono8'."""
    if encoding not in _CHANNELS:
        raise ValueError(f'cannot compress encoding {encoding!r} (supported: {", ".join(_CHANNELS)})')
    if codec not in CODECS:
        raise ValueError(f'unknown codec {codec!r} (supported: {", ".join(CODECS)})')
    return f'{encoding}; {codec} compressed {encoding}'


def compress(image: np.ndarray, encoding: str, codec: str = 'jpeg',
             jpeg_quality: int = DEFAULT_JPEG_QUALITY, png_level: int = DEFAULT_PNG_LEVEL
             ) -> tuple[str, bytes]:
    """Encode a uint8 mono8 (H, W) or bgr8 (H, W, 3) image: (format string, encoded bytes)."""
    fmt = compressed_format(encoding, codec)
    img = np.asarray(image)
    shape = (img.ndim == 2) if _CHANNELS[encoding] == 1 else (img.ndim == 3 and img.shape[2] == 3)
    if img.dtype != np.uint8 or not shape:
        want = '(H, W)' if encoding == 'mono8' else '(H, W, 3)'
        raise ValueError(f'a {encoding} image must be uint8 of {want}, got {img.dtype} {img.shape}')
    if codec == 'jpeg':
        if not 1 <= int(jpeg_quality) <= 100:
            raise ValueError(f'jpeg_quality must be 1..100, got {jpeg_quality}')
        ok, buf = cv2.imencode('.jpg', img, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    else:
        if not 0 <= int(png_level) <= 9:
            raise ValueError(f'png_level must be 0..9, got {png_level}')
        ok, buf = cv2.imencode('.png', img, [cv2.IMWRITE_PNG_COMPRESSION, int(png_level)])
    if not ok:
        raise ValueError(f'OpenCV could not encode the {img.shape} image as {codec}')
    return fmt, buf.tobytes()
