"""`dhc bag info`: what a bag holds (topics, types, counts, QoS, duration), without DDS."""

from __future__ import annotations

import datetime as dt

from dhc_ros.bag.storage import BagReader, qos_summary

__all__ = ['format_info', 'summary']


def summary(path) -> dict:
    """Facts about the bag at path: storage, files, size, times, and per topic type and count.

    Raises:
        BagError: the path is not a readable bag.
    """
    with BagReader(path) as bag:
        files = bag.files()
        return {
            'path': str(bag.path),
            'storage': bag.storage,
            'files': [f.name for f in files],
            'size_bytes': sum(f.stat().st_size for f in files),
            'message_count': bag.message_count,
            'start_ns': bag.start_ns,
            'end_ns': bag.end_ns,
            'duration_s': bag.duration_s,
            'topics': [
                {'name': t.name, 'type': t.msgtype, 'count': t.count, 'qos': qos_summary(t.qos),
                 'serialization_format': t.serialization_format, 'type_hash': t.type_hash}
                for t in sorted(bag.topics.values(), key=lambda t: t.name)
            ],
        }


def _time(ns: int | None) -> str:
    if ns is None:
        return '-'
    stamp = dt.datetime.fromtimestamp(ns * 1e-9, tz=dt.UTC)
    return f'{stamp.isoformat(timespec="milliseconds")} ({ns // 10**9}.{ns % 10**9:09d})'


def _size(n: int) -> str:
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if n < 1024 or unit == 'GiB':
            return f'{n:.0f} {unit}' if unit == 'B' else f'{n:.1f} {unit}'
        n /= 1024
    return f'{n} B'  # unreachable


def format_info(s: dict) -> str:
    """The summary as text, laid out like `ros2 bag info`."""
    width = max((len(t['name']) for t in s['topics']), default=0)
    twidth = max((len(t['type']) for t in s['topics']), default=0)
    lines = [
        f'Files:             {", ".join(s["files"])}',
        f'Bag size:          {_size(s["size_bytes"])}',
        f'Storage id:        {s["storage"]}',
        f'Duration:          {s["duration_s"]:.3f} s',
        f'Start:             {_time(s["start_ns"])}',
        f'End:               {_time(s["end_ns"])}',
        f'Messages:          {s["message_count"]}',
        f'Topic information: {"" if s["topics"] else "(none)"}',
    ]
    for t in s['topics']:
        lines.append(f'  {t["name"]:<{width}}  {t["type"]:<{twidth}}  {t["count"]:>7}  '
                     f'QoS: {t["qos"]}  ({t["serialization_format"]})')
    return '\n'.join(lines)
