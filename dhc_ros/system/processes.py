"""Start the nodes as separate processes, the way `ros2 run` would, and always clean them up.

There is no ROS 2 `launch` on PyPI, so the demo, the benchmarks and the integration tests use
this small process group instead: each node is its installed executable with its
config/*.yaml, in its own process group, with DDS isolated (domain.py); stopping sends SIGINT
(rclpy shuts down cleanly), then SIGTERM, then SIGKILL. The receiving side of those signals
is stop_signals.py; config/ files are found by package_files.py.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

from dhc_ros.params.package_files import PACKAGE, share_dir

__all__ = ['NodeProcesses', 'executable', 'stop_child', 'stop_group']


def executable(name: str) -> Path:
    """Path of a node executable: next to this Python (venv bin), else lib/dhc_ros of the ament prefix."""
    local = Path(sys.executable).parent / name
    if local.is_file() and os.access(local, os.X_OK):
        return local
    share = share_dir()
    if share is not None:
        candidate = share.parent.parent / 'lib' / PACKAGE / name
        if candidate.is_file():
            return candidate
    found = shutil.which(name)
    if found:
        return Path(found)
    raise FileNotFoundError(f'executable {name!r} not found (is dhc_ros installed? run `make venv`)')


class NodeProcesses:
    """A set of node processes that are all gone when the context exits (also on Ctrl-C)."""

    def __init__(self, env: dict | None = None, log_dir: str | os.PathLike | None = None):
        self.env = dict(os.environ if env is None else env)
        self.log_dir = Path(log_dir) if log_dir else None
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs: dict[str, object] = {}

    def __enter__(self) -> NodeProcesses:
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()

    def start(self, name: str, params: list[str | os.PathLike] = (), overrides: dict | None = None,
              exe: str | None = None, prefix: list[str] = (), env: dict | None = None,
              namespace: str = '', command: list[str] | None = None) -> subprocess.Popen:
        """Start node executable `exe` (default: name) with params files and -p overrides.

        prefix: argv that runs the node elsewhere, e.g. `ip netns exec NS` (another host, see
        netns.py); it must exec the node, so that the PID and process group stay the node's.
        env: variables added to this group's environment for this node alone (its DDS profile).
        namespace: e.g. '/robot1', the node's `-r __ns:=` remapping: its relative topic and
        service names move under it, as `ros2 run ... --ros-args -r __ns:=/robot1` does.
        command: argv that runs the node instead of an installed executable (e.g. `python -m
        MODULE ROLE`, the benchmarks' relays); the ROS arguments follow it.
        """
        if name in self.procs and self.procs[name].poll() is None:
            raise RuntimeError(f'{name} is already running')
        argv = [*prefix, *(command or [str(executable(exe or name))]), '--ros-args']
        for p in params:
            argv += ['--params-file', str(p)]
        for key, value in (overrides or {}).items():
            argv += ['-p', f'{key}:={_ros_value(value)}']
        if namespace:
            argv += ['-r', f'__ns:={namespace}']
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            out = open(self.log_dir / f'{name}.log', 'a')  # closed in stop()
            self._logs[name] = out
        else:
            out = subprocess.DEVNULL
        # Own process group: a signal to the group reaches the node and anything it spawned.
        proc = subprocess.Popen(argv, env={**self.env, **(env or {})}, stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        self.procs[name] = proc
        return proc

    def alive(self, name: str) -> bool:
        """Whether the named process is running."""
        return name in self.procs and self.procs[name].poll() is None

    def kill(self, name: str) -> None:
        """SIGKILL one process at once (a crash, for fault tests)."""
        proc = self.procs.get(name)
        if proc is not None and proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)

    def stop(self, name: str, grace: float = 5.0) -> int | None:
        """Stop one process: SIGINT, then SIGTERM, then SIGKILL; returns its exit code."""
        proc = self.procs.get(name)
        if proc is None:
            return None
        stop_group(proc, grace)
        log = self._logs.pop(name, None)
        if log is not None:
            log.close()
        return proc.poll()

    def stop_all(self) -> dict[str, int | None]:
        """Stop every process (in reverse start order); returns their exit codes."""
        codes = {}
        for name in reversed(list(self.procs)):
            codes[name] = self.stop(name)
        return codes

def stop_group(proc: subprocess.Popen, grace: float = 5.0) -> int | None:
    """Stop a child that leads its own process group: SIGINT, then SIGTERM, then SIGKILL.

    SIGINT first lets rclpy (or a ClosedLoop) shut down and stop what it started; returns the
    exit code (None if even SIGKILL did not end it within 2 s).
    """
    for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
        if proc.poll() is not None:
            break
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            continue
    return proc.poll()


def stop_child(proc: subprocess.Popen, grace: float = 10.0) -> int:
    """Stop one child (not in its own process group): SIGINT, then SIGKILL after grace s."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def _ros_value(value) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(_ros_value(v) for v in value) + ']'
    return str(value)
