"""The receiving side of the stop signals: SIGINT and SIGTERM set an event, nothing more.

Shared by the node executables (nodes/ros_params.run_node), the closed loop and the bag
commands; the sending side (SIGINT, then SIGTERM, then SIGKILL) is processes.NodeProcesses.
"""

from __future__ import annotations

import signal
import threading

__all__ = ['catch_stop_signals', 'restore_signals']


def catch_stop_signals(stop: threading.Event, signals=(signal.SIGINT, signal.SIGTERM)) -> dict:
    """Make these signals set `stop` (main thread only); returns the old handlers.

    The handlers only note the signal; the code that spins checks `stop` between callbacks.
    A handler that raised (KeyboardInterrupt) would land anywhere, for example inside rclpy's
    conversion of a message, which turns it into a RuntimeError; rclpy's own handlers shut
    the context down from their signal thread while the main thread may still use it.
    """
    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in signals:
            old[sig] = signal.signal(sig, lambda *_: stop.set())
    return old


def restore_signals(old: dict) -> None:
    """Put back the handlers catch_stop_signals replaced."""
    for sig, handler in old.items():
        signal.signal(sig, handler)
