"""The controller node's data path without ROS: input checks, law, goal test, watchdog.

controller_node drives it with its clock; `dhc bag process` drives it with recorded times, so
the commands of a replay are those the live node would have sent. Times are integers in
nanoseconds on whatever clock the caller uses.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from dhc_ros.core.control import (
    ZERO,
    Command,
    GoalDetector,
    check_homography,
    direct_command,
    homography_error,
)
from dhc_ros.core.normal_estimate import NormalEstimate, NormalEstimator

if TYPE_CHECKING:
    from dhc_ros.params.controller_node import ControllerSettings

__all__ = ['CommandSupervisor', 'Update']


@dataclass(frozen=True)
class Update:
    """What one homography gave: a command to publish, or the reason it was dropped.

    Attributes:
        command: the command to publish; None when H was dropped (publish nothing).
        goal_reached: the image-space goal test after this H (False when dropped).
        resumed: True on the first valid H after a timeout (or at start).
        dropped: why H did not reach the law; None when it did.
        estimate: with n_source 'estimate', the normal estimate after this H (else None).
    """

    command: Command | None
    goal_reached: bool = False
    resumed: bool = False
    dropped: str | None = None
    estimate: NormalEstimate | None = None


class CommandSupervisor:
    """Turns homographies into commands and keeps the wheels at zero without valid input.

    Attributes:
        counts: received, accepted, dropped, timeouts.
        drop_reasons: reason (without its figures) -> count.
        timed_out: True until the first valid homography, and after `timeout` without one.
        last_cmd, last_error: the last command and ||H - I||_F of the last valid H.
        estimator: the NormalEstimator with n_source 'estimate', else None.
    """

    def __init__(self, settings: ControllerSettings):
        self.counts = {'received': 0, 'accepted': 0, 'dropped': 0, 'timeouts': 0}
        self.drop_reasons: dict[str, int] = {}
        self.timed_out = True
        self.last_cmd: Command = ZERO
        self.last_error = math.nan
        self._last_valid_ns: int | None = None
        self.estimator: NormalEstimator | None = None
        self.configure(settings)

    def configure(self, settings: ControllerSettings) -> None:
        """Take new settings (the goal streak starts again).

        The normal estimate is kept across a change of the other parameters (the initial guess
        n included), and starts again when n_source or the estimator's thresholds change.
        """
        old = getattr(self, 'settings', None)
        self.settings = settings
        self.goal = GoalDetector(settings.goal_tolerance, settings.goal_consecutive)
        if settings.n_source != 'estimate':
            self.estimator = None
        elif (self.estimator is None or old is None or old.n_source != 'estimate'
              or old.estimator != settings.estimator):
            self.estimator = NormalEstimator(settings.estimator)
        self._law_cache: tuple | None = None

    def law_config(self):
        """The law's configuration now: the parameters', with n (and d) from a trustworthy estimate.

        Before the estimate is trustworthy the law drives with the initial guess (parameters n
        and d) at the set gains: Theorem 1 keeps it stable for any n of the right sign inside
        (17), and moving is what creates the parallax the estimate needs (docs/normal-estimation.md).
        """
        law = self.settings.law
        est = self.estimator.estimate if self.estimator is not None else None
        if est is None or not est.trustworthy:
            return law
        d = est.d if est.d_trustworthy else law.d
        key = (est.n, d)
        if self._law_cache is None or self._law_cache[0] != key:
            try:
                cfg = dataclasses.replace(law, n=est.n, d=d)
            except ValueError:  # e.g. the policy's solution unusable for this n: keep the guess
                cfg = law
            self._law_cache = (key, cfg)
        return self._law_cache[1]

    def drop(self, reason: str) -> str:
        """Count an input that must not reach the law; returns the reason."""
        self.counts['dropped'] += 1
        key = reason.split(' (')[0]
        self.drop_reasons[key] = self.drop_reasons.get(key, 0) + 1
        return reason

    def on_invalid(self, reason: str) -> Update:
        """A message that could not even be read as a homography."""
        self.counts['received'] += 1
        return Update(None, dropped=self.drop(reason))

    def on_homography(self, h: np.ndarray, t_ns: int, odom=None) -> Update:
        """One homography received at t_ns: the command to publish, or why H was dropped.

        odom: with n_source 'estimate', the base's odometry pose (x, y, yaw) at t_ns, or None.
        """
        self.counts['received'] += 1
        s = self.settings
        reason = check_homography(h, s.input_max_condition, s.input_max_planar_residual)
        if reason is not None:
            return Update(None, dropped=self.drop(reason))
        self.counts['accepted'] += 1
        self._last_valid_ns = int(t_ns)
        resumed, self.timed_out = self.timed_out, False
        self.last_error = homography_error(h)
        est = self.estimator.update(h, t_ns, odom) if self.estimator is not None else None
        reached = self.goal.update(h)
        cmd = ZERO if (reached and s.stop_at_goal) else direct_command(h, self.law_config())
        self.last_cmd = cmd
        return Update(cmd, reached, resumed, estimate=est)

    def on_tick(self, t_ns: int) -> tuple[Command, bool] | None:
        """Watchdog tick at t_ns: (ZERO, newly_timed_out) while input is stale, else None."""
        # In integer nanoseconds: (t - t0) * 1e-9 rounds, and puts an H exactly `timeout` old
        # on the stale side for some timeouts (0.3 s) and not others (0.5 s).
        stale = (self._last_valid_ns is None
                 or int(t_ns) - self._last_valid_ns > round(self.settings.timeout * 1e9))
        if not stale:
            return None
        newly = not self.timed_out
        if newly:
            self.timed_out = True
            self.counts['timeouts'] += 1
            self.goal.reset()
        self.last_cmd = ZERO
        return ZERO, newly
