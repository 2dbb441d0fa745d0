"""DDS isolation: keep discovery on localhost and give each run its own ROS_DOMAIN_ID.

Parallel test runs, benchmarks and demos on one machine must not hear each other. A run
claims a domain id by holding an exclusive lock on a file named after it; the lock dies with
the process, so a crashed run never leaks its id.
"""

from __future__ import annotations

import fcntl
import os
import tempfile

__all__ = ['claim_domain_id', 'isolate_dds']

# Fast DDS maps a domain id to UDP ports; ids 0..232 are valid. 0 is the default that
# unrelated ROS processes use, so start at 1.
_FIRST, _LAST = 1, 232
_held: dict[int, int] = {}


def claim_domain_id() -> int:
    """Claim a ROS_DOMAIN_ID that no other process on this machine holds; kept until exit."""
    lock_dir = os.path.join(tempfile.gettempdir(), 'dhc_ros_domains')
    os.makedirs(lock_dir, exist_ok=True)
    for dom in range(_FIRST, _LAST + 1):
        if dom in _held:
            continue
        fd = os.open(os.path.join(lock_dir, f'{dom}.lock'), os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _held[dom] = fd
        return dom
    raise RuntimeError(f'no free ROS_DOMAIN_ID in {_FIRST}..{_LAST}')


def isolate_dds(environ=os.environ) -> int:
    """Set localhost-only discovery and a claimed ROS_DOMAIN_ID in environ; return the id.

    Child processes started with this environment share the claimed id.
    """
    environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    dom = claim_domain_id()
    environ['ROS_DOMAIN_ID'] = str(dom)
    return dom
