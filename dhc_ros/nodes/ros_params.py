"""A node's ParamTable on rclpy: descriptors, settings read once, checked on every change."""

from __future__ import annotations

from collections.abc import Callable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node

from dhc_ros.nodes.stop_signals import catch_stop_signals, restore_signals
from dhc_ros.params.table import Param, ParamTable
from dhc_ros.params.unknown import unknown_parameter_warnings

__all__ = ['NodeParameters', 'descriptor', 'run_node']


def descriptor(p: Param) -> ParameterDescriptor:
    """The rclpy descriptor of one table entry: description, read-only, range of a scalar.

    rclpy applies ranges to scalars only; an array's length and element bounds, and a string's
    choices, go into additional_constraints and are enforced by ParamTable.validate.
    """
    desc = ParameterDescriptor(description=p.description, read_only=p.read_only,
                               additional_constraints=p.constraints())
    if not p.is_array and (p.low is not None or p.high is not None):
        if p.type == 'double':
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(-1e300 if p.low is None else p.low),
                to_value=float(1e300 if p.high is None else p.high), step=0.0)]
        elif p.type == 'integer':
            desc.integer_range = [IntegerRange(
                from_value=int(-(2**62) if p.low is None else p.low),
                to_value=int(2**62 if p.high is None else p.high), step=int(p.step))]
    return desc


class NodeParameters:
    """Declares a node's table, builds its settings and keeps them current.

    `build` turns a complete name -> value mapping into the node's settings (raising
    ValueError naming the parameter); it runs at start (a refusal stops the node) and on every
    proposed change (a refusal is the parameter service's reason). `check` may refuse settings
    that are valid on their own but not in the node's state (a goal image that the new
    tracker parameters would refuse). `on_change(old, new)` runs after a change is accepted.

    Attributes:
        settings: the current settings.
    """

    def __init__(self, node: Node, table: ParamTable, build: Callable, *,
                 on_change: Callable | None = None, check: Callable | None = None):
        self._node, self._table, self._build = node, table, build
        self._on_change, self._check = on_change, check
        # rcl ignores overrides that no declaration takes: name the ones no dhc_ros node declares.
        given = getattr(node, '_parameter_overrides', {})  # rclpy's, from the files and -p
        for warning in unknown_parameter_warnings(node.get_fully_qualified_name(), given):
            node.get_logger().warning(warning)
        for p in table.params:
            node.declare_parameter(p.name, list(p.default) if p.is_array else p.default, descriptor(p))
        self.settings = build(self.values())
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._on_set_done)

    def values(self) -> dict:
        """Current values of the table's parameters."""
        return {n: self._node.get_parameter(n).value for n in self._table.names}

    def _on_set(self, params) -> SetParametersResult:
        candidate = self.values()
        candidate.update({p.name: p.value for p in params if p.name in candidate})
        try:
            new = self._build(candidate)
            if self._check is not None:
                self._check(new)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_set_done(self, params) -> None:
        old, self.settings = self.settings, self._build(self.values())
        if self._on_change is not None:
            self._on_change(old, self.settings)
        self._node.get_logger().info(
            'parameters updated: ' + ', '.join(f'{p.name}={p.value}' for p in params))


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
