"""Parameter declaration helpers shared by the nodes (descriptors with ranges, read once)."""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

__all__ = ['declare', 'proposed_values', 'run_node', 'values']


def declare(node: Node, name: str, default, description: str, *, low=None, high=None,
            read_only: bool = False, choices=None):
    """Declare one parameter with a descriptor (description, range, read-only).

    A float range is [low, high] with step 0 (continuous); an int range likewise. `choices`
    is appended to the description for string parameters (validated by the node).
    """
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if choices:
        desc.additional_constraints = 'one of: ' + ', '.join(choices)
    if low is not None or high is not None:
        if isinstance(default, bool):
            raise ValueError(f'{name}: a bool parameter has no range')
        if isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(-1e300 if low is None else low),
                to_value=float(1e300 if high is None else high), step=0.0)]
        elif isinstance(default, int):
            desc.integer_range = [IntegerRange(
                from_value=int(-(2**62) if low is None else low),
                to_value=int(2**62 if high is None else high), step=1)]
    return node.declare_parameter(name, default, desc)


def values(node: Node, names) -> dict:
    """Current values of the named parameters, as plain Python values."""
    return {n: node.get_parameter(n).value for n in names}


def proposed_values(node: Node, names, params) -> dict:
    """The named parameters' values as they would be after `params` (an on-set callback's list)."""
    out = values(node, names)
    for p in params:
        if p.name in out:
            out[p.name] = p.value
    return out


def run_node(node_class, args=None) -> int:
    """main() of a node executable: spin until Ctrl-C, SIGTERM or shutdown; 1 if it cannot start.

    A bad parameter or input file at start (ValueError, OSError, ParameterException from the
    constructor) is printed naming the node and the problem, and the exit status is 1.

    SIGINT and SIGTERM only set a flag that the spin loop checks at least every 0.1 s, and the
    node is then destroyed and rclpy shut down in this thread, in that order. rclpy's own
    handlers shut the context down from their signal thread and then raise KeyboardInterrupt
    wherever the main thread happens to be: a Ctrl-C just after start-up could then kill the
    process with the signal (the interrupt escaping destroy_node) or crash it (destroying the
    node while the context went away underneath), about once in ten tries here.
    """
    import sys
    import threading

    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from dhc_ros.stop_signals import catch_stop_signals, restore_signals

    stop = threading.Event()
    previous = catch_stop_signals(stop)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = SingleThreadedExecutor()
    try:
        node = node_class()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:
        pass
    except (ValueError, OSError, ParameterException) as exc:
        print(f'{node_class.NODE_NAME}: cannot start: {exc}', file=sys.stderr)
        return 1
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        restore_signals(previous)
    return 0
