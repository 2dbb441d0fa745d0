"""One repeat of a taught route through the three node processes, measured from ground truth.

sim_node renders the route's world, tracker_node repeats the route (goal_source route, forwards
or reversed) and controller_node drives with each key's plane (the tag every homography
carries). The run ends when the base is within the loop's tolerance of the last key's pose
(ground truth) and the controller reports goal_reached on that key, or at the time limit.
`dhc demo --route` and `dhc experiments route` run it; docs/route.md gives the figures' meaning.

Figures (`summary`): the final error against the last key's taught pose; the deviation of the
repeated path (ground truth x, y) from the taught path (the polyline through the keys' poses,
which is the path a teach drove when it ran straight between keys, as `dhc route teach` does);
time; the keys passed in order; and the route events tracker_node logged (route/status).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dhc_ros.params import controller_params
from dhc_ros.system.closed_loop import ClosedLoop, LoopOptions

__all__ = ['GOAL_DISTANCE', 'ROUTE_STATUS', 'RouteRun', 'keys_passed', 'path_deviation', 'route_loop_options',
           'started_at']

# m: the distance from the last key at which the controller's goal test may pass (its
# goal_tolerance is set to GOAL_DISTANCE / d of that key, unless set otherwise).
GOAL_DISTANCE = 0.015
ROUTE_STATUS = '/route/status'


def path_deviation(points, polyline) -> np.ndarray:
    """Distance (m) of each point (N, 2) from a polyline (M, 2) (segments between its vertices)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    v = np.asarray(polyline, dtype=float).reshape(-1, 2)
    if len(v) == 1:
        return np.linalg.norm(p - v[0], axis=1)
    a, b = v[:-1], v[1:]
    ab = b - a
    length2 = np.maximum((ab ** 2).sum(axis=1), 1e-18)  # a turn in place is a zero-length segment
    s = np.clip(((p[:, None, :] - a[None]) * ab[None]).sum(axis=2) / length2[None], 0.0, 1.0)
    nearest = a[None] + s[..., None] * ab[None]
    return np.linalg.norm(p[:, None, :] - nearest, axis=2).min(axis=1)


def keys_passed(events) -> list[int]:
    """The keys tracker_node reported passed, in order, from RouteRun.summary()['route']['events']."""
    out = []
    for _, text in events:
        for m in text.split(' | '):
            if m.startswith('key ') and ' passed ' in m:
                out.append(int(m.split(' ')[1]))
    return out


def started_at(events) -> int | None:
    """The key tracker_node started the repeat at (the nearest tracked key), from the events."""
    for _, text in events:
        for m in text.split(' | '):
            if m.startswith('started at key '):
                return int(m.split(' ')[3])
    return None


def route_loop_options(route, folder: str | Path, world: str, start, reverse: bool = False,
                       base: LoopOptions | None = None) -> LoopOptions:
    """LoopOptions that repeat `route` (a loaded Route in `folder`) in `world` from `start`."""
    opts = base or LoopOptions()
    last = route.keys[route.order(reverse)[-1]]
    opts.sim.update(world_file=world, start_pose=[float(v) for v in start],
                    goal_pose=[float(v) for v in last.pose])
    # Started by RouteRun once its monitor hears route/status: the first hand-overs come within a
    # second of the first image, before DDS discovery would have matched the monitor.
    opts.tracker.update(goal_source='route', route_folder=str(folder), route_reverse=bool(reverse),
                        route_autostart=False)
    # At goal_reached the base is about goal_tolerance d from the last key (||H - I|| = |t| / d):
    # with a far wall the default tolerance would stop it centimetres short.
    default = controller_params.TABLE.defaults()['goal_tolerance']
    opts.controller.setdefault('goal_tolerance', min(default, GOAL_DISTANCE / last.d))
    opts.record_topics = (*opts.record_topics, ROUTE_STATUS)
    return opts


class RouteRun:
    """A ClosedLoop repeating a route, with the route's status and services on its monitor."""

    def __init__(self, route, opts: LoopOptions, log_dir=None, bag_path=None, reverse: bool = False):
        self.route = route
        self.reverse = bool(reverse)
        self.loop = ClosedLoop(opts, log_dir=log_dir, bag_path=bag_path)
        self.route_status: dict[str, str] = {}
        self.events: list[tuple[float, str]] = []  # (monitor time, route/status message on a change)
        self.started = False
        self._status_sub = None

    def __enter__(self) -> RouteRun:
        from diagnostic_msgs.msg import DiagnosticArray

        from dhc_ros.msgs.diagnostic_status import status_fields

        self.loop.__enter__()
        try:
            def on_status(msg) -> None:
                self.route_status = status_fields(msg)
                if self.route_status.get('event'):
                    self.events.append((self.loop.monitor.now(), self.route_status['event']))

            self._status_sub = self.loop.monitor.create_subscription(DiagnosticArray, 'route/status',
                                                                     on_status, 10)
        except BaseException:
            self.loop.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.loop.__exit__(*exc)

    def call(self, service: str, timeout: float = 10.0) -> str:
        """Call tracker_node's route/<service> (start, pause, stop); its message (RuntimeError if refused)."""
        from std_srvs.srv import Trigger

        client = self.loop.monitor.create_client(Trigger, f'route/{service}')
        try:
            if not self.loop.spin_until(client.service_is_ready, timeout):
                raise TimeoutError(f'tracker_node route/{service} not available')
            future = client.call_async(Trigger.Request())
            if not self.loop.spin_until(future.done, timeout):
                raise TimeoutError(f'tracker_node route/{service} did not answer')
            res = future.result()
            if not res.success:
                raise RuntimeError(f'route/{service} refused: {res.message}')
            return res.message
        finally:
            self.loop.monitor.destroy_client(client)

    def start(self, timeout: float = 30.0) -> None:
        """Start the repeat once route/status is heard (its events then all reach the record).

        The record and the run's clock start here (the base stood still until now: no homography).
        """
        if not self.loop.spin_until(lambda: self._status_sub.get_publisher_count() > 0, timeout):
            raise TimeoutError("tracker_node's route/status is not heard")
        self.loop.drain()
        self.loop.clear_record()
        self.events.clear()
        self.call('start')
        self.started = True

    def restart(self) -> None:
        """The base back at the start pose and the repeat from the nearest key again (the record too)."""
        if self.started:
            self.call('stop')
        self.loop.reset_vehicle()
        self.start()

    def run(self, on_tick: Callable[[ClosedLoop], None] | None = None) -> bool:
        """Start (if not yet), spin until the last key is reached, the time limit or a node dies.

        Returns whether the last key was reached.
        """
        if not self.started:
            self.start()
        return self.loop.run_to_goal(on_tick)

    def summary(self, reached: bool) -> dict:
        """The loop's summary plus the route's figures, JSON-ready."""
        out = self.loop.summary(reached)
        order = self.route.order(self.reverse)
        taught = np.array([self.route.keys[k].pose[:2] for k in order], dtype=float)
        poses = np.array([p[1:] for p in self.loop.monitor.rec.poses], dtype=float).reshape(-1, 3)
        dev = path_deviation(poses[:, :2], taught) if len(poses) else np.zeros(0)
        last = np.array(self.route.keys[order[-1]].pose, dtype=float)
        err = None
        if len(poses):
            e = poses[-1] - last
            e[2] = (e[2] + math.pi) % (2 * math.pi) - math.pi
            err = {'x': float(e[0]), 'y': float(e[1]), 'psi': float(e[2]),
                   'distance_m': float(math.hypot(e[0], e[1])), 'psi_deg': float(math.degrees(abs(e[2])))}
        length = float(np.linalg.norm(np.diff(taught, axis=0), axis=1).sum()) if len(taught) > 1 else 0.0
        out['route'] = {
            'folder': str(self.route.folder),
            'reverse': self.reverse,
            'keys': len(order),
            'length_m': round(length, 3),
            'keys_per_m': round(len(order) / length, 3) if length > 0 else None,
            'final_key_error': err,
            'path_deviation_rms_m': float(np.sqrt(np.mean(dev ** 2))) if dev.size else None,
            'path_deviation_max_m': float(dev.max()) if dev.size else None,
            'status': self.route_status,
            'events': [(round(t - (self.loop.t_start or 0.0), 3), m) for t, m in self.events],
        }
        return out
