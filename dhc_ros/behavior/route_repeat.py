"""The tracker's side of repeating a route: one goal per key, the key switches, the tag of each H.

ROS-free, like TrackerPipeline which owns it (tracker_node with `goal_source: route`, and `dhc
bag process` through the pipeline). Each key of the route is the goal of its own core Tracker
(built once, at configure: a switch costs no goal-feature detection), with the goal features
restricted to the key's plane region. Each frame goes to the current key's tracker; the
RouteFollower decides whether its H may drive the law, and when the next key takes over. Every
H that leaves carries a RouteTag (the key, whether it is the last, its n and d), so the
controller pairs each H with the plane of the key it was computed against, whatever the timing
of a switch (docs/route.md).

Start: the nearest trackable key. On the first frame after a start every key's tracker sees
the frame and the key with the smallest ||H - I||_F among those tracked becomes the current one
(no key tracked: the same search on the next frame). Lost for RESEARCH_AFTER seconds (the view
blocked, the base pushed), the same search runs again, at most once per RESEARCH_AFTER, and the
repeat goes on from the nearest key it finds: the current key alone might still be tracked
from far away (keys that see one wall) and pull the base back along the route. Pause
withholds every H (the controller's timeout ramps the base down within its limits); start
resumes. Stop forgets the position: the next start searches again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dhc_ros.behavior.route import Route
from dhc_ros.core.feature_tracker import Tracker
from dhc_ros.core.route_follower import FollowConfig, RouteFollower
from dhc_ros.core.tracker_gates import TrackResult
from dhc_ros.msgs.homography_msg import RouteTag

__all__ = ['RESEARCH_AFTER', 'RouteFrame', 'RouteRepeat']

# s lost before (and between) searches of every key for the nearest one.
RESEARCH_AFTER = 1.0


@dataclass(frozen=True)
class RouteFrame:
    """What the route made of one frame.

    Attributes:
        result: the current key's tracker result (None when no tracker ran: stopped or paused).
        tag: the RouteTag to publish H with; None when H is withheld.
        withheld: why an H was not published ('' when it was, or when there was none).
        events: what changed with this frame, for the log and the status ('started at key 3',
            'key 3 passed: key 4 takes over', ...).
    """

    result: TrackResult | None
    tag: RouteTag | None = None
    withheld: str = ''
    events: tuple[str, ...] = ()


class RouteRepeat:
    """A route being repeated: per-key trackers, the follower and its state.

    Args:
        route: the loaded route.
        trackers: one Tracker per key (route order), each with that key's goal set.
        cfg: the follower's switch tolerance and lost timeout.
        reverse: repeat the keys last to first (homing).
        start: start at once (the first frame searches the nearest key); False: idle until start().
    """

    def __init__(self, route: Route, trackers: list[Tracker], cfg: FollowConfig | None = None,
                 reverse: bool = False, start: bool = True):
        if len(trackers) != len(route.keys):
            raise ValueError(f'{len(trackers)} trackers for a route of {len(route.keys)} keys')
        self.route = route
        self.trackers = trackers
        self.reverse = bool(reverse)
        self.follower = RouteFollower(len(route.keys), cfg or FollowConfig(), self.reverse)
        self._searching = bool(start)
        self._tags = [RouteTag(k, False, key.n, key.d) for k, key in enumerate(route.keys)]
        last = self.follower.order[-1]
        self._tags[last] = RouteTag(last, True, route.keys[last].n, route.keys[last].d)
        self._last_state = self.state
        self._lost_since: float | None = None
        self._last_search: float | None = None

    # -- state ---------------------------------------------------------------------------
    @property
    def tracker(self) -> Tracker:
        """The current key's tracker (what the status describes)."""
        return self.trackers[self.follower.key]

    @property
    def state(self) -> str:
        """'searching' (started, no key found yet), or the follower's state."""
        return 'searching' if self._searching else self.follower.state

    @property
    def progress(self) -> tuple[int, int]:
        """(keys passed, keys in the repeat)."""
        return self.follower.position, len(self.follower.order)

    def fields(self) -> dict[str, str]:
        """The route's status fields (tracker/status and route/status)."""
        passed, total = self.progress
        return {'route_state': self.state, 'route_key': str(self.follower.key),
                'route_keys_passed': str(passed), 'route_keys': str(total),
                'route_reverse': str(self.reverse).lower(),
                'route_switches': str(len(self.follower.switches))}

    # -- commands (services) -------------------------------------------------------------
    def start(self) -> tuple[bool, str]:
        """Start (from the nearest key) or resume after a pause."""
        if self.follower.state == 'paused':
            self.follower.resume(None)
            return True, f'resumed at key {self.follower.key}'
        if self._searching or self.follower.state in ('following', 'lost'):
            return False, f'already {self.state}'
        self._searching = True
        return True, 'started: the next frame searches the nearest trackable key'

    def pause(self) -> tuple[bool, str]:
        if self.follower.state not in ('following', 'lost'):
            return False, f'nothing to pause: the route is {self.state}'
        self.follower.pause()
        return True, f'paused at key {self.follower.key}: no homography until start'

    def stop(self) -> tuple[bool, str]:
        if not self._searching and self.follower.state == 'idle':
            return False, 'already stopped'
        self._searching = False
        self.follower.stop()
        return True, 'stopped: the next start searches the nearest trackable key'

    # -- frames ----------------------------------------------------------------------------
    def process(self, gray: np.ndarray, t: float) -> RouteFrame:
        """One frame (processing size) at time t (s, the image's stamp)."""
        events: list[str] = []
        if self._searching:
            found = self._search(gray)
            if found is None:
                return RouteFrame(None, withheld='no key of the route is tracked in this image',
                                  events=self._state_events(events, t))
            key, result = found
            self._searching = False
            self.follower.start(key, t)
            events.append(f'started at key {key} (the nearest tracked key, ||H - I|| = '
                          f'{_error(result.H):.3f})')
        elif self.follower.state in ('idle', 'paused'):
            return RouteFrame(None, withheld=f'route {self.follower.state}',
                              events=self._state_events(events, t))
        elif self._search_due(t):
            self._last_search = t
            found = self._search(gray)
            if found is None:
                return RouteFrame(None, withheld='lost: no key of the route is tracked in this image',
                                  events=self._state_events(events, t))
            key, result = found
            self.follower.start(key, t)
            events.append(f'found again at key {key} (the nearest tracked key, ||H - I|| = '
                          f'{_error(result.H):.3f})')
        else:
            result = self.tracker.process(gray)
        key = self.follower.key
        if result.H is None:
            self.follower.on_tick(t)
            return RouteFrame(result, withheld='', events=self._state_events(events, t))
        step = self.follower.on_homography(key, result.H, t, self.route.keys[key].d)
        if not step.use:
            return RouteFrame(result, withheld=step.reason, events=self._state_events(events, t))
        if step.switched_to is not None:
            # The next key's tracks, if it had any, are from before: start it afresh.
            self.trackers[step.switched_to].reset()
            passed, total = self.progress
            events.append(f'key {key} passed (||H - I|| = {_error(result.H):.3f}): key {step.switched_to} '
                          f'takes over ({passed} of {total} passed)'
                          + (', the last' if self.follower.is_last else ''))
        return RouteFrame(result, self._tags[key], events=self._state_events(events, t))

    def on_tick(self, t: float) -> tuple[str, ...]:
        """Time passes without a frame (the heartbeat): the follower's lost timeout."""
        self.follower.on_tick(t)
        return self._state_events([], t)

    def _search_due(self, t: float) -> bool:
        """Lost for RESEARCH_AFTER, and no search within the last RESEARCH_AFTER."""
        if self.follower.state != 'lost' or self._lost_since is None or t - self._lost_since < RESEARCH_AFTER:
            return False
        return self._last_search is None or t - self._last_search >= RESEARCH_AFTER

    def _search(self, gray: np.ndarray) -> tuple[int, TrackResult] | None:
        results = {}
        for k in self.follower.order:
            self.trackers[k].reset()
            results[k] = self.trackers[k].process(gray)
        errors = {k: _error(r.H) for k, r in results.items()}
        key = RouteFollower.nearest(errors)
        return None if key is None else (key, results[key])

    def _state_events(self, events: list[str], t: float) -> tuple[str, ...]:
        state = self.state
        if state != self._last_state:
            if state == 'lost':
                self._lost_since = t
                events.append(f'key {self.follower.key} lost: no valid homography against it for '
                              f'{self.follower.cfg.lost_timeout:g} s')
            elif self._last_state == 'lost' and state == 'following':
                events.append(f'key {self.follower.key} tracked again: resumed')
            self._last_state = state
        return tuple(events)


def _error(h) -> float:
    return math.inf if h is None else float(np.linalg.norm(np.asarray(h) - np.eye(3)))
