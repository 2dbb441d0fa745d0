"""Camera images: sensor_msgs/Image and CompressedImage to grey arrays, and arrays to Image.

Duck-typed like all of msgs/ (no ROS import at load time): rclpy's messages, rosbags' and
msgs/cdr.py's raw views decode alike.
"""

from __future__ import annotations

import numpy as np

from dhc_ros.core.image_compression import CODECS as COMPRESSED_CODECS

__all__ = ['COMPRESSED_CODECS', 'GRAY_ENCODINGS', 'IMAGE_ENCODINGS', 'JPEG_REDUCTIONS', 'ImageError',
           'compressed_to_gray', 'image_msg_to_gray', 'image_msg_to_gray_for_width', 'image_to_msg',
           'jpeg_reduction', 'jpeg_size', 'msg_to_gray']


# --- sensor_msgs/Image ------------------------------------------------------------------
# Encodings written by image_to_msg (and read by msg_to_gray): 8-bit, whole pixels.
# encoding -> (channels, channel order; None for mono).
_ENCODINGS = {
    'mono8': (1, None),
    'bgr8': (3, 'bgr'),
    'rgb8': (3, 'rgb'),
    'bgra8': (4, 'bgra'),
    'rgba8': (4, 'rgba'),
}
IMAGE_ENCODINGS = tuple(_ENCODINGS)

# Encodings camera drivers emit that msg_to_gray also reads: encoding -> (bytes per pixel,
# how the grey image is made). Names as sensor_msgs/image_encodings.hpp spells them.
# - yuv422 is UYVY (U0 Y0 V0 Y1, usb_cam and many USB cameras), yuv422_yuy2 is YUYV
#   (Y0 U0 Y1 V0); uyvy and yuyv are their newer aliases. Grey is the luma channel Y, taken as
#   sent (no range expansion: a limited-range camera's grey spans 16..235).
# - mono16: the upper byte (value >> 8, i.e. value / 256 rounded down), in the byte order of
#   is_bigendian: a fixed scale, so the brightness does not jump from frame to frame. A camera
#   that puts 10 or 12 bits in the low end of the word looks dark (min_contrast says so).
# - bayer_<pattern>8: demosaiced to grey by OpenCV. ROS names the colours of the first two
#   pixels of the first two rows (rggb: R G / G B); OpenCV's historic codes name the second
#   row's second and third pixels (RGGB is its BayerBG): the COLOR_Bayer<RGGB>2GRAY aliases
#   (OpenCV >= 4.5) spell the ROS pattern, and test_image_conversions checks pure colours.
_DRIVER_ENCODINGS = {
    'yuv422': (2, 'uyvy'),
    'uyvy': (2, 'uyvy'),
    'yuv422_yuy2': (2, 'yuyv'),
    'yuyv': (2, 'yuyv'),
    'mono16': (2, 'mono16'),
    'bayer_rggb8': (1, 'bayer_rggb'),
    'bayer_bggr8': (1, 'bayer_bggr'),
    'bayer_gbrg8': (1, 'bayer_gbrg'),
    'bayer_grbg8': (1, 'bayer_grbg'),
}
GRAY_ENCODINGS = IMAGE_ENCODINGS + tuple(_DRIVER_ENCODINGS)


class ImageError(ValueError):
    """An image message that cannot be decoded; `kind` says which check failed.

    Kinds of sensor_msgs/Image: 'encoding' (unsupported), 'zero_size', 'step' (shorter than a
    row), 'data_length' (len(data) != height * step), 'layout' (a size the encoding cannot
    have: an odd width for yuv422, a Bayer mosaic smaller than 2x2). Kinds of
    sensor_msgs/CompressedImage: 'format' (not a JPEG or PNG camera image: compressedDepth,
    an unknown codec), 'decode' (the bytes do not decode). A node can count dropped images
    per kind.
    """

    KINDS = ('encoding', 'zero_size', 'step', 'data_length', 'layout', 'format', 'decode')

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


def image_to_msg(img, encoding: str = 'bgr8', stamp=None, frame_id: str = ''):
    """sensor_msgs/Image from an 8-bit array (H, W) for mono8 or (H, W, 3) for bgr8/rgb8.

    The array is taken as already being in `encoding`'s channel order.
    """
    from sensor_msgs.msg import Image

    a = np.ascontiguousarray(img)
    if a.dtype != np.uint8:
        raise ValueError(f'image must be uint8, got {a.dtype}')
    if encoding not in _ENCODINGS:
        raise ValueError(f'unsupported encoding {encoding!r}; supported: {IMAGE_ENCODINGS}')
    channels = _ENCODINGS[encoding][0]
    expected = (a.shape[0], a.shape[1]) if channels == 1 else (a.shape[0], a.shape[1], channels)
    if a.ndim not in (2, 3) or a.shape != expected:
        raise ValueError(f'array of shape {a.shape} does not fit encoding {encoding!r}')
    msg = Image()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(a.shape[0]), int(a.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(a.shape[1] * channels)
    msg.data = a.tobytes()
    return msg


def _bytes_view(buf) -> np.ndarray:
    """uint8 array over a message's data (bytes, memoryview, array.array, list), in place if it can."""
    try:
        # rclpy hands uint8[] over as array.array: read it in place, without a copy.
        return np.frombuffer(memoryview(buf).cast('B'), dtype=np.uint8)
    except TypeError:
        return np.frombuffer(bytes(buf), dtype=np.uint8)


def msg_to_gray(msg) -> np.ndarray:
    """8-bit grayscale array (H, W) from a sensor_msgs/Image, respecting `step`.

    Reads GRAY_ENCODINGS: the 8-bit colour and mono encodings, yuv422 (UYVY) and yuv422_yuy2
    (YUYV), mono16 (upper byte) and the four 8-bit Bayer patterns (see _DRIVER_ENCODINGS).

    Raises:
        ImageError: (a ValueError) naming the problem, for an unsupported encoding (named), a
            zero size, a step shorter than a row, a data length that does not match
            height * step, or a size the encoding cannot have.
    """
    import cv2

    enc = msg.encoding
    if enc in _ENCODINGS:
        channels, order = _ENCODINGS[enc]
    elif enc in _DRIVER_ENCODINGS:
        channels, order = _DRIVER_ENCODINGS[enc]
    else:
        raise ImageError('encoding',
                         f'unsupported encoding {enc!r} (supported: {", ".join(GRAY_ENCODINGS)})')
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise ImageError('zero_size', f'image has zero size ({w}x{h})')
    row = w * channels
    if step < row:
        raise ImageError('step', f'step {step} is shorter than a row of {w} {enc} pixels ({row} bytes)')
    if order in ('uyvy', 'yuyv') and w % 2:
        raise ImageError('layout', f'{enc} packs pixel pairs (4 bytes per 2 pixels): its width must be '
                                   f'even, got {w}')
    if order is not None and order.startswith('bayer') and (w < 2 or h < 2):
        raise ImageError('layout', f'a {enc} mosaic needs at least 2x2 pixels, got {w}x{h}')
    buf = msg.data
    n = len(buf)
    if n != h * step:
        raise ImageError('data_length',
                         f'data length {n} does not match height {h} x step {step} = {h * step}')
    a = _bytes_view(buf).reshape(h, step)[:, :row]
    if order is None:
        # A copy: a view would alias the message's (mutable) buffer.
        return a.copy()
    if order == 'mono16':
        big = bool(int(getattr(msg, 'is_bigendian', 0)))
        # The upper byte of each word: byte 0 of a big-endian word, byte 1 of a little-endian one.
        return np.ascontiguousarray(a.reshape(h, w, 2)[:, :, 0 if big else 1])
    if order in ('uyvy', 'yuyv'):
        code = cv2.COLOR_YUV2GRAY_UYVY if order == 'uyvy' else cv2.COLOR_YUV2GRAY_YUYV
        return cv2.cvtColor(np.ascontiguousarray(a).reshape(h, w, 2), code)
    if order.startswith('bayer'):
        code = {'bayer_rggb': cv2.COLOR_BayerRGGB2GRAY, 'bayer_bggr': cv2.COLOR_BayerBGGR2GRAY,
                'bayer_gbrg': cv2.COLOR_BayerGBRG2GRAY, 'bayer_grbg': cv2.COLOR_BayerGRBG2GRAY}[order]
        return cv2.cvtColor(np.ascontiguousarray(a), code)
    a = a.reshape(h, w, channels)
    return cv2.cvtColor(a, getattr(cv2, _TO_GRAY[order]))


_TO_GRAY = {'bgr': 'COLOR_BGR2GRAY', 'rgb': 'COLOR_RGB2GRAY', 'bgra': 'COLOR_BGRA2GRAY',
            'rgba': 'COLOR_RGBA2GRAY'}


# --- sensor_msgs/CompressedImage -----------------------------------------------------------
# Encodings of the compressed pixels (the part after 'compressed'), by their channel order.
# compressed_image_transport converts colour to bgr8 before compressing; other publishers
# (a Python node calling cv2.imencode on an RGB array) say rgb8.
_PACKED_RGB = ('rgb8', 'rgba8', 'rgb16', 'rgba16')
_PACKED_OTHER = ('bgr8', 'bgra8', 'bgr16', 'bgra16', 'mono8', 'mono16', '8UC1', '8UC3', '8UC4', '16UC1',
                 '16UC3')


def _compressed_layout(fmt: str) -> tuple[str, bool]:
    """(codec, the decoded pixels are in RGB order) from a CompressedImage format string.

    image_transport's format is '<encoding>; <codec> compressed <packed encoding>'
    (compressed_image_transport: 'bgr8; jpeg compressed bgr8', 'mono8; png compressed mono8',
    'rgb8; jpeg compressed bgr8' for an rgb8 image it converted before compressing). Old bags
    say only 'jpeg' or 'png': the pixels are then mono or BGR by their channel count, as
    compressed_subscriber.cpp assumes.
    """
    text = fmt.strip()
    if 'compresseddepth' in text.lower():
        raise ImageError('format', f'format {fmt!r} is a compressedDepth image (a depth map), not a camera '
                                   'image')
    if ';' in text:
        original, rest = (part.strip() for part in text.split(';', 1))
        words = rest.split()
        codec = words[0].lower() if words else ''
        packed = words[2] if len(words) >= 3 and words[1] == 'compressed' else original
    else:
        codec, packed = text.lower(), ''
    if codec == 'jpg':
        codec = 'jpeg'
    if codec not in COMPRESSED_CODECS:
        raise ImageError('format', f'unsupported compressed format {fmt!r}: expected '
                                   "'<encoding>; jpeg|png compressed <encoding>', 'jpeg' or 'png'")
    if packed and packed not in _PACKED_RGB + _PACKED_OTHER:
        raise ImageError('encoding', f'unsupported encoding {packed!r} in compressed format {fmt!r}')
    return codec, packed in _PACKED_RGB


# libjpeg's scaled decoding: reduction -> the flags (grey, colour) of cv2.imdecode.
_REDUCED_FLAGS = {1: ('IMREAD_GRAYSCALE', 'IMREAD_COLOR'),
                  2: ('IMREAD_REDUCED_GRAYSCALE_2', 'IMREAD_REDUCED_COLOR_2'),
                  4: ('IMREAD_REDUCED_GRAYSCALE_4', 'IMREAD_REDUCED_COLOR_4'),
                  8: ('IMREAD_REDUCED_GRAYSCALE_8', 'IMREAD_REDUCED_COLOR_8')}
JPEG_REDUCTIONS = (8, 4, 2)
# Start-of-frame markers (SOF0-SOF15 but DHT C4, JPG C8 and DAC CC): the frame header with the size.
_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def jpeg_size(data) -> tuple[int, int] | None:
    """(width, height) from a JPEG stream's frame header, or None if none comes before the scan.

    Reads the marker segments only (a few hundred bytes): the size of an image without
    decoding it.
    """
    buf = bytes(_bytes_view(data)[:65536])
    if not buf.startswith(b'\xff\xd8'):
        return None
    i = 2
    while i + 4 <= len(buf):
        if buf[i] != 0xFF:
            return None
        marker = buf[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker == 0xDA or marker == 0xD9:  # start of scan, end of image: no frame header before
            return None
        if 0xD0 <= marker <= 0xD7 or marker == 0x01:  # no length
            i += 2
            continue
        length = int.from_bytes(buf[i + 2:i + 4], 'big')
        if marker in _SOF:
            if length < 8 or i + 9 > len(buf):
                return None
            h, w = int.from_bytes(buf[i + 5:i + 7], 'big'), int.from_bytes(buf[i + 7:i + 9], 'big')
            return (w, h) if w > 0 and h > 0 else None
        i += 2 + length
    return None


def jpeg_reduction(native: tuple[int, int], target_width: int) -> int:
    """The largest libjpeg reduction (8, 4, 2) that keeps a native (width, height) image target_width wide.

    r must divide both sides (the reduced image is then exactly 1/r of it); 1 if none does.
    With an exact divisor each reduced pixel is the mean of an r x r block: pixel i covers
    native pixels [r i - 1/2, r (i + 1) - 1/2], the pixel-centre convention of core/image_scale,
    so the intrinsics scale as for INTER_AREA.
    """
    w, h = native
    for r in JPEG_REDUCTIONS:
        if w % r == 0 and h % r == 0 and w // r >= target_width > 0:
            return r
    return 1


def compressed_to_gray(msg, reduce: int = 1) -> np.ndarray:
    """8-bit grayscale array (H, W) from a sensor_msgs/CompressedImage (JPEG or PNG).

    Pixels packed in BGR order (compressed_image_transport's colour, and old 'jpeg'/'png'
    formats) and mono are decoded straight to grey (IMREAD_GRAYSCALE: for JPEG that is the
    luma the encoder computed, with no colour conversion, the fastest way); RGB-packed pixels
    are decoded in colour and converted with RGB weights. 16-bit PNG becomes 8-bit by its
    upper byte, as mono16 images do.

    reduce (1, 2, 4 or 8; JPEG only, PNG ignores it): libjpeg's scaled decoding
    (IMREAD_REDUCED_*), which gives the image 1/reduce the size, each pixel the mean of a
    reduce x reduce block, at less cost than decoding it whole (jpeg_reduction picks it).

    Raises:
        ImageError: kind 'format' (compressedDepth, an unknown codec), 'encoding' (an unknown
            packed encoding), 'decode' (empty or undecodable bytes, or a codec that does not
            match the format).
    """
    import cv2

    fmt = getattr(msg, 'format', '')
    if not isinstance(fmt, str):
        raise ImageError('format', f'format must be a string, got {type(fmt).__name__}')
    codec, rgb = _compressed_layout(fmt)
    buf = _bytes_view(msg.data)
    if buf.size == 0:
        raise ImageError('decode', f'compressed image ({fmt!r}) has no data')
    magic = bytes(buf[:8])
    if not (magic.startswith(b'\xff\xd8') if codec == 'jpeg' else magic == b'\x89PNG\r\n\x1a\n'):
        raise ImageError('decode', f'{len(buf)} bytes are not a {codec.upper()} stream (format {fmt!r}, '
                                   f'first bytes {magic[:4].hex()})')
    if codec == 'jpeg':
        # libjpeg decodes a truncated stream into a partly grey image with only a warning: a
        # complete JPEG ends with the end-of-image marker (some cameras pad it with zeros).
        end = len(bytes(buf[-64:]).rstrip(b'\x00'))
        if bytes(buf[-64:])[:end][-2:] != b'\xff\xd9':
            raise ImageError('decode', f'JPEG data ({len(buf)} bytes) has no end-of-image marker: '
                                       'truncated')
    if reduce not in _REDUCED_FLAGS:
        raise ValueError(f'reduce must be one of {sorted(_REDUCED_FLAGS)}, got {reduce!r}')
    flag = getattr(cv2, _REDUCED_FLAGS[reduce if codec == 'jpeg' else 1][rgb])
    try:
        img = cv2.imdecode(buf, flag)
    except cv2.error as exc:
        raise ImageError('decode', f'{codec.upper()} data ({len(buf)} bytes) does not decode: '
                                   f'{str(exc).strip().splitlines()[-1]}') from None
    if img is None or img.size == 0:
        raise ImageError('decode', f'{codec.upper()} data ({len(buf)} bytes, format {fmt!r}) does not decode')
    if img.dtype != np.uint8:  # not with these flags; kept as a guard
        img = (img >> 8).astype(np.uint8)
    if rgb:
        # IMREAD_COLOR hands the stored channels back in the order they were written (RGB here).
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    return img


def _is_compressed(msg) -> bool:
    return hasattr(msg, 'format') and not hasattr(msg, 'encoding')


def image_msg_to_gray(msg) -> np.ndarray:
    """Grey image of a sensor_msgs/Image or CompressedImage (told apart by their fields)."""
    if _is_compressed(msg):
        return compressed_to_gray(msg)
    return msg_to_gray(msg)


def image_msg_to_gray_for_width(msg, process_width: int) -> tuple[np.ndarray, tuple[int, int]]:
    """(grey image, the image's native (width, height)) of an image to be processed process_width wide.

    A JPEG whose frame header says it is at least twice process_width wide is decoded reduced
    (jpeg_reduction): the grey image is then smaller than native but still at least
    process_width wide, and the caller downscales the rest. Anything else (process_width 0,
    PNG, raw images, a JPEG without a readable header) is decoded whole.

    Raises:
        ImageError: as image_msg_to_gray; kind 'decode' also when the reduced image is not
            1/r of the size the header gives.
    """
    size = jpeg_size(msg.data) if process_width > 0 and _is_compressed(msg) else None
    r = jpeg_reduction(size, process_width) if size is not None else 1
    if r == 1:
        gray = image_msg_to_gray(msg)
        return gray, (int(gray.shape[1]), int(gray.shape[0]))
    gray = compressed_to_gray(msg, r)
    w, h = size
    if gray.shape != (h // r, w // r):
        raise ImageError('decode', f'JPEG header says {w}x{h} but its 1/{r} decoding is '
                                   f'{gray.shape[1]}x{gray.shape[0]}')
    return gray, size
