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

The camera can be made to look like a real one (docs/simulator.md, "Camera realism"; all off
by default, and then the images are the ideal pinhole renders bit for bit): a mount on the
vehicle (offset and tilt, core/camera_mount.py), lens distortion (core/lens.py's model, by
remapping a pinhole render with maps computed once), Gaussian blur and vignetting (the optics:
also in the goal image), and a slow exposure drift and sensor noise (per frame only).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.lens import Lens
from dhc_ros.core.render import PlaneRenderer, WorldRenderer
from dhc_ros.core.scenario import Scenario
from dhc_ros.core.vehicle import BaseDynamics, Limits, VelocityLoop, integrate_twist, saturate

__all__ = ['Frame', 'SimConfig', 'Simulator']

# Noise is drawn once into a pool this many frames long and each frame reads a window at a
# random offset: per frame it costs one saturating add instead of ~10 ms of normal draws.
_NOISE_POOL_FRAMES = 4
# The pinhole canvas that a distorted image is remapped from covers at most this many times
# the image's width and height (a strong fisheye sees far beyond its pinhole view; the rest
# of its view is background).
_MAX_CANVAS = 3.0
# The offset drifts with a period this many times the gain's (the golden ratio: the two never
# lock into one pattern).
_OFFSET_PERIOD_RATIO = (1 + 5 ** 0.5) / 2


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
        seed: seed of the noise and frame-drop generator.
        blur_sigma: standard deviation of a Gaussian blur of the image (px; 0: off).
        vignetting: darkening of the image corners, as a fraction (0: off): brightness falls
            as 1 - vignetting (r / r_corner)^2 with r the distance from the principal point.
        exposure_gain: amplitude of the slow gain drift, as a fraction (0: off).
        exposure_offset: amplitude of the slow offset drift, grey levels (0: off).
        exposure_period: period of the gain drift (s); the offset's is 1.618 times as long.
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
    # --- camera realism (issue 14 item 7): all off by default -------------------------------
    blur_sigma: float = 0.0
    vignetting: float = 0.0
    exposure_gain: float = 0.0
    exposure_offset: float = 0.0
    exposure_period: float = 10.0

    def __post_init__(self):
        checks = {
            'physics_rate': math.isfinite(self.physics_rate) and self.physics_rate > 0,
            'cmd_timeout': math.isfinite(self.cmd_timeout) and self.cmd_timeout > 0,
            'noise_std': math.isfinite(self.noise_std) and 0 <= self.noise_std <= 255,
            'drop_probability': 0 <= self.drop_probability <= 1,
            'max_catch_up': math.isfinite(self.max_catch_up) and self.max_catch_up > 0,
        }
        checks.update({  # camera realism
            'blur_sigma': math.isfinite(self.blur_sigma) and 0 <= self.blur_sigma <= 50,
            'vignetting': math.isfinite(self.vignetting) and 0 <= self.vignetting <= 1,
            'exposure_gain': math.isfinite(self.exposure_gain) and 0 <= self.exposure_gain < 1,
            'exposure_offset': math.isfinite(self.exposure_offset) and 0 <= self.exposure_offset <= 255,
            'exposure_period': math.isfinite(self.exposure_period) and self.exposure_period > 0,
        })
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
        scenario: start, goal, wall and camera (its K and image size are the delivered image's).
        texture: BGR uint8 texture of the wall, shape (H, W, 3) (unused with a scene).
        config: run-time settings (changeable later with configure()).
        background: grey level of everything that is not the wall.
        mount: the camera's pose on the vehicle (default: at its origin, level, looking along x).
        lens: the camera's distortion (default: none); its K must be the scenario camera's.
        scene: the textured rectangles of a world (core/world.py's World.textured_rects()),
            drawn by a WorldRenderer instead of the scenario's single wall; None (the default):
            the scenario's wall, PlaneRenderer's images bit for bit.
    """

    def __init__(self, scenario: Scenario, texture: np.ndarray | None, config: SimConfig | None = None,
                 background: int = 0, mount: CameraMount | None = None, lens: Lens | None = None,
                 scene=None):
        self.scenario = scenario
        self.scene = None if scene is None else tuple(scene)
        self.renderer = self._renderer(scenario, texture, background, mount)
        self.lens = lens
        self._distortion = None if lens is None or lens.is_pinhole else self._distortion_canvas(
            scenario, texture, background, mount, lens)
        self._vignette: tuple | None = None  # (key, uint8 map)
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
    def _renderer(self, scenario: Scenario, texture, background: int, mount: CameraMount | None):
        if self.scene is None:
            return PlaneRenderer(scenario, texture, background, mount)
        return WorldRenderer(self.scene, scenario.camera, background, mount)

    def _distortion_canvas(self, scenario, texture, background, mount, lens):
        """A pinhole renderer wide enough for the distorted view, and the remap maps (fixed point)."""
        cam = scenario.camera
        if not np.allclose(lens.K, cam.K):
            raise ValueError(f'the lens K {lens.K.tolist()} is not the camera K {cam.K.tolist()}')
        map_x, map_y = lens.distortion_maps(cam.width, cam.height)
        valid = (map_x != -1.0) | (map_y != -1.0)
        if not valid.any():
            raise ValueError(f'the lens {lens.describe()} maps no pixel into the ideal image')
        # The canvas: the bounding box of where the distorted pixels look, within _MAX_CANVAS.
        lo_x = max(math.floor(map_x[valid].min()) - 1, -(_MAX_CANVAS - 1) / 2 * cam.width)
        lo_y = max(math.floor(map_y[valid].min()) - 1, -(_MAX_CANVAS - 1) / 2 * cam.height)
        hi_x = min(math.ceil(map_x[valid].max()) + 2, (_MAX_CANVAS + 1) / 2 * cam.width)
        hi_y = min(math.ceil(map_y[valid].max()) + 2, (_MAX_CANVAS + 1) / 2 * cam.height)
        ox, oy = int(min(lo_x, 0)), int(min(lo_y, 0))
        width, height = int(max(hi_x, cam.width)) - ox, int(max(hi_y, cam.height)) - oy
        canvas_cam = dataclasses.replace(cam, cx=cam.cx - ox, cy=cam.cy - oy, width=width, height=height)
        canvas = self._renderer(dataclasses.replace(scenario, camera=canvas_cam), texture, background, mount)
        mx = np.where(valid, map_x - ox, -1.0).astype(np.float32)
        my = np.where(valid, map_y - oy, -1.0).astype(np.float32)
        # Fixed-point maps: half the remap time of float maps, 1/32 px resolution.
        return canvas, cv2.convertMaps(mx, my, cv2.CV_16SC2)

    def render(self, pose=None, mono: bool = False) -> np.ndarray:
        """Noise-free image at pose (default: the current pose), BGR or grey if mono.

        The optics are in it (mount, distortion, blur, vignetting); the exposure drift and the
        noise, which change from frame to frame, are not.
        """
        pose = self.pose if pose is None else pose
        cfg = self.config
        if self._distortion is None:
            img = self.renderer.render(pose, mono)
        else:
            canvas, (m1, m2) = self._distortion
            bg = (self.renderer.background,) * (1 if mono else 3)
            img = cv2.remap(canvas.render(pose, mono), m1, m2, cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=bg)
        if cfg.blur_sigma > 0:
            img = cv2.GaussianBlur(img, (0, 0), cfg.blur_sigma)
        if cfg.vignetting > 0:
            img = cv2.multiply(img, self._vignette_map(mono, cfg.vignetting), scale=1.0 / 255.0)
        return img

    def _vignette_map(self, mono: bool, strength: float) -> np.ndarray:
        key = (mono, strength)
        if self._vignette is None or self._vignette[0] != key:
            cam = self.scenario.camera
            w, h = self.renderer.size
            u, v = np.meshgrid(np.arange(w) - cam.cx, np.arange(h) - cam.cy)
            corners = np.array([[-cam.cx, -cam.cy], [w - 1 - cam.cx, -cam.cy],
                                [-cam.cx, h - 1 - cam.cy], [w - 1 - cam.cx, h - 1 - cam.cy]])
            r2 = (u * u + v * v) / float(np.max(np.sum(corners ** 2, axis=1)))
            gain = np.rint(255.0 * np.clip(1.0 - strength * r2, 0.0, 1.0)).astype(np.uint8)
            self._vignette = (key, gain if mono else cv2.merge([gain] * 3))
        return self._vignette[1]

    def exposure(self, t: float) -> tuple[float, float]:
        """(gain, offset) of the exposure drift at time t: pixel -> gain * pixel + offset."""
        cfg = self.config
        w = 2 * math.pi * float(t) / cfg.exposure_period
        return (1.0 + cfg.exposure_gain * math.sin(w),
                cfg.exposure_offset * math.sin(w / _OFFSET_PERIOD_RATIO + 1.0))

    def _expose(self, img: np.ndarray, t: float) -> np.ndarray:
        gain, offset = self.exposure(t)
        lut = np.clip(np.rint(np.arange(256) * gain + offset), 0, 255).astype(np.uint8)
        return cv2.LUT(img, lut)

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
        if cfg.exposure_gain > 0 or cfg.exposure_offset > 0:
            img = self._expose(img, now)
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
