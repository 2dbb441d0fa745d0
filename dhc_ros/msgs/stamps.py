"""builtin_interfaces/Time: integer nanoseconds to (sec, nanosec) and back, in one place."""

from __future__ import annotations

__all__ = ['NS_PER_S', 'set_stamp', 'split_ns', 'stamp_ns', 'stamp_text']

NS_PER_S = 1_000_000_000


def split_ns(ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a time in integer nanoseconds, nanosec in [0, 1e9) (also before 1970)."""
    return divmod(int(ns), NS_PER_S)


def set_stamp(stamp, ns: int) -> None:
    """Write a time in nanoseconds into a Time-like object's `sec` and `nanosec`."""
    stamp.sec, stamp.nanosec = split_ns(ns)


def stamp_ns(stamp) -> int:
    """Nanoseconds of a Time-like object (`sec`, `nanosec`)."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def stamp_text(stamp) -> str:
    """'sec.nanosec' with nine digits, exact (no float rounding)."""
    return f'{stamp.sec}.{int(stamp.nanosec):09d}'
