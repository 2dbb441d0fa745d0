"""The closed loop through DDS: sim_node, tracker_node and controller_node as three processes.

`dhc demo`, `dhc bench loop` and the integration tests all go through ClosedLoop: it starts
the installed executables with config/*.yaml (plus overrides), watches the run with a
RunMonitor, records it with a bag.run_recorder.RunRecorder when given a bag path, and stops
every process on exit, also on Ctrl-C.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from dhc_ros.core.paper import L_E
from dhc_ros.nodes.stop_signals import catch_stop_signals, restore_signals
from dhc_ros.params.package_files import config_file
from dhc_ros.system.processes import NodeProcesses
from dhc_ros.system.ros_domain import isolate_dds

if TYPE_CHECKING:
    from dhc_ros.bag.run_recorder import RunRecorder

NODES = ('sim_node', 'tracker_node', 'controller_node')


@dataclass(frozen=True)
class Placement:
    """Where one node process runs: an argv prefix for another host, and its DDS settings.

    prefix: e.g. `ip netns exec NS` (netns.TestHosts.exec_prefix); empty: this host.
    env: variables for that process alone, e.g. FASTRTPS_DEFAULT_PROFILES_FILE of its host.
    """

    prefix: tuple[str, ...] = ()
    env: dict = field(default_factory=dict)


@dataclass
class LoopOptions:
    """Scenario and settings of one run; overrides are -p values on top of config/*.yaml."""

    t_max: float = 120.0
    tolerance: float = L_E
    sim: dict = field(default_factory=dict)
    tracker: dict = field(default_factory=dict)
    controller: dict = field(default_factory=dict)
    namespace: str = ''  # the robot's ROS namespace ('/robot1'); '' = the root, no remapping
    record_topics: tuple[str, ...] = ()  # recorded in the bag besides RUN_TOPICS (e.g. /route/status)


def drain_executor(executor, max_seconds: float = 2.0) -> bool:
    """Run the executor's callbacks until none is ready; False if they kept coming for max_seconds.

    rclpy's wait_for_ready_callbacks(timeout_sec=0) yields one round, one callback per ready
    entity (so one message per subscription), and then raises TimeoutException even if
    messages are still queued: a subscription with a backlog needs as many rounds as it has
    messages. So rounds go on until one finds nothing ready.
    """
    from rclpy.executors import ShutdownException, TimeoutException

    end = time.monotonic() + max_seconds
    handled = True
    while handled:
        handled = False
        while True:  # one round
            if time.monotonic() >= end:
                return False
            try:
                handler, _entity, _node = executor.wait_for_ready_callbacks(timeout_sec=0.0)
            except TimeoutException:
                break
            except ShutdownException:
                return False
            handler()
            if (exc := handler.exception()) is not None:
                raise exc
            handled = True
    return True


class DdsSession:
    """A claimed DDS domain, an rclpy context on it and one executor, in this process.

    One ClosedLoop has its own; a Fleet's loops share one (one domain, one executor for every
    robot's monitor). SIGINT, SIGTERM and SIGHUP unwind like Ctrl-C while it is open.
    """

    def __init__(self, dds_env: dict | None = None):
        """Claim a domain id; DDS on localhost unless dds_env says otherwise.

        dds_env: DDS variables for this process and every node instead of localhost-only
        discovery (e.g. a Fast DDS profile with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT, so
        that the profile alone decides).
        """
        self.env = dict(os.environ)
        self.domain_id = isolate_dds(self.env)
        self.env.update(dds_env or {})
        # This process joins the same domain as its children, with the same discovery (rclpy
        # and Fast DDS read the environment).
        for var in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', *(dds_env or {})):
            os.environ[var] = self.env[var]
        self.context = None
        self.executor = None
        self._old_handlers: dict = {}
        self._stop = threading.Event()  # set by SIGINT, SIGTERM, SIGHUP

    def __enter__(self) -> DdsSession:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        # SIGTERM (and SIGHUP) must unwind like Ctrl-C, or the node processes, which live in
        # their own sessions, would outlive this one. The handlers only note the signal; the
        # spin loops raise KeyboardInterrupt between callbacks (spin_once).
        self._stop.clear()
        self._old_handlers = catch_stop_signals(self._stop, (signal.SIGINT, signal.SIGTERM, signal.SIGHUP))
        self.context = Context()
        # No rclpy signal handlers for this context: the ones above are the process's.
        rclpy.init(context=self.context, domain_id=self.domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.executor = SingleThreadedExecutor(context=self.context)
        return self

    def __exit__(self, *exc) -> None:
        import rclpy

        if self.executor is not None:
            self.executor.shutdown()
        if self.context is not None:
            rclpy.try_shutdown(context=self.context)
        restore_signals(self._old_handlers)

    def spin_once(self, timeout: float) -> None:
        """One callback (or timeout); then KeyboardInterrupt if a stop signal came meanwhile."""
        self.executor.spin_once(timeout_sec=timeout)
        if self._stop.is_set():
            self._stop.clear()
            raise KeyboardInterrupt('stop signal')

    def spin(self, seconds: float) -> None:
        """Process callbacks for this long."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.spin_once(min(0.02, max(0.0, end - time.monotonic())))

    def spin_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Process callbacks until predicate() or timeout; returns predicate()."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.spin_once(0.02)
        return bool(predicate())

    def run_until(self, done: Callable[[], bool], failed: Callable[[], object], t_max: float,
                  on_tick: Callable[[], None] | None = None, tick: float = 1.0) -> bool:
        """Spin until done(), until failed() is true (a node died), or for t_max s; returns done().

        on_tick is called every `tick` seconds (the progress lines).
        """
        t_end = time.monotonic() + t_max
        next_tick = time.monotonic()
        while time.monotonic() < t_end:
            if done():
                return True
            if failed():
                return False
            self.spin_once(0.02)
            if on_tick is not None and time.monotonic() >= next_tick:
                on_tick()
                next_tick += tick
        return done()

    def drain(self, max_seconds: float = 2.0) -> bool:
        """Run callbacks until none is ready: the messages received so far, in all nodes.

        One executor serves the monitors and the recorder one callback at a time, so at any
        moment one of them may still have messages queued that another has taken. Draining
        before the run's clock starts and before its figures are taken makes all see the same
        messages. Returns False if messages kept coming for max_seconds.
        """
        return drain_executor(self.executor, max_seconds)


def check_namespace(namespace: str) -> str:
    """A robot's ROS namespace: '' (the root, no remapping) or an absolute name like '/robot1'.

    Raises:
        ValueError: naming the namespace and the ROS naming rule it breaks.
    """
    from rclpy.exceptions import InvalidNamespaceException
    from rclpy.validate_namespace import validate_namespace

    if not isinstance(namespace, str):
        raise ValueError(f'a namespace is a string like /robot1, got {namespace!r}')
    if namespace in ('', '/'):
        return ''
    try:
        validate_namespace(namespace)
    except InvalidNamespaceException as exc:
        raise ValueError(f'namespace {namespace!r} is not a valid ROS namespace: {exc}') from None
    return namespace


class ClosedLoop:
    """Three node processes and a monitor in this process, on a private DDS domain.

    With opts.namespace ('/robot1') the nodes and the monitor live under that namespace. With
    a session, the loop joins that session's domain and executor (a Fleet's) instead of
    claiming its own; the session is then opened and closed by its owner.
    """

    def __init__(self, opts: LoopOptions, log_dir: str | os.PathLike | None = None,
                 bag_path: str | os.PathLike | None = None, dds_env: dict | None = None,
                 placement: dict[str, Placement] | None = None, session: DdsSession | None = None):
        """The loop of opts; DDS on localhost unless dds_env says otherwise (DdsSession).

        placement: per node, where it runs. session: a shared one (whose DDS settings then
        hold; dds_env is refused with it).
        """
        unknown = set(placement or {}) - set(NODES)
        if unknown:
            raise ValueError(f'placement names unknown nodes {sorted(unknown)}; nodes are {NODES}')
        if session is not None and dds_env:
            raise ValueError('dds_env goes to the shared session (DdsSession(dds_env)), not to one loop')
        self.opts = opts
        self.namespace = check_namespace(opts.namespace)
        self._bag_path = None if bag_path is None else Path(bag_path)
        self.recorder: RunRecorder | None = None
        self.placement = dict(placement or {})
        self._own_session = session is None
        self.session = DdsSession(dds_env) if session is None else session
        self.env = self.session.env
        self.domain_id = self.session.domain_id
        self.procs = NodeProcesses(self.env, log_dir)
        self.monitor = None
        self.t_start = None
        # The monitor's time when the last reset was asked for: the base was at its start pose at
        # some moment after it (None: no reset yet).
        self.t_reset = None
        self.t_arrived = None  # set by note_arrival (a Fleet's loops)
        self.exit_codes: dict[str, int | None] = {}
        self._param_clients: dict = {}

    @property
    def context(self):
        """The rclpy context of the session (None before __enter__)."""
        return self.session.context

    @property
    def executor(self):
        """The session's executor, which spins this loop's monitor (None before __enter__)."""
        return self.session.executor

    def __enter__(self) -> ClosedLoop:
        from dhc_ros.system.run_monitor import RunMonitor

        if self._own_session:
            self.session.__enter__()
        try:
            stamped = bool(self.opts.controller.get('use_stamped_cmd_vel', False))
            self.monitor = RunMonitor(stamped_cmd=stamped, context=self.context,
                                      namespace=self.namespace or None)
            self.executor.add_node(self.monitor)
            if self._bag_path is not None:
                # Before the nodes: the recorder then knows the graph when their publishers
                # appear, and subscribes before the first homography and command.
                from dhc_ros.bag.run_recorder import RunRecorder

                self.recorder = RunRecorder(self.context, self.executor, self._bag_path,
                                            namespaces=(self.namespace,),
                                            extra_topics=self.opts.record_topics)
            for name in NODES:
                self.start(name)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        self.t_start = self.monitor.now()
        return self

    def start(self, name: str) -> None:
        """(Re)start one node with its config file and overrides."""
        overrides = {'sim_node': self.opts.sim, 'tracker_node': self.opts.tracker,
                     'controller_node': self.opts.controller}[name]
        where = self.placement.get(name, Placement())
        self.procs.start(name, [config_file(name.replace('_node', '') + '.yaml')], overrides,
                         prefix=list(where.prefix), env=where.env, namespace=self.namespace)

    def __exit__(self, *exc) -> None:
        self.exit_codes = self.procs.stop_all()
        if self.recorder is not None:
            self.recorder.close()  # idempotent: the bag is complete under its name, or absent
        if self.monitor is not None:
            if self.executor is not None:
                self.executor.remove_node(self.monitor)
            self.monitor.destroy_node()
        if self._own_session:
            self.session.__exit__(*exc)

    def spin(self, seconds: float) -> None:
        """Process callbacks for this long (every node of the session)."""
        self.session.spin(seconds)

    def drain(self, max_seconds: float = 2.0) -> bool:
        """Run callbacks until none is ready (DdsSession.drain)."""
        return self.session.drain(max_seconds)

    def spin_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Process callbacks until predicate() or timeout; returns predicate()."""
        return self.session.spin_until(predicate, timeout)

    def set_parameters(self, node: str, values: dict, timeout: float = 5.0) -> None:
        """Set parameters of a running node through its parameter service; raises on refusal."""
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient

        if node not in self._param_clients:
            self._param_clients[node] = AsyncParameterClient(self.monitor, node)
        client = self._param_clients[node]
        if not self.spin_until(client.services_are_ready, timeout):
            raise TimeoutError(f'parameter services of {node} not available')
        future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        if not self.spin_until(future.done, timeout):
            raise TimeoutError(f'setting {values} on {node} timed out')
        refused = [r.reason for r in future.result().results if not r.successful]
        if refused:
            raise ValueError(f'{node} refused {values}: {refused}')

    def arrived(self) -> bool:
        """Ground truth within tolerance and the controller's own (image-space) goal test true."""
        return self.monitor.distance() < self.opts.tolerance and self.monitor.rec.goal_reached

    def note_arrival(self) -> bool:
        """arrived(), remembering when it first was (the summary's time_s then ends there)."""
        if self.t_arrived is None and self.arrived():
            self.t_arrived = self.monitor.now()
        return self.t_arrived is not None

    def dead(self) -> list[str]:
        """Names of started processes that have exited."""
        return [n for n in self.procs.procs if not self.procs.alive(n)]

    def restart(self, timeout: float = 10.0) -> None:
        """Put the vehicle back at its start pose and start the run's clock and record again.

        Uses sim_node's reset service; the ground-truth poses, commands and tracker history
        collected so far are dropped.

        Raises:
            TimeoutError: if the service is not there or does not answer within timeout.
            RuntimeError: if it refuses.
        """
        self.reset_vehicle(timeout)
        self.drain()  # what came before the reset goes to both the monitor and the recorder
        self.clear_record()

    def reset_vehicle(self, timeout: float = 10.0) -> None:
        """Call sim_node's reset service (restart's first half; raises as restart)."""
        from std_srvs.srv import Trigger

        client = self.monitor.create_client(Trigger, 'reset')
        try:
            if not self.spin_until(client.service_is_ready, timeout):
                raise TimeoutError(f'sim_node reset service not available{self._where()}')
            asked = self.monitor.now()
            future = client.call_async(Trigger.Request())
            if not self.spin_until(future.done, timeout):
                raise TimeoutError(f'sim_node reset did not answer{self._where()}')
            if not future.result().success:
                raise RuntimeError(f'sim_node{self._where()} refused the reset: {future.result().message}')
            self.t_reset = asked
        finally:
            self.monitor.destroy_client(client)

    def clear_record(self) -> None:
        """Drop what the monitor collected and start the run's clock (restart's second half)."""
        rec = self.monitor.rec
        rec.poses.clear()
        rec.cmds.clear()
        rec.tracker_history.clear()
        self.t_start = self.monitor.now()
        self.t_arrived = None

    def _where(self) -> str:
        return f' in {self.namespace}' if self.namespace else ''

    def run_to_goal(self, on_tick: Callable[[ClosedLoop], None] | None = None,
                    tick: float = 1.0) -> bool:
        """Spin until arrival, the time limit, or a node dying; returns whether it arrived."""
        return self.session.run_until(self.arrived, self.dead, self.opts.t_max,
                                      None if on_tick is None else lambda: on_tick(self), tick)

    def summary(self, reached: bool) -> dict:
        """Figures of the run so far, JSON-ready."""
        m = self.monitor
        err = m.error()
        tr, ct = m.rec.tracker, m.rec.controller
        t_end = m.now() if self.t_arrived is None else self.t_arrived
        poses = np.array([p[1:] for p in m.rec.poses]) if m.rec.poses else np.zeros((0, 3))
        return {
            'reached': bool(reached),
            'time_s': round(t_end - (self.t_start or 0.0), 3),
            'final_error': None if err is None else {'x': float(err[0]), 'y': float(err[1]),
                                                     'psi': float(err[2])},
            'final_distance': None if err is None else float(np.linalg.norm(err)),
            'tolerance': self.opts.tolerance,
            'goal': m.rec.goal,
            'start': None if not len(poses) else poses[0].tolist(),
            'odom_messages': len(m.rec.poses),
            'commands': len(m.rec.cmds),
            'max_command': (np.abs(np.array([c[1:] for c in m.rec.cmds])).max(axis=0).tolist()
                            if m.rec.cmds else None),
            'tracker_status': tr,
            'controller_status': ct,
            'domain_id': self.domain_id,
            'dead_processes': self.dead(),
        }


def progress_line(loop: ClosedLoop) -> str:
    """One line of progress: time, distance and heading error, tracker state, last command."""
    m = loop.monitor
    e = m.error()
    t = m.now() - (loop.t_start or 0.0)
    if e is None:
        return f't={t:6.1f}s  waiting for ground truth...'
    tr = m.rec.tracker
    cmd = m.rec.cmds[-1][1:] if m.rec.cmds else (math.nan,) * 3
    return (f't={t:6.1f}s  dist={math.hypot(e[0], e[1]):6.3f} m  dpsi={math.degrees(e[2]):+7.2f} deg  '
            f'tracker={tr.get("state", "?"):<8} inliers={tr.get("inliers", "?"):>4}  '
            f'cmd=({cmd[0]:+.2f}, {cmd[1]:+.2f}, {cmd[2]:+.2f})  goal_reached={m.rec.goal_reached}')
