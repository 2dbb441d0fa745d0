"""Message <-> array conversions, the only place that knows message layouts.

Homography layout (topic `homography`, std_msgs/Float64MultiArray): the 3x3 Euclidean H,
goal -> current, row-major in `data` (9 values), with layout.dim = [rows (size 3,
stride 9), cols (size 3, stride 3)] and data_offset 0.

Reading a message needs only its fields (rclpy's messages, rosbags' and the raw CDR views of
bag/cdr.py all have them), so this module imports no ROS package at load time: the ROS-free
drivers (`dhc bag process`) use the same decoding as the nodes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from std_msgs.msg import Float64MultiArray

__all__ = ['HOMOGRAPHY_LAYOUT', 'IMAGE_ENCODINGS', 'ImageError', 'homography_to_msg', 'image_to_msg',
           'msg_to_gray', 'msg_to_homography']


# layout.dim of the homography message: (label, size, stride) of rows and columns.
HOMOGRAPHY_LAYOUT = (('rows', 3, 9), ('cols', 3, 3))


def homography_to_msg(h) -> Float64MultiArray:
    """Float64MultiArray (rows x cols = 3 x 3, row-major) for H of shape (3, 3)."""
    a = np.asarray(h, dtype=float)
    if a.shape != (3, 3):
        raise ValueError(f'homography must have shape (3, 3), got {a.shape}')
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride)
                      for label, size, stride in HOMOGRAPHY_LAYOUT]
    msg.layout.data_offset = 0
    msg.data = a.reshape(-1).tolist()
    return msg


def msg_to_homography(msg: Float64MultiArray) -> np.ndarray:
    """H of shape (3, 3) from a Float64MultiArray; ValueError naming what is wrong.

    An empty layout is accepted for 9 values (row-major); a layout that is present must say
    3 x 3. Values are not checked for finiteness here (control.check_homography does that).
    """
    data = np.asarray(msg.data, dtype=float)
    off = int(msg.layout.data_offset)
    dims = list(msg.layout.dim)
    if dims:
        sizes = [int(d.size) for d in dims]
        if sizes != [3, 3]:
            raise ValueError(f'homography layout must be 3 x 3, got dims {sizes}')
    if data.size - off != 9:
        raise ValueError(f'homography needs 9 values after data_offset {off}, got {data.size - off}')
    return data[off:].reshape(3, 3).copy()


# --- sensor_msgs/Image ------------------------------------------------------------------
# encoding -> (channels, conversion to BGR or None for mono). 8-bit encodings only: the
# tracker works on 8-bit images and the simulator renders them.
_ENCODINGS = {
    'mono8': (1, None),
    'bgr8': (3, None),
    'rgb8': (3, 'rgb'),
    'bgra8': (4, 'bgra'),
    'rgba8': (4, 'rgba'),
}
IMAGE_ENCODINGS = tuple(_ENCODINGS)


class ImageError(ValueError):
    """A sensor_msgs/Image that cannot be decoded; `kind` says which check failed.

    Kinds: 'encoding' (unsupported), 'zero_size', 'step' (shorter than a row), 'data_length'
    (len(data) != height * step). A node can count dropped images per kind.
    """

    KINDS = ('encoding', 'zero_size', 'step', 'data_length')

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


def msg_to_gray(msg) -> np.ndarray:
    """8-bit grayscale array (H, W) from a sensor_msgs/Image, respecting `step`.

    Raises:
        ImageError: (a ValueError) naming the problem, for an unsupported encoding, a zero
            size, a step shorter than a row, or a data length that does not match
            height * step.
    """
    import cv2

    enc = msg.encoding
    if enc not in _ENCODINGS:
        raise ImageError('encoding',
                         f'unsupported encoding {enc!r} (supported: {", ".join(IMAGE_ENCODINGS)})')
    channels, order = _ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise ImageError('zero_size', f'image has zero size ({w}x{h})')
    row = w * channels
    if step < row:
        raise ImageError('step', f'step {step} is shorter than a row of {w} {enc} pixels ({row} bytes)')
    buf = msg.data
    n = len(buf)
    if n != h * step:
        raise ImageError('data_length',
                         f'data length {n} does not match height {h} x step {step} = {h * step}')
    try:
        # rclpy hands uint8[] over as array.array: read it in place, without a copy.
        flat = np.frombuffer(memoryview(buf).cast('B'), dtype=np.uint8)
    except TypeError:
        flat = np.frombuffer(bytes(buf), dtype=np.uint8)
    a = flat.reshape(h, step)[:, :row]
    if channels == 1:
        # A copy: a view would alias the message's (mutable) buffer.
        return a.copy()
    a = a.reshape(h, w, channels)
    code = {None: cv2.COLOR_BGR2GRAY, 'rgb': cv2.COLOR_RGB2GRAY,
            'bgra': cv2.COLOR_BGRA2GRAY, 'rgba': cv2.COLOR_RGBA2GRAY}[order]
    return cv2.cvtColor(a, code)
