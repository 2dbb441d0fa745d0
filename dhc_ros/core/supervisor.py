"""The controller node's data path without ROS: input checks, law, goal test, watchdog.

controller_node drives it with its clock; `dhc bag process` drives it with recorded times, so
the commands of a replay are those the live node would have sent. Times are integers in
nanoseconds on whatever clock the caller uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from dhc_ros.core.control import (
    ZERO,
    Command,
    GoalDetector,
    check_homography,
    homography_error,
    mounted_command,
)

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
    """

    command: Command | None
    goal_reached: bool = False
    resumed: bool = False
    dropped: str | None = None


class CommandSupervisor:
    """Turns homographies into commands and keeps the wheels at zero without valid input.

    Attributes:
        counts: received, accepted, dropped, timeouts.
        drop_reasons: reason (without its figures) -> count.
        timed_out: True until the first valid homography, and after `timeout` without one.
        last_cmd, last_error: the last command and ||H - I||_F of the last valid H.
    """

    def __init__(self, settings: ControllerSettings):
        self.counts = {'received': 0, 'accepted': 0, 'dropped': 0, 'timeouts': 0}
        self.drop_reasons: dict[str, int] = {}
        self.timed_out = True
        self.last_cmd: Command = ZERO
        self.last_error = math.nan
        self._last_valid_ns: int | None = None
        self.configure(settings)

    def configure(self, settings: ControllerSettings) -> None:
        """Take new settings (the goal streak starts again)."""
        self.settings = settings
        self.goal = GoalDetector(settings.goal_tolerance, settings.goal_consecutive)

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

    def on_homography(self, h: np.ndarray, t_ns: int) -> Update:
        """One homography received at t_ns: the command to publish, or why H was dropped."""
        self.counts['received'] += 1
        s = self.settings
        reason = check_homography(h, s.input_max_condition, s.input_max_planar_residual)
        if reason is not None:
            return Update(None, dropped=self.drop(reason))
        self.counts['accepted'] += 1
        self._last_valid_ns = int(t_ns)
        resumed, self.timed_out = self.timed_out, False
        self.last_error = homography_error(h)
        reached = self.goal.update(h)
        # The law's level-camera twist, mapped to the base by the mount, then saturated.
        cmd = ZERO if (reached and s.stop_at_goal) else mounted_command(h, s.law, s.camera_mount)
        self.last_cmd = cmd
        return Update(cmd, reached, resumed)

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
