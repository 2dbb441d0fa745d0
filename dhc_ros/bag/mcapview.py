"""Messages of an MCAP file as views into the memory-mapped file, without copying them.

rosbags hands each message over through three copies (file to chunk, chunk to record, record
to payload). For 640x480 bgr8 images at 30 Hz those copies, and the cache they flush, cost
`dhc bag process` 0.5-1 ms per frame: a sixth to a third of the budget of ten times real
time. A chunk stored without compression (rosbag2's default, and rosbags') holds its
records verbatim, so its messages can be handed out as memoryviews of the mapped file.

Only the record framing of the MCAP specification (magic, then records of opcode u8, length
u64, content) and four records are read: Channel (0x04, for the topic of a channel id), Chunk
(0x06), Message (0x05) and Data End (0x0F). Messages are ordered by log time, ties in file
order: the order rosbags gives. A file this module cannot serve as views (a compressed
chunk) is reported with `supported = False`; the caller then reads it with rosbags.
BagReader opens every bag with rosbags first, which validates the summary, the index and the
metadata; this module only re-reads the data section.
"""

from __future__ import annotations

import mmap
import struct
from binascii import crc32
from collections.abc import Iterator
from pathlib import Path

import numpy as np

__all__ = ['McapView', 'McapViewError']

_MAGIC = b'\x89MCAP0\r\n'
_OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_DATA_END = 0x04, 0x05, 0x06, 0x0F
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
_CHUNK_HEAD = struct.Struct('<QQQI')  # message start/end time, uncompressed size, uncompressed crc
_MESSAGE_HEAD = struct.Struct('<HIQQ')  # channel id, sequence, log time, publish time


class McapViewError(ValueError):
    """The data section of the file breaks the MCAP record framing (truncated or corrupt)."""


class McapView:
    """An MCAP file mapped read-only, with an index of its messages.

    Args:
        path: the .mcap file.

    Attributes:
        supported: False if a chunk is compressed (then messages() must not be used).
        channels: channel id -> topic.

    Raises:
        McapViewError: the file is not MCAP, or a record runs past the end of the file.
    """

    def __init__(self, path):
        self.path = Path(path)
        self.supported = True
        self.channels: dict[int, str] = {}
        with open(self.path, 'rb') as f:
            size = f.seek(0, 2)
            if size < 2 * len(_MAGIC):
                raise McapViewError(f'{self.path}: {size} bytes is too short for an MCAP file')
            self._mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        if hasattr(self._mm, 'madvise'):
            self._mm.madvise(mmap.MADV_SEQUENTIAL)
        self._buf = memoryview(self._mm)
        self._chunks: list[tuple[int, int, int]] = []  # records start, length, crc
        self._checked: set[int] = set()  # chunks whose CRC passed
        try:
            if self._buf[:len(_MAGIC)] != _MAGIC:
                raise McapViewError(f'{self.path}: no MCAP magic at the start')
            # One row per message: log time, file position of the payload, its length,
            # channel id, chunk (-1 outside chunks); in time order.
            self._index = self._scan()
        except (struct.error, IndexError) as exc:
            self.close()
            raise McapViewError(f'{self.path}: a record runs past the end of the file ({exc})') from exc
        except McapViewError:
            self.close()
            raise

    def _records(self, start: int, end: int) -> Iterator[tuple[int, int, int]]:
        """(opcode, content start, content length) of the records in [start, end)."""
        buf = self._buf
        pos = start
        while pos < end:
            if pos + 9 > end:
                raise McapViewError(f'{self.path}: a record header at byte {pos} is cut off')
            op = buf[pos]
            (length,) = _U64.unpack_from(buf, pos + 1)
            body = pos + 9
            if body + length > end:
                raise McapViewError(f'{self.path}: the record at byte {pos} (opcode 0x{op:02x}, '
                                    f'{length} bytes) runs past its end at byte {end}')
            yield op, body, length
            pos = body + length

    def _channel(self, body: int, length: int) -> None:
        buf = self._buf
        (cid,) = _U16.unpack_from(buf, body)
        (n,) = _U32.unpack_from(buf, body + 4)
        if 8 + n > length:
            raise McapViewError(f'{self.path}: the channel record at byte {body - 9} is cut off')
        self.channels[cid] = bytes(buf[body + 8:body + 8 + n]).decode(errors='replace')

    def _message(self, body: int, length: int, chunk: int) -> tuple[int, int, int, int, int]:
        if length < _MESSAGE_HEAD.size:
            raise McapViewError(f'{self.path}: the message record at byte {body - 9} is cut off')
        cid, _seq, log_time, _pub = _MESSAGE_HEAD.unpack_from(self._buf, body)
        return log_time, body + _MESSAGE_HEAD.size, length - _MESSAGE_HEAD.size, cid, chunk

    def _scan(self) -> np.ndarray:
        buf = self._buf
        rows: list[tuple[int, int, int, int, int]] = []
        for op, body, length in self._records(len(_MAGIC), len(buf) - len(_MAGIC)):
            if op == _OP_DATA_END:
                break
            if op == _OP_CHANNEL:
                self._channel(body, length)
            elif op == _OP_CHUNK:
                if length < 40:
                    raise McapViewError(f'{self.path}: the chunk record at byte {body - 9} is cut off')
                _t0, _t1, usize, crc = _CHUNK_HEAD.unpack_from(buf, body)
                (clen,) = _U32.unpack_from(buf, body + 28)
                if clen:  # compressed: rosbags decompresses it
                    self.supported = False
                    return np.zeros((0, 5), dtype=np.int64)
                (rlen,) = _U64.unpack_from(buf, body + 32)
                start = body + 40
                if rlen != usize or start + rlen > body + length:
                    raise McapViewError(f'{self.path}: the chunk at byte {body - 9} holds {rlen} bytes '
                                        f'of records but says {usize}')
                chunk = len(self._chunks)
                self._chunks.append((start, rlen, crc))
                for iop, ibody, ilen in self._records(start, start + rlen):
                    if iop == _OP_MESSAGE:
                        rows.append(self._message(ibody, ilen, chunk))
                    elif iop == _OP_CHANNEL:
                        self._channel(ibody, ilen)
            elif op == _OP_MESSAGE:  # unchunked file
                rows.append(self._message(body, length, -1))
        index = np.array(rows, dtype=np.int64).reshape(-1, 5)
        # Log time, then file position: a stable time order, as rosbags merges its chunks.
        return index[np.lexsort((index[:, 1], index[:, 0]))]

    def messages(self, topics: set[str] | None = None, start_ns: int | None = None,
                 stop_ns: int | None = None) -> Iterator[tuple[str, int, memoryview]]:
        """(topic, log time ns, payload view) in time order; views stay valid until close().

        Raises:
            McapViewError: a chunk's records fail its CRC, or a message names an unknown channel.
        """
        index = self._index
        if start_ns is not None:
            index = index[index[:, 0] >= start_ns]
        if stop_ns is not None:
            index = index[index[:, 0] < stop_ns]
        buf, channels = self._buf, self.channels
        for log_time, pos, length, cid, chunk in index.tolist():
            topic = channels.get(cid)
            if topic is None:
                raise McapViewError(f'{self.path}: a message at byte {pos} names channel {cid}, '
                                    'which the file does not define')
            if topics is not None and topic not in topics:
                continue
            if chunk >= 0 and chunk not in self._checked:
                start, rlen, crc = self._chunks[chunk]
                if crc and crc32(buf[start:start + rlen]) != crc:
                    raise McapViewError(f'{self.path}: the chunk at byte {start} fails its CRC')
                self._checked.add(chunk)
            yield topic, log_time, buf[pos:pos + length]

    def close(self) -> None:
        """Unmap the file; views handed out keep it mapped until they are released."""
        buf, self._buf = getattr(self, '_buf', None), None
        if buf is not None:
            buf.release()
        mm, self._mm = getattr(self, '_mm', None), None
        if mm is not None:
            try:
                mm.close()
            except BufferError:
                pass  # a view is still held by the caller: the map goes with its last view
