"""A node's ParamTable on rclpy: descriptors, settings read once, checked on every change.

Also how a node starts: `run_node` (a node executable's main), and for the managed (lifecycle)
nodes `autostart` (configure and activate at start unless the `autostart` parameter is false)
and `CreatedInterfaces` (what a configure created, for cleanup to destroy).
"""

from __future__ import annotations

from collections.abc import Callable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.lifecycle import LifecyclePublisher, TransitionCallbackReturn
from rclpy.node import Node

from dhc_ros.nodes.stop_signals import catch_stop_signals, restore_signals
from dhc_ros.params.table import Param, ParamTable
from dhc_ros.params.unknown import unknown_parameter_warnings

__all__ = ['EXECUTOR_ENV', 'CreatedInterfaces', 'NodeParameters', 'autostart', 'descriptor',
           'executor_choice', 'make_executor', 'run_node']

# Which rclpy executor a node executable spins: 'events' (rclpy's EventsExecutor, the default
# where rclpy has it) or 'single' (SingleThreadedExecutor).
EXECUTOR_ENV = 'DHC_ROS_EXECUTOR'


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

    A lifecycle node declares at construction and builds at configure: with build_now False
    the settings are None until `configure()` builds them (raising ValueError as at start), and
    `cleanup()` drops them again. A change while there are none is validated all the same, and
    applied by the next configure (on_change does not run).

    Attributes:
        settings: the current settings (None while a lifecycle node is unconfigured).
    """

    def __init__(self, node: Node, table: ParamTable, build: Callable, *,
                 on_change: Callable | None = None, check: Callable | None = None,
                 build_now: bool = True):
        self._node, self._table, self._build = node, table, build
        self._on_change, self._check = on_change, check
        # rcl ignores overrides that no declaration takes: name the ones no dhc_ros node declares.
        given = getattr(node, '_parameter_overrides', {})  # rclpy's, from the files and -p
        for warning in unknown_parameter_warnings(node.get_fully_qualified_name(), given):
            node.get_logger().warning(warning)
        for p in table.params:
            node.declare_parameter(p.name, list(p.default) if p.is_array else p.default, descriptor(p))
        self.settings = build(self.values()) if build_now else None
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._on_set_done)

    def configure(self):
        """Build the settings from the current values and keep them; ValueError names the parameter."""
        self.settings = self._build(self.values())
        return self.settings

    def cleanup(self) -> None:
        """Drop the settings (a lifecycle cleanup): the next configure reads the parameters again."""
        self.settings = None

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
        changed = ', '.join(f'{p.name}={p.value}' for p in params)
        if self.settings is None:  # unconfigured: configure reads them
            self._node.get_logger().info(f'parameters updated (taken at configure): {changed}')
            return
        old, self.settings = self.settings, self._build(self.values())
        if self._on_change is not None:
            self._on_change(old, self.settings)
        self._node.get_logger().info(f'parameters updated: {changed}')


_KINDS = ('publisher', 'subscription', 'service', 'client', 'timer')


class CreatedInterfaces:
    """The publishers, subscriptions, services, clients and timers a node creates in a `with` block.

    A lifecycle node's configure creates its interfaces inside `with interfaces:`; cleanup,
    shutdown and error call `destroy()`, which destroys exactly those (lifecycle publishers as
    such), newest first, and nothing the node had before (its parameter and lifecycle services).
    """

    def __init__(self, node: Node):
        self._node = node
        self._created: list[tuple[str, object]] = []
        self._before: dict[str, set[int]] = {}

    def __enter__(self) -> CreatedInterfaces:
        self._before = {kind: {id(e) for e in getattr(self._node, kind + 's')} for kind in _KINDS}
        return self

    def __exit__(self, *exc) -> bool:
        for kind in _KINDS:
            self._created += [(kind, e) for e in getattr(self._node, kind + 's')
                              if id(e) not in self._before[kind]]
        return False

    def __len__(self) -> int:
        return len(self._created)

    def destroy(self) -> None:
        """Destroy every recorded interface (newest first); a second call does nothing."""
        node, created, self._created = self._node, self._created, []
        for kind, entity in reversed(created):
            if isinstance(entity, LifecyclePublisher):
                node.destroy_lifecycle_publisher(entity)
            else:
                getattr(node, f'destroy_{kind}')(entity)


def autostart(node) -> None:
    """At the end of a managed node's constructor: configure and activate unless `autostart` is false.

    A refused configure raises what refused it (the node's `configure_error`, a ValueError or
    OSError naming the parameter or file) after destroying the node, so that run_node prints it
    and exits 1, as before the nodes were managed. autostart false leaves the node unconfigured
    for a lifecycle manager (nav2's lifecycle_manager, `ros2 lifecycle set`).
    """
    if not node.get_parameter('autostart').value:
        node.get_logger().info('autostart false: unconfigured until a lifecycle manager configures '
                               'and activates it (ros2 lifecycle set <node> configure, activate)')
        return
    if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
        error = getattr(node, 'configure_error', None) or RuntimeError(
            f'{node.get_name()}: configure failed (see the log)')
        node.destroy_node()  # the caller never gets the node to destroy
        raise error
    if node.trigger_activate() != TransitionCallbackReturn.SUCCESS:
        node.destroy_node()
        raise RuntimeError(f'{node.get_name()}: activate failed (see the log)')


def executor_choice(environ=None) -> str:
    """'events' or 'single' from DHC_ROS_EXECUTOR (unset or empty: events); ValueError otherwise."""
    import os

    choice = (os.environ if environ is None else environ).get(EXECUTOR_ENV) or 'events'
    if choice not in ('events', 'single'):
        raise ValueError(f'{EXECUTOR_ENV}={choice!r}: expected events or single')
    return choice


def make_executor(environ=None):
    """The executor a node executable spins: EventsExecutor unless DHC_ROS_EXECUTOR=single.

    rclpy's SingleThreadedExecutor rebuilds a wait set and walks every entity in Python for each
    event: at 30 images, 30 camera_infos and 20-30 homographies a second that was most of the
    two nodes' CPU (docs/performance.md). The EventsExecutor (rclpy.experimental, in Jazzy's
    rclpy since 7.1.4) queues events in C++ and calls back directly. Where rclpy lacks it, or with
    DHC_ROS_EXECUTOR=single, the SingleThreadedExecutor; any other value is an error naming it.
    """
    import io

    from rclpy.executors import SingleThreadedExecutor

    if executor_choice(environ) == 'events':
        try:
            from rclpy.experimental.events_executor import EventsExecutor

            return EventsExecutor()
        except ImportError:
            pass
        except io.UnsupportedOperation:
            pass  # it enables faulthandler on sys.stderr, which needs a file descriptor (not so in pytest)
    return SingleThreadedExecutor()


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
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    try:
        executor_choice()  # a bad DHC_ROS_EXECUTOR is refused before anything starts
    except ValueError as exc:
        print(f'{node_class.NODE_NAME}: cannot start: {exc}', file=sys.stderr)
        return 1
    stop = threading.Event()
    previous = catch_stop_signals(stop)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = make_executor()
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
