"""Helpers of the bag tests: small bags, reading messages back (and the shared rclpy Harness)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from rclpy_harness import Harness  # noqa: F401 (re-exported for the bag tests)

from dhc_ros.bag.storage import BagReader, BagWriter, typestore

DHC = [sys.executable, '-m', 'dhc_ros.cli.main']


def payloads(bag, topic: str) -> list[bytes]:
    with BagReader(bag) as b:
        return [d for _t, _ty, _ts, d in b.messages([topic])]


def decoded(bag, topic: str) -> list:
    ts = typestore()
    with BagReader(bag) as b:
        return [ts.deserialize_cdr(d, ty) for _t, ty, _ts, d in b.messages([topic])]


def string_bag(path: Path, storage: str = 'mcap', n: int = 20, period_ns: int = 50_000_000) -> Path:
    """A small bag: /chatter (String, reliable volatile) and /latched (String, transient-local)."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from dhc_ros.bag.offline import _qos

    t0 = 1_700_000_000 * 10**9
    with BagWriter(path, storage) as w:
        w.add_topic('/chatter', 'std_msgs/msg/String', [_qos()])
        w.add_topic('/latched', 'std_msgs/msg/String', [_qos(latched=True, depth=1)])
        w.write('/latched', t0, serialize_message(String(data='goal')))
        for i in range(n):
            w.write('/chatter', t0 + (i + 1) * period_ns, serialize_message(String(data=f'msg {i}')))
    return path


def run_dhc(*args, timeout: float = 60.0, **kw) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    return subprocess.run([*DHC, *map(str, args)], capture_output=True, text=True, timeout=timeout,
                          env=env, **kw)


def dhc(capsys, *args) -> tuple[int, str, str]:
    """`dhc ARGS` in this process (exit status, stdout, stderr): fast, for the error paths."""
    from dhc_ros.cli.main import main

    capsys.readouterr()
    rc = main([str(a) for a in args])
    out = capsys.readouterr()
    return rc, out.out, out.err
