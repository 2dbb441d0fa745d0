"""Several robots under namespaces (/robot1, /robot2, ...) on one DDS domain, no crosstalk.

Each robot is a ClosedLoop with its own namespace: its own sim_node, tracker_node and
controller_node (`-r __ns:=/robotK`; every topic and service of theirs is a relative name) and
its own RunMonitor. The loops share one DdsSession: one claimed domain, one executor for the
monitors and the recorder of the fleet's bag. Each sim_node simulates its own world with the
same wall; the robots do not see each other. fleet_options places robot k's start and goal
(core/fleet_layout.py) and gives its controller the wall's n and d for that goal.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.fleet_layout import DEFAULT_SPACING, fleet_layout
from dhc_ros.core.scenario import Scenario
from dhc_ros.system.closed_loop import ClosedLoop, DdsSession, LoopOptions, check_namespace

if TYPE_CHECKING:
    from dhc_ros.bag.run_recorder import RunRecorder

__all__ = ['Fleet', 'fleet_namespaces', 'fleet_options']


def fleet_namespaces(n: int) -> list[str]:
    """The namespaces of an n-robot fleet: /robot1 .. /robotN."""
    return [f'/robot{k + 1}' for k in range(n)]


def _mount(overrides: dict) -> CameraMount | None:
    values = overrides.get('camera_mount')
    return None if values is None else CameraMount.from_sequence(values)


def fleet_options(base: LoopOptions, n: int, spacing: float = DEFAULT_SPACING,
                  scenario: Scenario | None = None) -> list[LoopOptions]:
    """LoopOptions of n robots: base's overrides, plus each robot's namespace and task.

    Robot k (1-based) is /robotK with fleet_layout's k-th start and goal (sim_node start_pose,
    goal_pose), the controller's n and d of the wall at that goal (for the controller's
    camera_mount, if base sets one), and sim_node seed base + k - 1 (independent noise and
    frame drops). base itself is not changed.

    Raises:
        ValueError: from fleet_layout (n, spacing, a robot whose task the wall does not allow),
            or if base sets a namespace, start_pose or goal_pose (the layout sets those).
    """
    fixed = [f'sim {k}' for k in ('start_pose', 'goal_pose') if k in base.sim]
    if base.namespace:
        fixed.append('namespace')
    if fixed:
        raise ValueError(f'the fleet layout sets each robot\'s {", ".join(fixed)}; do not set them in base')
    layout = fleet_layout(n, spacing, scenario, mount=_mount(base.sim))
    ctrl_mount = _mount(base.controller)
    seed = int(base.sim.get('seed', 0))
    out = []
    for k, (ns, sc) in enumerate(zip(fleet_namespaces(n), layout, strict=True)):
        opts = copy.deepcopy(base)
        opts.namespace = ns
        opts.sim.update(start_pose=list(sc.start), goal_pose=list(sc.goal), seed=seed + k)
        nrm, d = sc.goal_normal(ctrl_mount)
        opts.controller.update(n=[float(v) for v in nrm], d=float(d))
        out.append(opts)
    return out


class Fleet:
    """Robots (one LoopOptions each, distinct namespaces) on one claimed DDS domain.

    Logs go to log_dir/robotK/; with a bag_path, one bag holds every robot's run topics under
    its namespace. The run (run_to_goal) lasts until every robot has arrived, the longest t_max
    of the robots, or a node dying.
    """

    def __init__(self, robots: Sequence[LoopOptions], log_dir: str | os.PathLike | None = None,
                 bag_path: str | os.PathLike | None = None):
        if not robots:
            raise ValueError('a fleet needs at least one robot')
        namespaces = [check_namespace(o.namespace) for o in robots]
        seen: set[str] = set()
        for ns in namespaces:
            if ns in seen:
                raise ValueError(f'two robots share the namespace {ns or "/"!r}: their topics would '
                                 'cross (give each its own, e.g. /robot1, /robot2)')
            seen.add(ns)
        self.namespaces = namespaces
        self.t_max = max(o.t_max for o in robots)
        self._bag_path = None if bag_path is None else Path(bag_path)
        self.recorder: RunRecorder | None = None
        self.session = DdsSession()
        self.domain_id = self.session.domain_id

        def logs(ns: str) -> Path | None:
            return None if log_dir is None else Path(log_dir) / (ns.strip('/').replace('/', '_') or 'root')

        self.loops = [ClosedLoop(o, log_dir=logs(ns), session=self.session)
                      for o, ns in zip(robots, namespaces, strict=True)]
        self._entered: list[ClosedLoop] = []

    def __enter__(self) -> Fleet:
        self.session.__enter__()
        try:
            if self._bag_path is not None:
                # Before the nodes, as ClosedLoop's own recorder (it then hears them appear).
                from dhc_ros.bag.run_recorder import RunRecorder

                self.recorder = RunRecorder(self.session.context, self.session.executor,
                                            self._bag_path, namespaces=self.namespaces)
            for loop in self.loops:
                loop.__enter__()
                self._entered.append(loop)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        try:
            for loop in reversed(self._entered):
                loop.__exit__(None, None, None)
            self._entered.clear()
            if self.recorder is not None:
                self.recorder.close()
        finally:
            self.session.__exit__(*exc)

    def spin_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Process every robot's callbacks until predicate() or timeout; returns predicate()."""
        return self.session.spin_until(predicate, timeout)

    def drain(self, max_seconds: float = 2.0) -> bool:
        """Run callbacks until none is ready (DdsSession.drain)."""
        return self.session.drain(max_seconds)

    def restart(self, timeout: float = 10.0) -> None:
        """Every robot back at its start pose, its clock and record started again (ClosedLoop.restart).

        All resets first, then one drain and every record cleared at once: a robot's record
        then starts with the bag's (armed right after), not a reset or two earlier.
        """
        for loop in self.loops:
            loop.reset_vehicle(timeout)
        self.drain()
        for loop in self.loops:
            loop.clear_record()

    def dead(self) -> dict[str, list[str]]:
        """Namespace -> names of that robot's started processes that have exited (only robots with some)."""
        dead = {ns or '/': loop.dead() for ns, loop in zip(self.namespaces, self.loops, strict=True)}
        return {ns: names for ns, names in dead.items() if names}

    def arrived(self) -> bool:
        """Whether every robot has arrived (each counts from its first arrival on)."""
        return all([loop.note_arrival() for loop in self.loops])

    def run_to_goal(self, on_tick: Callable[[Fleet], None] | None = None, tick: float = 1.0) -> bool:
        """Spin until every robot arrived, t_max, or a node dying; returns whether all arrived."""
        return self.session.run_until(self.arrived, self.dead, self.t_max,
                                      None if on_tick is None else lambda: on_tick(self), tick)

    def summary(self) -> dict:
        """Figures of the run so far, one entry per robot (ClosedLoop.summary), JSON-ready."""
        robots = []
        for ns, loop in zip(self.namespaces, self.loops, strict=True):
            robots.append({'namespace': ns or '/', **loop.summary(loop.t_arrived is not None)})
        return {'reached': all(r['reached'] for r in robots), 'domain_id': self.domain_id,
                'robots': robots}
