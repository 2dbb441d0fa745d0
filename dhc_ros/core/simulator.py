"""The simulator without ROS: holonomic vehicle, command handling and the rendered camera.

Time is always passed in (seconds, any epoch, e.g. ROS time), never read from a clock, so a
test drives the simulator deterministically. Physics runs in fixed steps of 1/physics_rate:
`advance(now)` integrates every whole step up to `now`, each with the command that was in
force at the start of that step. A command is in force from the step in progress at its
arrival until it is `cmd_timeout` old; after that the target is zero. A command with NaN or
Inf is dropped and counted, so the previous command keeps running into its own timeout,
exactly as if the bad message had never come.

The base (SimConfig.base, vehicle.BaseDynamics) turns that target into the actual velocity:
the whole target signal, timeout included, is delayed by `actuation_delay`, and each step
the velocity loop (vehicle.VelocityLoop: lag, noise, acceleration limit) updates the actual
velocity, which is then held over the step to move the pose (exact SE(2) integration). The
defaults are the ideal base: the velocity is the command, bit for bit.

The camera (`capture`) renders the pose at the capture time, optionally adds Gaussian pixel
noise and drops frames with a probability, both drawn from one seeded generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from dhc_ros.core.render import PlaneRenderer
from dhc_ros.core.scenario import Scenario
from dhc_ros.core.vehicle import BaseDynamics, Limits, VelocityLoop, integrate_twist, saturate

__all__ = ['Frame', 'SimConfig', 'Simulator']

# Noise is drawn once into a pool this many frames long and each frame reads a window at a
# random offset: per frame it costs one saturating add instead of ~10 ms of normal draws.
_NOISE_POOL_FRAMES = 4


@dataclass(frozen=True)
class SimConfig:
    """Run-time settings of the simulator.

    Attributes:
        physics_rate: physics steps per second (Hz), independent of the camera rate.
        cmd_timeout: a command older than this (s) stops the vehicle.
        limits: actuator saturation of vx, vy and the yaw rate.
        noise_std: standard deviation of additive Gaussian pixel noise, grey levels (0: off).
        drop_probability: probability that a captured frame is lost (0: off).
        occlude_target: render the background only, as if the target were covered.
        max_catch_up: longest gap (s) that advance() integrates; a longer gap (a stalled
            process, a clock jump) restarts the physics clock instead of replaying it.
        seed: seed of the noise and frame-drop generator; the base's velocity noise draws from
            a second stream of the same seed, so the camera's stream is the same with it on.
        base: dynamics of the base (delay, lag, acceleration limits, velocity noise); the
            default is the ideal base.
    """

    physics_rate: float = 100.0
    cmd_timeout: float = 0.5
    limits: Limits = field(default_factory=Limits)
    noise_std: float = 0.0
    drop_probability: float = 0.0
    occlude_target: bool = False
    max_catch_up: float = 1.0
    seed: int = 0
    base: BaseDynamics = field(default_factory=BaseDynamics)

    def __post_init__(self):
        checks = {
            'physics_rate': math.isfinite(self.physics_rate) and self.physics_rate > 0,
            'cmd_timeout': math.isfinite(self.cmd_timeout) and self.cmd_timeout > 0,
            'noise_std': math.isfinite(self.noise_std) and 0 <= self.noise_std <= 255,
            'drop_probability': 0 <= self.drop_probability <= 1,
            'max_catch_up': math.isfinite(self.max_catch_up) and self.max_catch_up > 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f'{name} out of range: {getattr(self, name)}')
        if not isinstance(self.limits, Limits):
            raise ValueError(f'limits must be a Limits, got {type(self.limits).__name__}')
        if not isinstance(self.base, BaseDynamics):
            raise ValueError(f'base must be a BaseDynamics, got {type(self.base).__name__}')


@dataclass(frozen=True)
class Frame:
    """One captured camera frame.

    Attributes:
        image: uint8, (H, W, 3) BGR or (H, W) grey.
        pose: the vehicle pose (x, y, psi) it shows, shape (3,).
        stamp: capture time (s).
    """

    image: np.ndarray
    pose: np.ndarray
    stamp: float


def _base_rng(seed: int) -> np.random.Generator:
    """The base's noise stream: child 1 of the seed (the camera keeps default_rng(seed))."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))


class Simulator:
    """Holonomic vehicle with a camera looking at the scenario's textured wall.

    Args:
        scenario: start, goal, wall and camera.
        texture: BGR uint8 texture of the wall, shape (H, W, 3).
        config: run-time settings (changeable later with configure()).
        background: grey level of everything that is not the wall.
    """

    def __init__(self, scenario: Scenario, texture: np.ndarray, config: SimConfig | None = None,
                 background: int = 0):
        self.scenario = scenario
        self.renderer = PlaneRenderer(scenario, texture, background)
        self.config = config or SimConfig()
        self._rng = np.random.default_rng(self.config.seed)
        self._base_rng = _base_rng(self.config.seed)
        self._loop = VelocityLoop(self.config.base, self.dt)
        self._noise_pool: np.ndarray | None = None
        self._noise_pool_std = 0.0
        self.rejected_commands = 0
        self.dropped_frames = 0
        self.skipped_gaps = 0
        self.reset(scenario.start)

    # --- configuration and state ----------------------------------------------------------
    def configure(self, config: SimConfig) -> None:
        """Replace the run-time settings, keeping the vehicle state and the command.

        A new physics rate takes effect from the current physics time; a new seed restarts
        the random generators. New base dynamics act from the next step on, on the actual
        velocity reached so far.
        """
        if config.seed != self.config.seed:
            self._rng = np.random.default_rng(config.seed)
            self._base_rng = _base_rng(config.seed)
            self._noise_pool = None
            self._w_next = None
        if self._t0 is not None and config.physics_rate != self.config.physics_rate:
            self._t0, self._steps = self.time, 0
        self.config = config
        self._loop = VelocityLoop(config.base, self.dt)
        self._cmds = [(t, u, saturate(u, config.limits)) for t, u, _ in self._cmds]

    @property
    def dt(self) -> float:
        """Physics step (s)."""
        return 1.0 / self.config.physics_rate

    @property
    def time(self) -> float | None:
        """Physics time (s): the end of the last integrated step, None before the first call."""
        return None if self._t0 is None else self._t0 + self._steps * self.dt

    def reset(self, start=None, now: float | None = None) -> None:
        """Put the vehicle at `start` (default: the scenario's start) at rest, no command.

        Commands still in the actuation delay are dropped too.
        """
        pose = np.asarray(self.scenario.start if start is None else start, dtype=float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f'a start pose is a finite (x, y, psi), got {start!r}')
        self.pose = pose.copy()
        self.velocity = np.zeros(3)  # actual body twist (vx, vy, wz), held over the last step
        # (arrival time, as received, saturated once rather than at every step), oldest first:
        # the command in force and those still in the actuation delay.
        self._cmds: list[tuple[float, np.ndarray, np.ndarray]] = []
        self._w_next: np.ndarray | None = None  # the next step's noise draw, once drawn
        self._t0 = None if now is None else float(now)
        self._steps = 0

    # --- commands and physics -------------------------------------------------------------
    def command(self, twist, now: float) -> bool:
        """Receive a body-frame command (vx, vy, wz) at time `now`; False if rejected.

        Non-finite commands are rejected and counted (`rejected_commands`). The physics is
        first advanced to `now`, so the command acts from the step in progress at `now` on.
        """
        u = np.asarray(twist, dtype=float)
        if u.shape != (3,):
            raise ValueError(f'a command is (vx, vy, wz), got shape {u.shape}')
        self.advance(now)
        if not np.all(np.isfinite(u)):
            self.rejected_commands += 1
            return False
        if self._cmds and self.time is not None:
            # Older commands than the one in force at the physics time can never act again.
            del self._cmds[:max(self._in_force(self.time), 0)]
        self._cmds.append((float(now), u.copy(), saturate(u, self.config.limits)))
        return True

    def _in_force(self, t: float) -> int:
        """Index in _cmds of the command in force in the step starting at t, -1 for none."""
        delay = self.config.base.actuation_delay
        if delay == 0.0:
            return len(self._cmds) - 1  # received is in force (advance() ran up to its arrival)
        # In force in the step [t, t + dt) if it takes effect before the step ends; the
        # tolerance is advance()'s own, so a zero-ish delay means what a zero one means.
        end = t + self.dt * (1.0 - 1e-9)
        for i in range(len(self._cmds) - 1, -1, -1):
            if self._cmds[i][0] + delay < end:
                return i
        return -1

    def twist_at(self, t: float) -> np.ndarray:
        """The target of the base in the step starting at t.

        That is the saturated command in force, delayed by the actuation delay, or zeros (none
        yet, or `cmd_timeout` old at t - delay).
        """
        i = self._in_force(t)
        if i < 0:
            return np.zeros(3)
        arrival, _, sat = self._cmds[i]
        if t - self.config.base.actuation_delay - arrival > self.config.cmd_timeout:
            return np.zeros(3)
        return sat.copy()

    @property
    def twist(self) -> np.ndarray:
        """The target of the base in the current physics step, shape (3,).

        `velocity` is what the base actually does.
        """
        t = self.time
        return np.zeros(3) if t is None else self.twist_at(t)

    def _noise(self) -> np.ndarray | None:
        """The next step's standard normal draws (the same until that step is taken)."""
        if not self._loop.noisy:
            return None
        if self._w_next is None:
            self._w_next = self._base_rng.standard_normal(3)
        return self._w_next

    def _next_velocity(self, t: float) -> np.ndarray:
        return self._loop.step(self.velocity, self.twist_at(t), self._noise())

    def advance(self, now: float) -> int:
        """Integrate all whole physics steps up to `now`; returns how many were taken."""
        now = float(now)
        if not math.isfinite(now):
            raise ValueError(f'time must be finite, got {now}')
        if self._t0 is None:
            self._t0, self._steps = now, 0
            return 0
        dt = self.dt
        gap = now - self.time
        if gap < -dt or gap > self.config.max_catch_up:
            # The clock jumped (or the process stalled): do not replay or rewind it.
            self.skipped_gaps += 1
            self._t0, self._steps = now, 0
            return 0
        # The 1e-9 absorbs rounding when the caller's timer fires exactly on a step.
        n = max(0, int(math.floor(gap / dt + 1e-9)))
        for _ in range(n):
            # The velocity reached at the end of the step moves the pose over the whole step
            # (with the ideal base: the command, held, as before the base had dynamics).
            self.velocity = self._next_velocity(self.time)
            self._w_next = None
            self.pose = integrate_twist(self.pose, self.velocity, dt)
            self._steps += 1
        return n

    def pose_at(self, now: float) -> np.ndarray:
        """Pose at time `now` within the current step (exact: the step's velocity is constant).

        Call advance(now) first; the physics state itself is not changed (the step's noise
        draw is kept for the step).
        """
        t = self.time
        if t is None or now <= t:
            return self.pose.copy()
        return integrate_twist(self.pose, self._next_velocity(t), min(float(now) - t, self.dt))

    # --- camera ---------------------------------------------------------------------------
    def render(self, pose=None, mono: bool = False) -> np.ndarray:
        """Noise-free image at pose (default: the current pose), BGR or grey if mono."""
        return self.renderer.render(self.pose if pose is None else pose, mono)

    def goal_image(self, mono: bool = False) -> np.ndarray:
        """The noise-free view from the goal pose: the controller's reference image."""
        return self.render(self.scenario.goal, mono)

    def capture(self, now: float, mono: bool = False) -> Frame | None:
        """Advance to `now` and take a frame of the pose at `now`; None if the frame is dropped."""
        self.advance(now)
        pose = self.pose_at(now)
        cfg = self.config
        if cfg.drop_probability > 0 and self._rng.random() < cfg.drop_probability:
            self.dropped_frames += 1
            return None
        if cfg.occlude_target:
            img = self.renderer.blank(mono)
        else:
            img = self.render(pose, mono=mono)
        if cfg.noise_std > 0:
            img = self._add_noise(img, cfg.noise_std)
        return Frame(img, pose, float(now))

    def _add_noise(self, img: np.ndarray, std: float) -> np.ndarray:
        if self._noise_pool is None or self._noise_pool_std != std:
            w, h = self.renderer.size
            z = self._rng.standard_normal(_NOISE_POOL_FRAMES * w * h * 3, dtype=np.float32)
            # Rounded once: round(img + n) = img + round(n) for integer pixels.
            self._noise_pool = np.rint(std * z).astype(np.int16)
            self._noise_pool_std = std
        off = int(self._rng.integers(0, self._noise_pool.size - img.size + 1))
        noise = self._noise_pool[off:off + img.size].reshape(img.shape)
        return cv2.add(img, noise, dtype=cv2.CV_8U)
