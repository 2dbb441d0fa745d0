"""A node executable as a child process, and a peer node in this process to talk to it."""

from __future__ import annotations

import os
import subprocess
import sys
from contextlib import contextmanager

from dhc_ros.system.processes import stop_child


@contextmanager
def node_with_peer(module: str, ros_args: list[str], peer_name: str, child_env: dict | None = None):
    """Run `python -m module --ros-args ROS_ARGS --log-level warn` and a peer node beside it.

    Both share a fresh ROS domain on localhost only (this process joins it too). Yields
    (child, node, executor): the child's Popen (stderr piped), the peer node and its executor,
    in a context of their own. On exit the child is stopped (SIGINT, then SIGKILL) and the
    peer torn down. `child_env` adds variables to the child's environment only.
    """
    from dhc_ros.system.ros_domain import isolate_dds

    env = dict(os.environ)
    isolate_dds(env)
    env.update(child_env or {})
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = env['ROS_AUTOMATIC_DISCOVERY_RANGE']
    os.environ['ROS_DOMAIN_ID'] = env['ROS_DOMAIN_ID']
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    cmd = [sys.executable, '-m', module, '--ros-args', *ros_args, '--log-level', 'warn']
    child = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ctx = Context()
    node = executor = None
    try:
        rclpy.init(context=ctx)
        node = rclpy.create_node(peer_name, context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        yield child, node, executor
    finally:
        stop_child(child)
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
