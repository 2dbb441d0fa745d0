"""The controller node's behaviour without ROS: checks, law, goal, watchdog, ramps, enable, e-stop.

It also decides when cmd_vel falls silent. controller_node drives it with its clock
(homography callback, watchdog timer, `enable` service, `estop` topic); `dhc bag process`
drives it with recorded times (homographies and watchdog ticks only: it replays with
`start_enabled` and no e-stop), so the commands of a replay are those the live node would have
sent. Times are integers in nanoseconds on whatever clock the caller uses.

Rules (docs/controller.md "What it guarantees" says them for users):
- Every published command is within max_accel / max_decel of the previously published one,
  for the true time between them and never more than one watchdog period's worth: after a
  gap (the base held the old command all along) a command still moves by at most
  limit / rate, so a timeout ramps down instead of jumping to zero (nav2 issue 3481). The one
  exception is the e-stop: zero at once.
- Stopped (e-stop, disabled, timed out, or at the goal with stop_at_goal): the command ramps to
  zero, zero is published for `zero_hold` s, then nothing until servoing publishes again.
  While disabled, e-stopped or timed out the watchdog tick publishes the ramp and the zeros;
  at the goal the homographies do, as before.
- Servoing, a tick publishes only while the command is still ramping toward the law's (when
  homographies come slower than `rate`).
- Lifecycle (controller_node is a managed node): `ramp_down` is the deactivation, the ramp to
  zero within max_decel on a grid of watchdog periods and at most min(zero_hold, 1 s) of zeros
  (1 s with zero_hold < 0), after which the supervisor is inactive: it ignores homographies,
  odometry and ticks, and refuses `enable`, until `activate`, which starts as at start-up
  (timed out, disabled unless start_enabled). The e-stop input is taken in every state, and
  the e-stop's "servoing off until enable(true)" outlives deactivate / activate (and, through
  `estop_latch`, a cleanup).
- Route (docs/route.md): a homography tagged with a route key (msgs/homography_msg.RouteTag)
  drives the law with that key's n and d, never another's; the goal test runs only on the
  route's last key (an intermediate key is passed without a stop, and the goal streak starts
  again with each key). The normal estimate is not used for tagged homographies.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from dhc_ros.core.control import (
    ZERO,
    Command,
    GoalDetector,
    check_homography,
    homography_error,
)
from dhc_ros.core.convergence import law_command
from dhc_ros.core.normal_estimate import NormalEstimate, NormalEstimator
from dhc_ros.core.ramp import ramp_toward
from dhc_ros.msgs.homography_msg import RouteTag

if TYPE_CHECKING:
    from dhc_ros.params.controller_params import ControllerSettings

__all__ = ['DEACTIVATE_MAX_HOLD', 'STATES', 'STOP_STATES', 'CommandSupervisor', 'Update']

# Route planes whose law configuration is kept (a route has a few dozen keys; a publisher
# sending ever new planes must not grow the cache without bound).
_ROUTE_LAWS_KEPT = 1024
# s: the longest zero hold of a deactivation (zero_hold < 0 holds for ever, which a lifecycle
# transition cannot).
DEACTIVATE_MAX_HOLD = 1.0

# Why the base is still, in priority order, then the two servoing states.
STOP_STATES = ('estop', 'inactive', 'disabled', 'timed_out', 'goal_reached')
STATES = STOP_STATES + ('ramping', 'controlling')


@dataclass(frozen=True)
class Update:
    """What one event (homography, tick, e-stop) gives the node to publish, and what happened.

    Attributes:
        command: the command to publish on cmd_vel; None: publish nothing.
        goal_reached: the value to publish on goal_reached; None: publish nothing. Every valid
            homography gives one (also while cmd_vel is silent), a tick with its command.
        resumed: True on the first valid H after a timeout (or at start).
        dropped: why H did not reach the law; None when it did.
        timed_out: True on the tick that started a timeout.
        silenced: True on the event that ended the zero hold (cmd_vel goes quiet).
        state: the supervisor's state after the event (one of STATES).
        estimate: with n_source 'estimate', the normal estimate after this H (else None).
    """

    command: Command | None
    goal_reached: bool | None = None
    resumed: bool = False
    dropped: str | None = None
    timed_out: bool = False
    silenced: bool = False
    state: str = ''
    estimate: NormalEstimate | None = None


def _is_zero(cmd: Command) -> bool:
    return cmd.vx == 0.0 and cmd.vy == 0.0 and cmd.wz == 0.0


def _same_twist(a: Command, b: Command) -> bool:
    return a.vx == b.vx and a.vy == b.vy and a.wz == b.wz


class CommandSupervisor:
    """Turns homographies into commands within the limits, and keeps the wheels safe without them.

    Attributes:
        counts: received, accepted, dropped, timeouts.
        drop_reasons: reason (without its figures) -> count.
        timed_out: True until the first valid homography, and after `timeout` without one.
        enabled: servoing allowed (start_enabled, then the enable service; an e-stop clears it).
        estop: the e-stop input is active.
        silent: the zero hold is over: nothing is published until servoing publishes again.
        last_cmd: the last published command; last_error: ||H - I||_F of the last valid H.
        law_cmd: the law's command for the last valid H (what servoing ramps toward).
        estimator: the NormalEstimator with n_source 'estimate', else None.
        active: the lifecycle state: False between ramp_down and activate (True from the
            start unless constructed with active=False, as controller_node's configure does).
    """

    def __init__(self, settings: ControllerSettings, active: bool = True):
        self.counts = {'received': 0, 'accepted': 0, 'dropped': 0, 'timeouts': 0}
        self.drop_reasons: dict[str, int] = {}
        self.timed_out = True
        self.enabled = bool(settings.start_enabled)
        self.estop = False
        self.silent = False
        self.last_cmd: Command = ZERO
        self.law_cmd: Command = ZERO
        self.last_error = math.nan
        self._last_valid_ns: int | None = None
        self._last_pub_ns: int | None = None
        self._zero_since_ns: int | None = None  # when the published command became zero in a stop
        self._after_estop = False  # disabled by an e-stop (for the status message)
        self.estimator: NormalEstimator | None = None
        self._odom: tuple[int, tuple[float, float, float]] | None = None  # (t_ns, (x, y, yaw))
        self.active = bool(active)
        self.configure(settings)
        if not self.active:
            self.silent = True  # nothing was published, nothing is to be held

    def configure(self, settings: ControllerSettings) -> None:
        """Take new settings (the goal streak starts again; the limits apply from the next command).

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
        self._route: RouteTag | None = None  # the tag of the last valid route homography
        self._route_laws: dict[tuple, object] = {}  # (n, d) -> the law's configuration for them
        self._period_ns = max(1, round(1e9 / settings.rate))

    # -- state ----------------------------------------------------------------------------
    @property
    def stop_reason(self) -> str | None:
        """Why servoing is stopped (one of STOP_STATES), or None while servoing."""
        if self.estop:
            return 'estop'
        if not self.active:
            return 'inactive'
        if not self.enabled:
            return 'disabled'
        if self.timed_out:
            return 'timed_out'
        if self.goal.reached and self.settings.stop_at_goal:
            return 'goal_reached'
        return None

    @property
    def target(self) -> Command:
        """What the command ramps toward: zero when stopped, else the law's command."""
        return ZERO if self.stop_reason else self.law_cmd

    @property
    def state(self) -> str:
        """One of STATES: the stop reason, or 'ramping' / 'controlling' while servoing."""
        reason = self.stop_reason
        if reason:
            return reason
        return 'controlling' if _same_twist(self.last_cmd, self.law_cmd) else 'ramping'

    @property
    def output(self) -> str:
        """What cmd_vel carries now: 'ramping' (toward the target), 'zero', 'silent' or 'law'."""
        if self.silent:
            return 'silent'
        if not _same_twist(self.last_cmd, self.target):
            return 'ramping'
        return 'zero' if self.stop_reason else 'law'

    @property
    def route(self) -> RouteTag | None:
        """The route tag of the last valid homography (None: no route, or the last H was untagged)."""
        return self._route

    @property
    def convergence_law(self) -> str:
        """The convergence law that makes the commands ('p' or 'scheduled'; the status reports it)."""
        return self.settings.convergence_law

    def status(self) -> tuple[str, str, str]:
        """(level 'ok' or 'warn', state, message) for controller/status."""
        state, out = self.state, self.output
        tail = {'ramping': 'ramping down within max_decel', 'zero': 'publishing zero (zero_hold)',
                'silent': 'cmd_vel silent, free for other sources'}.get(out, '')
        if state == 'estop':
            text = 'e-stop active: zero at once; call enable(true) after it clears'
        elif state == 'disabled':
            text = ('disabled since the e-stop (now clear): call enable(true) to resume' if self._after_estop
                    else 'disabled: call enable(true) to servo')
        elif state == 'inactive':
            text = 'inactive (lifecycle): homographies ignored until the node is activated'
        elif state == 'timed_out':
            text = 'waiting for valid homography'
        elif state == 'goal_reached':
            text = 'goal reached'
        elif state == 'ramping':
            text = "ramping toward the law's command within max_accel / max_decel"
        else:
            text = 'controlling'
        level = 'warn' if state in ('estop', 'timed_out') else 'ok'
        return level, state, f'{text}; {tail}' if tail and state in STOP_STATES else text

    # -- inputs ---------------------------------------------------------------------------
    def drop(self, reason: str) -> str:
        """Count an input that must not reach the law; returns the reason."""
        self.counts['dropped'] += 1
        key = reason.split(' (')[0]
        self.drop_reasons[key] = self.drop_reasons.get(key, 0) + 1
        return reason

    def on_odometry(self, pose, t_ns: int) -> None:
        """The base's odometry pose (x, y, yaw) at t_ns, for the normal estimate's d.

        Odometry older than `timeout` when a homography comes does not describe that frame's
        pose and is not used (controller_node and `dhc bag process` both call this). Ignored
        while inactive.
        """
        if not self.active:
            return
        self._odom = (int(t_ns), tuple(float(v) for v in pose))

    def on_invalid(self, reason: str) -> Update:
        """A message that could not even be read as a homography (ignored while inactive)."""
        if not self.active:
            return Update(None, state=self.state)
        self.counts['received'] += 1
        return Update(None, dropped=self.drop(reason), state=self.state)

    def scale_known(self) -> bool:
        """Whether d is a distance: a route key's, estimated, or set to other than 1.0 ('up to scale')."""
        if self._route is not None:
            return True
        est = self.estimator.estimate if self.estimator is not None else None
        if est is not None and est.trustworthy and est.d_trustworthy:
            return True
        return self.settings.law.d != 1.0

    def law_config(self):
        """The law's configuration now: the parameters', with n (and d) from a trustworthy estimate.

        Before the estimate is trustworthy the law drives with the initial guess (parameters n
        and d) at the set gains: Theorem 1 keeps it stable for any n of the right sign inside
        (17), and moving is what creates the parallax the estimate needs (docs/normal-estimation.md).
        """
        law = self.settings.law
        if self._route is not None:
            return self._route_law(self._route)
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

    def _route_law(self, tag: RouteTag):
        """The law's configuration with a route key's n and d (ValueError if the law cannot use them)."""
        key = (tag.n, tag.d)
        cfg = self._route_laws.get(key)
        if cfg is None:
            cfg = dataclasses.replace(self.settings.law, n=tag.n, d=tag.d)
            if len(self._route_laws) >= _ROUTE_LAWS_KEPT:  # planes come from messages: bounded
                self._route_laws.clear()
            self._route_laws[key] = cfg
        return cfg

    def on_homography(self, h: np.ndarray, t_ns: int, odom=None, route: RouteTag | None = None) -> Update:
        """One homography received at t_ns: what to publish, or why H was dropped.

        odom: with n_source 'estimate', the base's odometry pose (x, y, yaw) at t_ns; None takes
            the last on_odometry pose if it is younger than `timeout` (else no odometry).
        route: the route key H was computed against (its n and d drive the law; the goal test
            runs on the last key only), or None.

        While inactive the homography is ignored: not counted, no law, no estimate, nothing out.
        """
        if not self.active:
            return Update(None, state=self.state)
        t_ns = int(t_ns)
        if odom is None and self._odom is not None \
                and t_ns - self._odom[0] <= round(self.settings.timeout * 1e9):
            odom = self._odom[1]
        self.counts['received'] += 1
        s = self.settings
        reason = check_homography(h, s.input_max_condition, s.input_max_planar_residual)
        if reason is None and route is not None:
            try:
                self._route_law(route)
            except ValueError as exc:
                reason = f'route key {route.key}: its plane cannot drive the law ({exc})'
        if reason is not None:
            return Update(None, dropped=self.drop(reason), state=self.state)
        self.counts['accepted'] += 1
        self._last_valid_ns = t_ns
        resumed, self.timed_out = self.timed_out, False
        self.last_error = homography_error(h)
        if route is None:
            self._route = None
            est = self.estimator.update(h, t_ns, odom) if self.estimator is not None else None
            reached = self.goal.update(h)
        else:
            if self._route is None or self._route.key != route.key:
                self.goal.reset()  # a streak against one key says nothing of the next
            self._route, est = route, None
            # An intermediate key is passed, not reached: the goal test belongs to the last one.
            reached = self.goal.update(h) if route.final else False
        # At the goal the target is zero whatever the law says (stop_at_goal), as before.
        # The law's level-camera twist (convergence_law: the P law or the scheduled one, with
        # the same n, d, gains and limits), mapped to the base by the mount, then saturated.
        self.law_cmd = (ZERO if (reached and s.stop_at_goal)
                        else law_command(s.convergence_law, h, self.law_config(), s.camera_mount,
                                         s.convergence))
        stop = self.stop_reason
        cmd, silenced = None, False
        if stop is None:
            cmd = self._publish(self._step(t_ns), t_ns)
        elif stop == 'goal_reached':
            cmd, silenced = self._stop_output(t_ns)
        # Disabled or e-stopped: the watchdog tick alone ramps and holds (one stream of zeros).
        return Update(cmd, reached, resumed, silenced=silenced, state=self.state, estimate=est)

    def on_tick(self, t_ns: int) -> Update:
        """Watchdog tick at t_ns: the timeout, the ramps and the zero hold (nothing while inactive)."""
        if not self.active:
            return Update(None, state=self.state)
        t_ns = int(t_ns)
        # In integer nanoseconds: (t - t0) * 1e-9 rounds, and puts an H exactly `timeout` old
        # on the stale side for some timeouts (0.3 s) and not others (0.5 s).
        stale = (self._last_valid_ns is None
                 or t_ns - self._last_valid_ns > round(self.settings.timeout * 1e9))
        newly = stale and not self.timed_out
        if newly:
            self.timed_out = True
            self.counts['timeouts'] += 1
            self.goal.reset()
        stop = self.stop_reason
        cmd, silenced = None, False
        if stop in ('estop', 'disabled', 'timed_out'):
            cmd, silenced = self._stop_output(t_ns)
        elif not _same_twist(self.last_cmd, self.target):
            # Fresh input but the command is still ramping: carry the ramp on at `rate`, so it
            # proceeds at the limit however slowly homographies come.
            cmd = (self._stop_output(t_ns)[0] if stop else self._publish(self._step(t_ns), t_ns))
        reached = None if cmd is None else (self.goal.reached and not self.timed_out)
        return Update(cmd, reached, timed_out=newly, silenced=silenced, state=self.state)

    def on_estop(self, active: bool, t_ns: int) -> Update:
        """The e-stop input: true gives zero at once (no ramp) and disables servoing.

        Servoing stays off after it clears until set_enabled(True). A repeated true publishes
        nothing new (the watchdog holds the zero); false only clears the input. Inactive, the
        input is taken all the same (it outlives activate), but once the deactivation has
        fallen silent nothing is published.
        """
        t_ns = int(t_ns)
        if not active:
            self.estop = False
            return Update(None, state=self.state)
        rising = not self.estop
        self.estop, self.enabled, self._after_estop = True, False, True
        if not rising or (not self.active and self.silent):
            return Update(None, state=self.state)
        # Safety first: the one command that ignores max_decel. The zero hold starts now.
        self._publish(ZERO, t_ns)
        self._zero_since_ns = t_ns
        return Update(ZERO, state=self.state)

    def set_enabled(self, on: bool) -> tuple[bool, str]:
        """The enable service: (success, message).

        Enabling is refused while the e-stop is active; both requests are refused while inactive.
        """
        if not self.active:
            return False, (f'inactive (lifecycle): activate the node before enable({str(bool(on)).lower()}); '
                           'activation starts ' + ('enabled (start_enabled)' if self.settings.start_enabled
                                                   else 'disabled (start_enabled is false)'))
        if on:
            if self.estop:
                return False, 'e-stop is active: clear it (estop false) before enabling'
            was = self.enabled
            self.enabled, self._after_estop = True, False
            return True, 'already enabled' if was else 'enabled: servoing on valid homographies'
        was = self.enabled
        self.enabled = False
        return True, ('disabled: ramping to zero within max_decel, zero for zero_hold, then silent'
                      if was else 'already disabled')

    # -- lifecycle ------------------------------------------------------------------------
    @property
    def estop_latch(self) -> tuple[bool, bool]:
        """(e-stop input active, servoing off since an e-stop until enable(true)).

        What a new supervisor takes over with restore_estop_latch when the node is configured
        again after a cleanup: the e-stop outlives every lifecycle transition.
        """
        return self.estop, self.estop or self._after_estop

    def restore_estop_latch(self, latch: tuple[bool, bool]) -> None:
        """Take over an estop_latch of the supervisor before (see estop_latch)."""
        estop, after = (bool(v) for v in latch)
        self.estop = self.estop or estop
        if after or estop:
            self.enabled, self._after_estop = False, True

    def activate(self) -> None:
        """The lifecycle's activate: servoing starts as at start-up.

        Timed out (nothing valid yet: the watchdog publishes zero for zero_hold, then nothing),
        the command at zero, the goal streak and the watchdog's clock reset; disabled unless
        start_enabled, and disabled whatever start_enabled says after an e-stop that enable(true)
        has not followed. The normal estimate and the counters are kept.
        """
        self.active = True
        self.timed_out = True
        self.goal.reset()
        self.enabled = bool(self.settings.start_enabled) and not (self.estop or self._after_estop)
        self.last_cmd = self.law_cmd = ZERO
        self.silent = False
        self._last_valid_ns = self._last_pub_ns = self._zero_since_ns = None
        self._odom = None

    def deactivate_hold(self) -> float:
        """The longest zero hold of a deactivation (s): min(zero_hold, 1 s), and 1 s if zero_hold < 0."""
        hold = self.settings.zero_hold
        return DEACTIVATE_MAX_HOLD if hold < 0 else min(hold, DEACTIVATE_MAX_HOLD)

    def ramp_down_bound(self) -> float:
        """How long (s) ramp_down's commands span at most from now: the ramp, the hold, two periods."""
        cmd, decel = self.last_cmd, self.settings.accel.decel
        ramp = max(abs(v) / a for v, a in zip((cmd.vx, cmd.vy, cmd.wz), decel, strict=True))
        return ramp + self.deactivate_hold() + 2.0 * self._period_ns * 1e-9

    def ramp_down(self, t_ns: int) -> Iterator[tuple[int, Command]]:
        """The lifecycle's deactivate: (t_ns, command) to publish, one watchdog period apart.

        The supervisor turns inactive at once (stop reason 'inactive': the target is zero). The
        commands are those the watchdog would publish, computed with the same step on the grid
        t, t + T, t + 2T, ... (T = 1 / rate; t is t_ns, or the last command's time if that is
        later): the ramp to zero within max_decel, then zero until the zero hold, capped at
        deactivate_hold(), is over. Then the supervisor is silent and the iteration ends. A
        supervisor already silent gives nothing: cmd_vel already belongs to others.

        The iteration is lazy: an on_estop between two commands is honoured (zero at once; the
        rest of the sequence holds that zero). The caller publishes each command at its time
        (controller_node sleeps a period between them) and should exhaust the iterator.
        """
        self.active = False
        t = int(t_ns)
        if self._last_pub_ns is not None:
            t = max(t, self._last_pub_ns)
        return self._ramp_down_steps(t, self.deactivate_hold())

    def _ramp_down_steps(self, t: int, hold: float) -> Iterator[tuple[int, Command]]:
        while True:
            cmd, _ = self._stop_output(t, hold)
            if cmd is None:
                return
            yield t, cmd
            t += self._period_ns

    # -- commands -------------------------------------------------------------------------
    def _step(self, t_ns: int) -> Command:
        """One step from the last published command toward the target, within the limits."""
        target = self.target
        if self._last_pub_ns is None:
            dt_ns = self._period_ns
        else:
            # The true elapsed time, but at most one period: after a gap the base has held the
            # old command all along, so the change is still one period's worth.
            dt_ns = min(max(t_ns - self._last_pub_ns, 0), self._period_ns)
        prev = self.last_cmd
        v = ramp_toward((prev.vx, prev.vy, prev.wz), (target.vx, target.vy, target.wz),
                        self.settings.accel, dt_ns * 1e-9)
        if v == (target.vx, target.vy, target.wz):
            return target
        return Command(v[0], v[1], v[2], target.solution, target.saturated)

    def _publish(self, cmd: Command, t_ns: int) -> Command:
        self.last_cmd, self._last_pub_ns, self.silent = cmd, t_ns, False
        if not (self.stop_reason and _is_zero(cmd)):
            self._zero_since_ns = None
        elif self._zero_since_ns is None:
            self._zero_since_ns = t_ns
        return cmd

    def _stop_output(self, t_ns: int, hold: float | None = None) -> tuple[Command | None, bool]:
        """Stopped: (the ramp step, a held zero, or None once silent; whether it fell silent now).

        hold: the zero hold (s; < 0: for ever), zero_hold unless given.
        """
        if self.silent:
            return None, False
        if not _is_zero(self.last_cmd):
            return self._publish(self._step(t_ns), t_ns), False
        if self._zero_since_ns is None:  # still from the start (or zero when the stop began)
            self._zero_since_ns = t_ns
        if hold is None:
            hold = self.settings.zero_hold
        if hold < 0 or t_ns - self._zero_since_ns <= round(hold * 1e9):
            return self._publish(ZERO, t_ns), False
        self.silent = True
        return None, True
