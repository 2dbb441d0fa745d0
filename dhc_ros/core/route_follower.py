"""Repeating a route: which key the law servoes to, and when the next one takes over (issue 26).

ROS-free, like the command supervisor: a route node feeds it each homography *with the key it
was computed against* (the key travels with the H), and it answers whether that H may drive
the law with that key's n, d. An H against any other key than the current one is never used,
so an H of one key is never combined with another key's plane, whatever the order in which a
key switch and the homographies cross.

The switch: an intermediate key is passed when ||H - I||_F against it falls below
`switch_tolerance` and, when the key's d is known, d ||H - I||_F falls below `switch_distance`
(the base is then close to where the key was taken); the next key takes over at once, with
no stop in between (the law's command toward the next key is simply the next command). The
last key is the goal: nothing switches, the supervisor's own goal test (goal_tolerance,
goal_consecutive) says when it is reached. `reverse` visits the keys last to
first (homing). No valid H against the current key for `lost_timeout` makes the state `lost`
(the supervisor's timeout has already ramped the base down); the next valid H against that
key resumes.

Why the distance: H - I = (R - I) + t n^T / d, so without rotation ||H - I||_F = |t| / d. A key
that sees a far wall (d = 8 m) has ||H - I|| = 0.25 two metres before it: switching there cuts
the corner by metres and hands over to the next key from where its view is far from the
taught one. d ||H - I||_F bounds |t| from above when the rotation is small (and overstates it
otherwise), so the key is passed within about switch_distance of its pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ['FOLLOW_STATES', 'FollowConfig', 'FollowStep', 'RouteFollower']

FOLLOW_STATES = ('idle', 'following', 'paused', 'lost', 'arrived')


@dataclass(frozen=True)
class FollowConfig:
    """How keys take over from each other.

    Attributes:
        switch_tolerance: ||H - I||_F against an intermediate key below which it counts as
            passed (larger: the path cuts corners more; smaller: the base slows near each key).
        lost_timeout: seconds without a valid homography against the current key before the
            state is `lost`.
        switch_distance: m; with the key's d known, also d ||H - I||_F (about the distance to
            the key's pose) must fall below this.
    """

    switch_tolerance: float = 0.25
    lost_timeout: float = 0.5
    switch_distance: float = 0.5

    def __post_init__(self):
        if not (np.isfinite(self.switch_tolerance) and self.switch_tolerance > 0):
            raise ValueError(f'switch_tolerance must be > 0, got {self.switch_tolerance!r}')
        if not (np.isfinite(self.lost_timeout) and self.lost_timeout > 0):
            raise ValueError(f'lost_timeout must be > 0 s, got {self.lost_timeout!r}')
        if not (np.isfinite(self.switch_distance) and self.switch_distance > 0):
            raise ValueError(f'switch_distance must be > 0 m, got {self.switch_distance!r}')


@dataclass(frozen=True)
class FollowStep:
    """What the follower made of one homography.

    Attributes:
        use: the H may drive the law, with key `key`'s n and d.
        key: the key the H was computed against.
        switched_to: the key that takes over from the next homography on (None: no switch).
        final: `key` is the route's last: converge fully (the supervisor's goal test).
        reason: why the H is not used ('' when it is).
    """

    use: bool
    key: int
    switched_to: int | None = None
    final: bool = False
    reason: str = ''


class RouteFollower:
    """The current key of a route being repeated, its switches and the follower's state."""

    def __init__(self, n_keys: int, cfg: FollowConfig = FollowConfig(), reverse: bool = False):
        if n_keys < 1:
            raise ValueError(f'a route has at least one key, got {n_keys}')
        self.cfg = cfg
        self.order = list(range(n_keys))[::-1] if reverse else list(range(n_keys))
        self.position = 0
        self.state = 'idle'
        self._last_valid: float | None = None
        self.switches: list[tuple[float, int, int]] = []  # (t, from key, to key)

    @property
    def key(self) -> int:
        """The key the law servoes to now."""
        return self.order[self.position]

    @property
    def is_last(self) -> bool:
        return self.position == len(self.order) - 1

    def start(self, key: int | None = None, t: float | None = None) -> None:
        """Follow from `key` (default: the first in the order; see nearest()) on."""
        self.position = 0 if key is None else self.order.index(key)
        self.state, self._last_valid = 'following', t

    def pause(self) -> None:
        """Stop using homographies (the base stops: the supervisor times out) until resume()."""
        if self.state in ('following', 'lost'):
            self.state = 'paused'

    def resume(self, t: float | None = None) -> None:
        if self.state == 'paused':
            self.state, self._last_valid = 'following', t

    def stop(self) -> None:
        self.state = 'idle'

    @staticmethod
    def nearest(errors: dict[int, float]) -> int | None:
        """The key to start from: the tracked one (key -> ||H - I||_F) nearest the base; None if none."""
        tracked = {k: e for k, e in errors.items() if np.isfinite(e)}
        return min(tracked, key=tracked.get) if tracked else None

    def on_homography(self, key: int, h, t: float, d: float | None = None) -> FollowStep:
        """A valid homography against `key` at time t (s): may it drive the law; does the key switch.

        d: the key's plane distance (m), for the switch_distance test; None: ||H - I|| alone.
        """
        if self.state in ('idle', 'paused', 'arrived'):
            return FollowStep(False, key, reason=f'route {self.state}')
        if key != self.key:
            return FollowStep(False, key,
                              reason=f'homography against key {key}, the current key is {self.key}')
        self.state, self._last_valid = 'following', t
        if self.is_last:
            return FollowStep(True, key, final=True)
        error = float(np.linalg.norm(np.asarray(h, dtype=float) - np.eye(3)))
        if error < self.cfg.switch_tolerance and (d is None or d * error < self.cfg.switch_distance):
            self.position += 1
            self.switches.append((t, key, self.key))
            return FollowStep(True, key, switched_to=self.key)
        return FollowStep(True, key)

    def on_tick(self, t: float) -> str:
        """The state at time t: `lost` after lost_timeout without a valid H against the current key."""
        if self.state == 'following' and self._last_valid is not None \
                and t - self._last_valid > self.cfg.lost_timeout:
            self.state = 'lost'
        return self.state

    def arrived(self) -> None:
        """The supervisor's goal test passed on the last key."""
        if self.is_last:
            self.state = 'arrived'
