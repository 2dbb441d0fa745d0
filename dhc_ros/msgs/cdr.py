"""sensor_msgs/Image read straight from its CDR bytes, the pixels left in place.

rosbags' deserializer and rclpy's both copy the pixel array out of the message; `dhc bag
process` and tracker_node (a raw subscription) only need to read it once
(msgs/images.msg_to_gray), so ImageView keeps a view of the serialized bytes instead. The
layout is fixed by the message definition and the CDR (XCDR1) rules ROS 2 uses: a 4-byte
encapsulation header (byte 1: 0 big-endian, 1 little-endian), then the fields in order, each
aligned to its size counted from the end of the header; strings are a u32 length that
includes the terminating NUL, then the bytes.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

__all__ = ['ImageView', 'image_from_cdr']


@dataclass(frozen=True)
class Stamp:
    sec: int
    nanosec: int


@dataclass(frozen=True)
class Header:
    stamp: Stamp
    frame_id: str


@dataclass(frozen=True)
class ImageView:
    """The fields of a sensor_msgs/Image; `data` is a view of the serialized message."""

    header: Header
    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: memoryview


class _Cursor:
    def __init__(self, buf: memoryview, little: bool):
        self.buf, self.pos, self.e = buf, 4, '<' if little else '>'

    def _align(self, n: int) -> None:
        self.pos += -(self.pos - 4) % n

    def u32(self, what: str) -> int:
        self._align(4)
        if self.pos + 4 > len(self.buf):
            raise ValueError(f'the message ends inside {what} (at byte {self.pos})')
        (v,) = struct.unpack_from(self.e + 'I', self.buf, self.pos)
        self.pos += 4
        return v

    def i32(self, what: str) -> int:
        v = self.u32(what)
        return v - (1 << 32) if v >= 1 << 31 else v

    def u8(self, what: str) -> int:
        if self.pos + 1 > len(self.buf):
            raise ValueError(f'the message ends inside {what} (at byte {self.pos})')
        v = self.buf[self.pos]
        self.pos += 1
        return v

    def raw(self, n: int, what: str) -> memoryview:
        if self.pos + n > len(self.buf):
            raise ValueError(f'{what} of {n} bytes runs past the end of the message '
                             f'({len(self.buf) - self.pos} bytes left)')
        out = self.buf[self.pos:self.pos + n]
        self.pos += n
        return out

    def string(self, what: str) -> str:
        n = self.u32(f'the length of {what}')
        if n == 0:
            raise ValueError(f'{what} has length 0 (a CDR string holds at least its NUL)')
        s = self.raw(n, what)
        if s[-1] != 0:
            raise ValueError(f'{what} is not NUL-terminated')
        try:
            return bytes(s[:-1]).decode()
        except UnicodeDecodeError as exc:
            raise ValueError(f'{what} is not UTF-8: {exc}') from exc


def image_from_cdr(data) -> ImageView:
    """An ImageView of the serialized (CDR) sensor_msgs/Image in `data` (bytes-like).

    The view shares `data`'s memory: the caller keeps `data` unchanged while it uses the view.

    Raises:
        ValueError: naming the field, if the bytes are not a complete CDR Image.
    """
    buf = memoryview(data).cast('B')
    if len(buf) < 4 or buf[0] != 0 or buf[1] not in (0, 1):
        raise ValueError('no CDR encapsulation header (expected 00 00 or 00 01)')
    c = _Cursor(buf, little=buf[1] == 1)
    stamp = Stamp(c.i32('header.stamp.sec'), c.u32('header.stamp.nanosec'))
    frame_id = c.string('header.frame_id')
    height, width = c.u32('height'), c.u32('width')
    encoding = c.string('encoding')
    is_bigendian = c.u8('is_bigendian')
    step = c.u32('step')
    n = c.u32('the length of data')
    pixels = c.raw(n, 'data')
    return ImageView(Header(stamp, frame_id), height, width, encoding, is_bigendian, step, pixels)
