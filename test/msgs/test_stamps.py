"""stamps: nanoseconds <-> builtin_interfaces/Time, exact and with nanosec in [0, 1e9)."""

import pytest
from builtin_interfaces.msg import Time

from dhc_ros.msgs.stamps import set_stamp, split_ns, stamp_ns, stamp_text


@pytest.mark.parametrize('ns, expected', [
    (0, (0, 0)), (1_700_000_000_123_456_789, (1_700_000_000, 123_456_789)), (999_999_999, (0, 999_999_999)),
    (-1, (-1, 999_999_999)),  # before the epoch: nanosec stays in range, as rclpy's Time does
])
def test_split_and_back_is_exact(ns, expected):
    assert split_ns(ns) == expected
    t = Time()
    set_stamp(t, ns)
    assert (t.sec, t.nanosec) == expected and stamp_ns(t) == ns


def test_text_has_nine_digits():
    assert stamp_text(Time(sec=12, nanosec=5)) == '12.000000005'
