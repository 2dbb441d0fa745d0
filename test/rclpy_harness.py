"""Helpers for in-process rclpy tests (no launch_testing): a context, an executor, capped spins.

Importable from every test module: pytest puts test/ (the conftest's folder) on sys.path.
"""

from __future__ import annotations

import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor


class Harness:
    """One rclpy context with one executor; nodes added to it spin together."""

    def __init__(self):
        self.context = Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes = []

    def add(self, node, spin: bool = True):
        """Own node (destroyed at close); spin it in the executor unless spin is False."""
        self.nodes.append(node)
        if spin:
            self.executor.add_node(node)
        return node

    def node(self, name: str):
        return self.add(rclpy.create_node(name, context=self.context))

    def spin_until(self, predicate, timeout: float) -> bool:
        """Spin until predicate() is true or timeout seconds pass; returns predicate()."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return bool(predicate())

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def close(self):
        self.executor.shutdown()
        for n in self.nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=self.context)
