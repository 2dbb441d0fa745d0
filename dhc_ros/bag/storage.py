"""Bag reading and writing on rosbags: message types, QoS records, validation, atomic output.

No rclpy here, so `dhc bag info` and `dhc bag process` run without DDS.

Format: rosbag2 metadata version 9, the one rosbag2 writes on Jazzy (0.26): metadata.yaml lists
each topic's `offered_qos_profiles` as a YAML list with named policies (`reliable`,
`transient_local`, ...) and its `type_description_hash` (RIHS01). In MCAP storage each schema is
the `ros2msg` text of the type with its dependencies, and each channel carries the offered QoS
as a YAML string under `offered_qos_profiles` (the ros2 MCAP profile). In sqlite3 storage the
tables are those of rosbag2's schema version 4 (schema, metadata, topics,
message_definitions, messages).

A bag being written lives in a hidden temporary folder next to its final path and is renamed
into place only when it is complete, so a crash or a kill never leaves a half-written bag under
the final name.
"""

from __future__ import annotations

import functools
import os
import shutil
import sys
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    'DEFAULT_EXCLUDED',
    'METADATA_VERSION',
    'STORAGES',
    'BagError',
    'BagReader',
    'BagWriter',
    'TopicRecord',
    'atomic_output_dir',
    'canonical_cdr',
    'ensure_type',
    'is_hidden',
    'normalize_topic',
    'qos_summary',
    'typestore',
]

STORAGES = ('mcap', 'sqlite3')
METADATA_VERSION = 9
# Recording "all topics" leaves out the ROS infrastructure topics: replaying them would mix the
# recorded log and parameter events with the live ones of the player itself.
DEFAULT_EXCLUDED = ('/rosout', '/parameter_events')
_SUFFIX_STORAGE = {'.mcap': 'mcap', '.db3': 'sqlite3'}


class BagError(ValueError):
    """A bag that cannot be read or written; the message names the bag and the problem."""


def normalize_topic(name: str) -> str:
    """Fully qualified topic name: 'camera/image_raw' -> '/camera/image_raw'."""
    n = str(name).strip()
    if not n or n == '/' or ' ' in n or '//' in n or n.endswith('/'):
        raise BagError(f'invalid topic name {name!r}')
    return n if n.startswith('/') else '/' + n


def is_hidden(topic: str) -> bool:
    """Whether a topic is hidden in ROS 2 (a name token starting with '_')."""
    return any(part.startswith('_') for part in topic.split('/') if part)


# --- message types --------------------------------------------------------------------------

@functools.cache
def typestore():
    """The rosbags type store of ROS 2 Jazzy (standard interfaces), extended by ensure_type."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _share_dirs() -> list[Path]:
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(p) / 'share' for p in dict.fromkeys(prefixes)]


def _referenced_types(desc) -> Iterator[str]:
    """Message type names a rosbags field description refers to (nested, arrays, sequences)."""
    from rosbags.interfaces import Nodetype

    kind, rest = desc
    if kind == Nodetype.NAME:
        yield rest
    elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        yield from _referenced_types(rest[0])


def ensure_type(msgtype: str) -> None:
    """Make msgtype ('pkg/msg/Type') and every type it uses known to the type store.

    rosbags' Jazzy store has the standard interfaces; any other type is read from the .msg file
    its package installs (share/PKG/msg/TYPE.msg under AMENT_PREFIX_PATH or this Python's
    prefix), so bags of custom messages can be written with their full definition.

    Raises:
        BagError: naming the type, when it is malformed or neither source has it.
    """
    from rosbags.typesys import get_types_from_msg

    ts = typestore()
    found: dict = {}
    pending = [msgtype]
    while pending:
        name = pending.pop()
        if name in ts.fielddefs or name in found:
            continue
        parts = name.split('/')
        if len(parts) != 3 or parts[1] != 'msg' or not all(parts):
            raise BagError(f'unknown message type {name!r}: expected the form pkg/msg/Type')
        candidates = [d / parts[0] / 'msg' / f'{parts[2]}.msg' for d in _share_dirs()]
        path = next((c for c in candidates if c.is_file()), None)
        if path is None:
            raise BagError(f'unknown message type {name!r}: not a standard ROS 2 Jazzy type, and no '
                           f'{parts[0]}/msg/{parts[2]}.msg is installed (is the package installed?)')
        try:
            types = get_types_from_msg(path.read_text(), name)
        except Exception as exc:  # rosbags' parser raises its own error types
            raise BagError(f'message type {name!r}: cannot parse {path}: {exc}') from exc
        found.update(types)
        for _consts, fields in types.values():
            pending.extend(ref for _fname, desc in fields for ref in _referenced_types(desc))
    if found:
        ts.register(found)


def canonical_cdr(data: bytes, msgtype: str) -> bytes:
    """The same message in CDR with zeroed alignment padding.

    rclpy's serializer leaves the padding bytes after short fields uninitialized, so the same
    message can serialize to different bytes; re-encoding with rosbags zeroes them, which makes
    written bags a function of their content alone.
    """
    ts = typestore()
    return bytes(ts.serialize_cdr(ts.deserialize_cdr(data, msgtype), msgtype))


# --- QoS ---------------------------------------------------------------------------------

def qos_summary(profiles: Sequence) -> str:
    """Short text of offered QoS profiles (rosbags Qos): 'reliable transient_local' or 'mixed'."""
    if not profiles:
        return 'unknown'
    kinds = {(q.reliability.name.lower(), q.durability.name.lower()) for q in profiles}
    if len(kinds) > 1:
        return 'mixed: ' + '; '.join(' '.join(k) for k in sorted(kinds))
    return ' '.join(kinds.pop())


# --- reading --------------------------------------------------------------------------------

@dataclass(frozen=True)
class TopicRecord:
    """One topic of a bag.

    Attributes:
        name: fully qualified topic name.
        msgtype: 'pkg/msg/Type'.
        count: number of messages.
        qos: offered QoS profiles (rosbags Qos) recorded for the topic, possibly empty.
        type_hash: RIHS01 type description hash ('' when the bag has none).
        serialization_format: 'cdr'.
    """

    name: str
    msgtype: str
    count: int
    qos: tuple
    type_hash: str
    serialization_format: str


class BagReader:
    """A rosbag2 bag (folder, .mcap or .db3 file) opened for reading.

    Every failure of the underlying reader surfaces as a BagError naming the bag. Use as a
    context manager, or call close().

    Raises:
        BagError: the path does not exist, is not a bag, or cannot be read (truncated or
            corrupt file, bad metadata, unsupported storage).
    """

    def __init__(self, path):
        from rosbags.rosbag2 import Reader

        self.path = Path(path)
        p = self.path
        if not p.exists():
            raise BagError(f'{p}: no such bag (the path does not exist)')
        if p.is_dir():
            if not (p / 'metadata.yaml').is_file():
                raise BagError(f'{p} is not a rosbag2 bag: the folder has no metadata.yaml')
        elif p.suffix not in _SUFFIX_STORAGE:
            raise BagError(f'{p} is not a bag: expected a bag folder, an .mcap or a .db3 file')
        try:
            self._reader = Reader(p)
            self._reader.open()
            conns = list(self._reader.connections)
        except Exception as exc:  # rosbags raises ReaderError, and lower-level errors on corrupt data
            raise BagError(f'{p}: cannot read the bag: {exc} (truncated or corrupt file?)') from exc
        self.storage = self._storage_id()
        self._connections = conns
        self._view = None  # the McapView once messages() needs it; False: none can be used
        topics: dict[str, TopicRecord] = {}
        for c in conns:
            ext = c.ext  # a rosbag2 Reader's connections all carry ConnectionExtRosbag2
            prev = topics.get(c.topic)
            if prev is not None and prev.msgtype != c.msgtype:
                self.close()
                raise BagError(f'{p}: topic {c.topic} has two types, {prev.msgtype} and {c.msgtype}')
            qos = tuple(ext.offered_qos_profiles)
            count = c.msgcount + (prev.count if prev else 0)
            topics[c.topic] = TopicRecord(c.topic, c.msgtype, count, (prev.qos if prev else ()) + qos,
                                          c.digest or '', ext.serialization_format)
        self.topics = topics

    def _storage_id(self) -> str:
        if self.path.is_dir():
            files = [f for f in self.path.iterdir() if f.suffix in _SUFFIX_STORAGE]
            return _SUFFIX_STORAGE[files[0].suffix] if files else 'unknown'
        return _SUFFIX_STORAGE[self.path.suffix]

    # -- summary --------------------------------------------------------------------------
    @property
    def message_count(self) -> int:
        """Number of messages in the bag."""
        return int(self._reader.message_count)

    @property
    def start_ns(self) -> int | None:
        """Receive time of the first message (ns since the epoch), None for an empty bag."""
        return int(self._reader.start_time) if self.message_count else None

    @property
    def end_ns(self) -> int | None:
        """Receive time of the last message (ns since the epoch), None for an empty bag."""
        # rosbags reports the end as one nanosecond past the last message.
        return int(self._reader.end_time) - 1 if self.message_count else None

    @property
    def duration_s(self) -> float:
        """Time from the first to the last message (s); 0 for an empty bag."""
        return 0.0 if not self.message_count else (self.end_ns - self.start_ns) * 1e-9

    def files(self) -> list[Path]:
        """The storage files of the bag."""
        if self.path.is_dir():
            return sorted(f for f in self.path.iterdir() if f.suffix in _SUFFIX_STORAGE)
        return [self.path]

    def topics_of_type(self, msgtype: str) -> list[str]:
        """Names of the topics with this type, in name order."""
        return sorted(t.name for t in self.topics.values() if t.msgtype == msgtype)

    # -- messages ---------------------------------------------------------------------------
    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 stop_ns: int | None = None, views: bool = False) -> Iterator[tuple[str, str, int, bytes]]:
        """(topic, msgtype, receive time ns, serialized CDR bytes) in time order.

        Args:
            topics: only these topics (fully qualified); None for all.
            start_ns: only messages at or after this time.
            stop_ns: only messages before this time.
            views: hand out the payloads of an MCAP bag as read-only memoryviews of the mapped
                file (no copy; valid while the bag is open) instead of bytes. Other bags give
                bytes either way.

        Raises:
            BagError: naming the topic, if a topic is not in the bag; naming the bag, if its
                data cannot be read, or if a full read finds fewer messages than the bag's
                index promises (a truncated file).
        """
        if topics is None:
            wanted = set(self.topics)
        else:
            wanted = set(topics)
            if missing := sorted(wanted - set(self.topics)):
                raise BagError(f'{self.path}: no topic {", ".join(missing)} in the bag '
                               f'(it has {", ".join(sorted(self.topics)) or "no topics"})')
        if not wanted:
            return
        seen = dict.fromkeys(wanted, 0)
        try:
            view = self._mcap_view()
            if view is not None:
                for topic, t, data in view.messages(wanted, start_ns, stop_ns):
                    seen[topic] += 1
                    yield topic, self.topics[topic].msgtype, t, data if views else bytes(data)
            else:
                conns = [c for c in self._connections if c.topic in wanted]
                for conn, t, data in self._reader.messages(conns, start=start_ns, stop=stop_ns):
                    seen[conn.topic] += 1
                    yield conn.topic, conn.msgtype, int(t), data if isinstance(data, bytes) else bytes(data)
        except BagError:
            raise
        except Exception as exc:  # corrupt data makes rosbags fail in many different ways
            raise BagError(f'{self.path}: cannot read the messages: {exc} (truncated or corrupt file?)') \
                from exc
        if start_ns is None and stop_ns is None:
            for topic in sorted(wanted):
                if seen[topic] != self.topics[topic].count:
                    raise BagError(f'{self.path}: topic {topic} has {seen[topic]} readable messages but '
                                   f'the bag lists {self.topics[topic].count} (truncated or corrupt file?)')

    def _mcap_view(self):
        """The zero-copy reader of a single-file MCAP bag with uncompressed chunks, else None."""
        if self._view is None:
            self._view = False
            files = self.files() if self.storage == 'mcap' else []
            if len(files) == 1:
                from dhc_ros.bag.mcapview import McapView

                view = McapView(files[0])  # McapViewError: corrupt framing, caught by messages()
                if view.supported:
                    self._view = view
                else:
                    view.close()
        return self._view or None

    def close(self) -> None:
        """Close the bag."""
        view, self._view = getattr(self, '_view', None), None
        if view:
            view.close()
        reader, self._reader = getattr(self, '_reader', None), None
        if reader is not None and reader.is_open:
            reader.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --- writing ------------------------------------------------------------------------------

def _check_new_output(path: Path) -> None:
    if path.exists() or path.is_symlink():
        raise BagError(f'{path} exists already; not overwriting it (choose another name or remove it)')
    if not path.parent.is_dir():
        raise BagError(f'{path}: the parent folder {path.parent} does not exist')


def _publish(tmp: Path, final: Path) -> None:
    """Rename a finished tmp path onto final, refusing to replace anything that appeared there."""
    if final.exists() or final.is_symlink():
        raise BagError(f'{final} appeared while writing; the result is left in {tmp}')
    os.rename(tmp, final)


class BagWriter:
    """A rosbag2 writer (rosbags, metadata version 9) that shows only complete bags.

    The bag is written to a hidden folder next to `path` and renamed to `path` by close().
    abort(), or an exception inside the `with` block, deletes it.

    Args:
        path: the bag folder to create; must not exist; its parent must.
        storage: 'mcap' or 'sqlite3'.

    Raises:
        BagError: path exists, its parent does not, or the storage is unknown.
    """

    def __init__(self, path, storage: str = 'mcap'):
        from rosbags.rosbag2 import StoragePlugin, Writer

        if storage not in STORAGES:
            raise BagError(f'storage must be one of {STORAGES}, got {storage!r}')
        self.path = Path(path).absolute()
        self.storage = storage
        _check_new_output(self.path)
        self._tmp_parent = Path(tempfile.mkdtemp(prefix=f'.{self.path.name}.', suffix='.partial',
                                                 dir=self.path.parent))
        # The bag folder keeps its final name inside the temporary parent, so the storage file
        # (named after the folder by rosbags) gets its final name too.
        self._tmp = self._tmp_parent / self.path.name
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        self._writer = Writer(self._tmp, version=METADATA_VERSION, storage_plugin=plugin)
        self._writer.open()
        self._connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.closed = False

    @property
    def topics(self) -> dict[str, int]:
        """Topic -> number of messages written so far."""
        return dict(self.counts)

    def add_topic(self, topic: str, msgtype: str, qos: Sequence = (), type_hash: str | None = None) -> None:
        """Register a topic before writing to it.

        Args:
            topic: fully qualified name.
            msgtype: 'pkg/msg/Type' (standard, or installed with its .msg file).
            qos: offered QoS profiles (rosbags Qos), as recorded from the publishers.
            type_hash: RIHS01 hash reported by the graph; None to compute it from the definition.

        Raises:
            BagError: the topic is registered already, or the type is unknown.
        """
        if topic in self._connections:
            raise BagError(f'topic {topic} is in the bag already')
        ensure_type(msgtype)
        ts = typestore()
        msgdef, _ = ts.generate_msgdef(msgtype, ros_version=2)
        digest = type_hash or ts.hash_rihs01(msgtype)
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, msgdef=msgdef, rihs01=digest, offered_qos_profiles=list(qos))
        self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        """Append one serialized message received at timestamp_ns (ns since the epoch)."""
        self._writer.write(self._connections[topic], int(timestamp_ns), data)
        self.counts[topic] += 1

    def close(self) -> Path:
        """Finish the bag and move it to its final path; returns that path."""
        if self.closed:
            return self.path
        try:
            self._writer.close()
            _publish(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise
        self.closed = True
        shutil.rmtree(self._tmp_parent, ignore_errors=True)
        return self.path

    def abort(self) -> None:
        """Drop the bag being written."""
        self.closed = True
        try:
            self._writer.abort()
        finally:
            shutil.rmtree(self._tmp_parent, ignore_errors=True)

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        elif not self.closed:
            self.abort()


class atomic_output_dir:  # noqa: N801 (a context manager, used like a function)
    """A folder that appears at `path` complete or not at all.

    Inside the `with` block the folder is a hidden temporary sibling (yielded); on success it is
    renamed to `path`, on an exception it is deleted. `path` must not exist, or be an empty
    folder (which is replaced).

    Raises:
        BagError: path exists and is not an empty folder, or its parent does not exist.
    """

    def __init__(self, path):
        self.path = Path(path).absolute()
        p = self.path
        if p.is_dir() and not p.is_symlink() and not any(p.iterdir()):
            self._replace_empty = True
        else:
            self._replace_empty = False
            _check_new_output(p)
        self.tmp: Path | None = None

    def __enter__(self) -> Path:
        self.tmp = Path(tempfile.mkdtemp(prefix=f'.{self.path.name}.', suffix='.partial',
                                         dir=self.path.parent))
        os.chmod(self.tmp, 0o755)  # mkdtemp makes it private; the result is an ordinary folder
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return
        try:
            if self._replace_empty:
                self.path.rmdir()  # fails (OSError) if something was put there meanwhile
            _publish(self.tmp, self.path)
        except BaseException:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise
