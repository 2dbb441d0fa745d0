"""Closed-loop simulation of Section IV: feature points on the wall, noise, fit, law, vehicle.

One run (simulate) moves one or more vehicles from the scenario's start to its goal. Every
control step, for each vehicle:

1. the camera model projects the fixed feature points on the wall (FeatureCamera): a point
   is measured only if it is in front of the camera and inside the image, in the goal image
   and in the current one;
2. the pixel noise nu_f, drawn uniformly per point and per image coordinate, is added to
   the current measurements (the goal image is the reference and stays exact); in a run with
   several vehicles all of them get the same noise for the same point in the same step
   (Section IV-C: "the feature points are equally disturbed");
3. the pixel homography is fitted by the tracker's own code (robust_fit.fit_homography) and
   normalized to the Euclidean H;
4. the law (the direct law of control.py, or the decomposition baseline of decomposition.py)
   turns H into a saturated twist, computed with the erroneous normal n_hat;
5. the vehicle model (vehicle.integrate_twist) holds the twist for one step.

A vehicle has reached the goal when |(x, y, psi) - goal| < l_e (Section IV-A; core/paper.L_E).
With arrival 'crossing' (the default) the test is on the continuous path: within each step
the vehicle moves on the exact SE(2) arc of the held twist, and the first instant the arc
enters the ball is found to arrival_resolution seconds (first_entry), so two arrivals in
the same step are ordered by their times, not by a tie-break. With arrival 'step' the test
is at the control steps only. A vehicle is lost when fewer than min_points features are
measured (it cannot move again: the command would be zero for ever) or no homography fits
them for max_fit_failures steps in a row, it has diverged when it is farther from the goal
than diverge_factor times its start distance, and it times out at the time limit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from dhc_ros.core.control import ControllerConfig, direct_command
from dhc_ros.core.decomposition import decomposition_command
from dhc_ros.core.homography import plane_in_camera, relative_pose, wrap_angle
from dhc_ros.core.paper import L_E
from dhc_ros.core.robust_fit import FitConfig, fit_homography
from dhc_ros.core.scenario import Scenario
from dhc_ros.core.vehicle import Limits, integrate_twist

__all__ = [
    'ARRIVALS',
    'LAWS',
    'first_entry',
    'FeatureCamera',
    'Outcome',
    'FeatureLoopOptions',
    'Trace',
    'LawSpec',
    'simulate',
]

# 'direct': C_D with alpha_s = 0 (the paper's design choice); 'direct_alpha0': C_D with the
# true alpha_s = alpha_0 = psi - psi_goal (Table I, first row); 'decomposition': C_H.
LAWS = ('direct', 'direct_alpha0', 'decomposition')
# 'crossing': the first instant the continuous path enters the goal ball (resolved below the
# control step); 'step': the first control step whose pose is inside.
ARRIVALS = ('crossing', 'step')


@dataclass(frozen=True)
class FeatureLoopOptions:
    """Every choice of the simulation that the paper leaves open (all experiments share them).

    Attributes:
        dt: control period in seconds: one image, one fit, one command per step, the command
            held over the step (exact integration).
        time_limit: a vehicle that has not reached the goal after this many seconds failed.
        tolerance: l_e of Section IV-A on the Euclidean norm of (dx, dy, dpsi).
        min_z: a point nearer than this to the camera plane (metres) is not measured.
        min_points: fewest measured features for a fit; with fewer the vehicle is lost.
        diverge_factor: a vehicle farther from the goal (x, y) than this many times its start
            distance has diverged; the run ends there instead of at the time limit.
        max_fit_failures: after this many consecutive steps without a homography (the fit
            found none, e.g. all measured points on one line) the vehicle is lost.
        c1, c2: gains of both laws (Theorem 1: both < 0).
        limits: actuator saturation of vx, vy and the yaw rate.
        fit: parameters of robust_fit.fit_homography.
        arrival: 'crossing' (the arrival time is where the path within a step enters the
            ball, to within arrival_resolution) or 'step' (the first control step inside).
        arrival_resolution: seconds; the crossing time is found to within this, and two
            arrivals closer than this are a tie.
        feature_factors: None (default), or (low, high): every current-image coordinate,
            measured from the principal point (i.e. the normalized image coordinate
            m = K^-1 p), is multiplied by an independent factor uniform in [low, high] in every
            step, on top of the condition's pixel offsets: the paper's multiplicative
            feature noise.
        d_factors: None (default: d exact), or (low, high): the laws use d_hat = f_d d with
            f_d uniform in [low, high], drawn once per run (the paper's error on d).
    """

    dt: float = 0.2
    time_limit: float = 60.0
    tolerance: float = L_E
    min_z: float = 0.1
    min_points: int = 8
    diverge_factor: float = 3.0
    max_fit_failures: int = 10
    c1: float = ControllerConfig.c1
    c2: float = ControllerConfig.c2
    limits: Limits = field(default_factory=Limits)
    fit: FitConfig = field(default_factory=lambda: FitConfig(method='usac_fast', reproj_threshold=5.0,
                                                              refine=False))
    arrival: str = 'crossing'
    arrival_resolution: float = 1e-6
    feature_factors: tuple[float, float] | None = None
    d_factors: tuple[float, float] | None = None

    def __post_init__(self):
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f'dt must be finite and > 0, got {self.dt}')
        if not (math.isfinite(self.time_limit) and self.time_limit >= self.dt):
            raise ValueError(f'time_limit must be finite and >= dt, got {self.time_limit}')
        if not (math.isfinite(self.tolerance) and self.tolerance > 0):
            raise ValueError(f'tolerance must be finite and > 0, got {self.tolerance}')
        if not (math.isfinite(self.diverge_factor) and self.diverge_factor > 1.0):
            raise ValueError(f'diverge_factor must be finite and > 1, got {self.diverge_factor}')
        if self.max_fit_failures < 1:
            raise ValueError(f'max_fit_failures must be >= 1, got {self.max_fit_failures}')
        if self.min_points < 4:
            raise ValueError(f'min_points must be >= 4 (a homography needs 4), got {self.min_points}')
        if self.arrival not in ARRIVALS:
            raise ValueError(f'arrival must be one of {ARRIVALS}, got {self.arrival!r}')
        if not (math.isfinite(self.arrival_resolution) and 0 < self.arrival_resolution < self.dt):
            raise ValueError(f'arrival_resolution must be finite, > 0 and < dt, got '
                             f'{self.arrival_resolution}')
        for name in ('feature_factors', 'd_factors'):
            r = getattr(self, name)
            if r is None:
                continue
            if (len(r) != 2 or not all(math.isfinite(v) for v in r) or not 0 < r[0] <= r[1]):
                raise ValueError(f'{name} must be (low, high) with 0 < low <= high, got {r}')

    @property
    def steps(self) -> int:
        """Number of control steps within the time limit."""
        return int(round(self.time_limit / self.dt))

    def controller(self, n_hat, d_hat: float) -> ControllerConfig:
        """The law's configuration with the normal n_hat and the distance d_hat it is given."""
        return ControllerConfig(c1=self.c1, c2=self.c2, n=tuple(float(v) for v in n_hat),
                                d=float(d_hat), limits=self.limits)

    def as_dict(self) -> dict:
        """The settings as plain JSON-ready values."""
        f = self.fit
        return {
            'dt_s': self.dt, 'time_limit_s': self.time_limit, 'steps': self.steps,
            'tolerance_l_e': self.tolerance,
            'min_depth_m': self.min_z, 'min_points': self.min_points,
            'diverge_factor': self.diverge_factor, 'max_fit_failures': self.max_fit_failures,
            'c1': self.c1, 'c2': self.c2,
            'limits': {'vx_max': self.limits.vx_max, 'vy_max': self.limits.vy_max,
                       'wz_max': self.limits.wz_max},
            'fit': {'function': 'dhc_ros.core.robust_fit.fit_homography', 'method': f.method,
                    'reproj_threshold_px': f.reproj_threshold, 'max_iters': f.max_iters,
                    'confidence': f.confidence, 'refine': f.refine, 'seed': f.seed},
            'arrival': self.arrival, 'arrival_resolution_s': self.arrival_resolution,
            'feature_factors': None if self.feature_factors is None else list(self.feature_factors),
            'd_factors': None if self.d_factors is None else list(self.d_factors),
        }


class FeatureCamera:
    """The fixed feature points on the wall and the scenario's camera that measures them.

    The points form a regular grid (columns x rows) over the textured wall (scenario.wall_center,
    scenario.wall_size). Only the points the goal camera sees can ever be matched, so they
    are kept once, with their exact goal pixels.
    """

    def __init__(self, scenario: Scenario, grid: tuple[int, int], min_z: float = 0.1):
        """Lay out the grid (columns, rows) and project it into the goal image.

        Raises:
            ValueError: on a grid with fewer than 2 columns or rows, or if the goal camera sees
                fewer than 4 of the points.
        """
        if len(grid) != 2 or min(grid) < 2:
            raise ValueError(f'grid must be (columns, rows), both >= 2, got {grid}')
        self.scenario = scenario
        cam = scenario.camera
        self.K = cam.K
        self._fx, self._fy, self._cx, self._cy = cam.fx, cam.fy, cam.cx, cam.cy
        self._w, self._h = cam.width, cam.height
        self.min_z = float(min_z)
        a, b, _ = scenario.plane_coefficients
        along = np.array([-b, a, 0.0]) / math.hypot(a, b)  # horizontal direction in the wall
        up = np.array([0.0, 0.0, 1.0])
        cols, rows = grid
        s = np.linspace(-scenario.wall_size[0] / 2, scenario.wall_size[0] / 2, cols)
        z = np.linspace(-scenario.wall_size[1] / 2, scenario.wall_size[1] / 2, rows)
        ss, zz = np.meshgrid(s, z)
        pts = (np.asarray(scenario.wall_center, dtype=float)
               + ss.reshape(-1, 1) * along + zz.reshape(-1, 1) * up)
        uv, vis = self._project(pts, scenario.goal)
        if np.count_nonzero(vis) < 4:
            raise ValueError(f'the goal camera sees {np.count_nonzero(vis)} of the {pts.shape[0]} '
                             f'feature points; a homography needs at least 4')
        self.all_points = pts
        self.points = pts[vis]  # (M, 3) world points visible from the goal
        self.goal_uv = uv[vis]  # (M, 2) their exact goal pixels

    @property
    def n_points(self) -> int:
        """Number M of features in the goal image."""
        return int(self.points.shape[0])

    def _project(self, pts: np.ndarray, pose) -> tuple[np.ndarray, np.ndarray]:
        # Camera coordinates with the axes of homography.camera_rotation(psi), written out:
        # this runs once per vehicle and step (a test checks it against camera_rotation).
        x, y, psi = float(pose[0]), float(pose[1]), float(pose[2])
        c, s = math.cos(psi), math.sin(psi)
        dx, dy = pts[:, 0] - x, pts[:, 1] - y
        z = c * dx + s * dy
        vis = z > self.min_z
        with np.errstate(divide='ignore', invalid='ignore'):
            inv_z = 1.0 / z
            u = self._fx * (s * dx - c * dy) * inv_z + self._cx
            v = self._fy * -pts[:, 2] * inv_z + self._cy
        vis &= (u >= 0.0) & (u <= self._w - 1) & (v >= 0.0) & (v <= self._h - 1)
        return np.column_stack([u, v]), vis

    def project(self, pose) -> tuple[np.ndarray, np.ndarray]:
        """Exact pixels (M, 2) of the goal's features from a pose, and which are measured (M,)."""
        return self._project(self.points, pose)


@dataclass(frozen=True)
class LawSpec:
    """How simulate() drives one of its vehicles: the law (one of LAWS), and whether to keep its trace.

    Not a vehicle: the vehicle is the pose that simulate() integrates; several LawSpecs in one
    run are several vehicles that see the same noise.
    """

    law: str
    record: bool = False

    def __post_init__(self):
        if self.law not in LAWS:
            raise ValueError(f'law must be one of {LAWS}, got {self.law!r}')


@dataclass
class Trace:
    """Poses and commands of a recorded vehicle: poses (K + 1, 3), commands (K, 3), t (K + 1,)."""

    t: list = field(default_factory=list)
    poses: list = field(default_factory=list)
    commands: list = field(default_factory=list)

    def arrays(self) -> dict:
        """The trace as arrays."""
        return {'t': np.asarray(self.t), 'poses': np.asarray(self.poses).reshape(-1, 3),
                'commands': np.asarray(self.commands).reshape(-1, 3)}


@dataclass
class Outcome:
    """How one vehicle's run ended.

    Attributes:
        end: 'reached', 'timeout', 'diverged' (farther than diverge_factor times the start
            distance) or 'lost' (too few features, or no homography for max_fit_failures
            steps in a row).
        time: when the run ended (s).
        error: (dx, dy, dpsi) from the goal at the end, shape (3,).
        steps: control steps taken.
        fit_failures: steps where the fit found no homography (the command was zero).
        dwz_sq: sum over steps k >= 1 of (wz_k - wz_{k-1})^2, the yaw-rate jitter's numerator.
        wz_noise_sq: sum over steps of (wz_k - wz_k(exact H))^2: the yaw-rate error due to the
            measurement (same pose, same law, homography from the true poses).
        trace: the recorded trace, or None.
    """

    end: str = 'timeout'
    time: float = 0.0
    error: np.ndarray = field(default_factory=lambda: np.zeros(3))
    steps: int = 0
    fit_failures: int = 0
    dwz_sq: float = 0.0
    wz_noise_sq: float = 0.0
    trace: Trace | None = None

    @property
    def reached(self) -> bool:
        """Whether the goal was reached."""
        return self.end == 'reached'

    @property
    def distance(self) -> float:
        """|(dx, dy, dpsi)| at the end."""
        return float(np.linalg.norm(self.error))

    def jitter(self) -> float:
        """RMS of the successive differences of the yaw-rate command, rad/s (nan if < 2 steps)."""
        return math.sqrt(self.dwz_sq / (self.steps - 1)) if self.steps > 1 else math.nan

    def yaw_noise(self) -> float:
        """RMS of the yaw-rate command's error due to the measurement, rad/s (nan if no step)."""
        return math.sqrt(self.wz_noise_sq / self.steps) if self.steps > 0 else math.nan


def _command(law: str, h: np.ndarray, cfg: ControllerConfig, alpha0: float):
    if law == 'decomposition':
        return decomposition_command(h, cfg)
    return direct_command(h, cfg, alpha_s=alpha0 if law == 'direct_alpha0' else 0.0)


def first_entry(f: Callable[[float], float], a: float, fa: float, b: float, fb: float,
                lipschitz: float, resolution: float) -> float | None:
    """The first tau in (a, b] with f(tau) < 0, to within resolution, or None if there is none.

    f must be Lipschitz with the given constant and f(a) >= 0. An interval [u, w] holds no
    zero crossing when (f(u) + f(w) - L (w - u)) / 2 >= 0: that is the least value f can take
    between u and w given its two ends and its slope bound. Intervals that cannot be ruled out
    are halved, the earlier half first, down to the resolution; so the returned tau is a point
    with f(tau) < 0 no more than resolution after the first crossing. A dip below zero that is
    narrower than the resolution and not seen at a sample point can be missed.
    """
    if fb < 0.0 and b - a <= resolution:
        return b
    stack = [(a, fa, b, fb)]
    while stack:
        u, fu, w, fw = stack.pop()
        if fw >= 0.0 and fu + fw - lipschitz * (w - u) >= 0.0:
            continue  # no crossing in [u, w]
        if w - u <= resolution:
            if fw < 0.0:
                return w
            continue
        m = 0.5 * (u + w)
        fm = f(m)
        stack.append((m, fm, w, fw))
        stack.append((u, fu, m, fm))  # popped first: the earlier half
    return None


def _goal_error(pose, gx: float, gy: float, gpsi: float) -> np.ndarray:
    return np.array([float(pose[0]) - gx, float(pose[1]) - gy,
                     wrap_angle(float(pose[2]) - gpsi)])


def _crossing(prev_pose, u, dt: float, f_prev: float, f_now: float, goal, tolerance: float,
              resolution: float) -> tuple[float, np.ndarray] | None:
    """(tau, pose) where the arc from prev_pose under the held twist u first enters the ball.

    |d(x, y, psi)/dt| = sqrt(vx^2 + vy^2 + wz^2) for a body twist (the rotation keeps the
    length of (vx, vy)), and the distance to the goal (with psi wrapped) is 1-Lipschitz in the
    state, so f(tau) = |e(tau)| - l_e has that Lipschitz constant.
    """
    lip = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    if f_now >= 0.0 and f_prev + f_now - lip * dt >= 0.0:
        return None  # cheap certificate: the step cannot have entered the ball

    def f(tau: float) -> float:
        return float(np.linalg.norm(_goal_error(integrate_twist(prev_pose, u, tau), *goal))) - tolerance

    tau = first_entry(f, 0.0, f_prev, dt, f_now, lip, resolution)
    if tau is None:
        return None
    return tau, integrate_twist(prev_pose, u, tau)


class _Run:
    """One simulate() call: its fixed set-up and the state of its vehicles between steps.

    A control step has two phases, check_ends() and steer(), each looping over the active vehicles
    itself with the set-up in local names: two calls per step, none per vehicle.
    """

    def __init__(self, camera: FeatureCamera, vehicles: Sequence[LawSpec], n_hat, noise_range,
                 settings: FeatureLoopOptions, yaw_noise: bool, d_hat: float | None,
                 factor_rng: np.random.Generator | None):
        sc = camera.scenario
        self.camera, self.vehicles, self.settings, self.yaw_noise = camera, vehicles, settings, yaw_noise
        self.goal = np.asarray(sc.goal, dtype=float)
        gx, gy, gpsi = (float(v) for v in sc.goal)
        self.gx, self.gy, self.gpsi = gx, gy, gpsi
        n_goal, d_goal = plane_in_camera(sc.plane, sc.goal)
        self.cfg = settings.controller(n_hat, d_goal if d_hat is None else d_hat)
        lo, hi = float(noise_range[0]), float(noise_range[1])
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f'noise range must be finite with low <= high, got {noise_range}')
        self.lo, self.hi = lo, hi
        self.factors = settings.feature_factors
        if self.factors is not None and factor_rng is None:
            raise ValueError('settings.feature_factors needs a factor_rng')
        self.n_over_d = np.asarray(n_goal) / d_goal if yaw_noise else None
        self.principal = np.array([camera.K[0, 2], camera.K[1, 2]])
        self.m = camera.n_points
        self.crossing = settings.arrival == 'crossing'
        self.n_steps = settings.steps
        self.far = settings.diverge_factor * math.hypot(sc.start[0] - gx, sc.start[1] - gy)
        self.poses = [np.asarray(sc.start, dtype=float) for _ in vehicles]
        self.outs = [Outcome(trace=Trace() if v.record else None) for v in vehicles]
        self.last_wz = [0.0] * len(vehicles)
        self.failing = [0] * len(vehicles)  # consecutive steps without a homography
        # Per vehicle: (pose at the start of the current step, twist held over it), and |e| - l_e
        # at that pose; None before the first step.
        self.held: list[tuple | None] = [None] * len(vehicles)
        self.f_start = [0.0] * len(vehicles)
        self.active = list(range(len(vehicles)))

    def check_ends(self, k: int, t: float) -> bool:
        """End the vehicles that are in the goal ball, diverged or out of time at step k (time t).

        Returns whether any vehicle is still active.
        """
        poses, outs, held, f_start = self.poses, self.outs, self.held, self.f_start
        gx, gy, gpsi, far = self.gx, self.gy, self.gpsi, self.far
        crossing, n_steps, s = self.crossing, self.n_steps, self.settings
        dt, tol, res = s.dt, s.tolerance, s.arrival_resolution
        still = []
        for i in self.active:
            pose, out = poses[i], outs[i]
            err = _goal_error(pose, gx, gy, gpsi)
            f_now = float(np.linalg.norm(err)) - tol
            end, t_end = None, t
            if crossing and held[i] is not None:
                prev, u = held[i]
                hit = _crossing(prev, u, dt, f_start[i], f_now, (gx, gy, gpsi), tol, res)
                if hit is not None:
                    tau, pose = hit
                    end, t_end = 'reached', round(k * dt - dt + tau, 9)
                    err = _goal_error(pose, gx, gy, gpsi)
            elif f_now < 0.0:
                end = 'reached'
            if end is None:
                if math.hypot(err[0], err[1]) > far:
                    end = 'diverged'
                elif k == n_steps:
                    end = 'timeout'
            if out.trace is not None:
                out.trace.t.append(t_end)
                out.trace.poses.append(np.array(pose, dtype=float))
            if end is None:
                still.append(i)
                f_start[i] = f_now
            else:
                out.end, out.time, out.error = end, t_end, err
        self.active = still
        return bool(still)

    def steer(self, t: float, noise: np.ndarray, scale: np.ndarray | None) -> bool:
        """Measure, fit, command and move every active vehicle over one step from time t.

        noise and scale are the step's pixel offsets and feature factors, shared by the vehicles.
        Returns whether any vehicle is still active.
        """
        camera, vehicles, poses, outs = self.camera, self.vehicles, self.poses, self.outs
        last_wz, failing, held, cfg = self.last_wz, self.failing, self.held, self.cfg
        gx, gy, gpsi, goal = self.gx, self.gy, self.gpsi, self.goal
        principal, n_over_d, yaw_noise = self.principal, self.n_over_d, self.yaw_noise
        s = self.settings
        k_mat, fit_params, dt = camera.K, s.fit, s.dt
        min_points, max_failures = s.min_points, s.max_fit_failures
        still = []
        for i in self.active:
            out, pose = outs[i], poses[i]
            uv, vis = camera.project(pose)
            if np.count_nonzero(vis) < min_points:
                out.end, out.time, out.error = 'lost', t, _goal_error(pose, gx, gy, gpsi)
                continue
            law = vehicles[i].law
            alpha0 = wrap_angle(float(pose[2]) - gpsi)
            measured = uv if scale is None else principal + (uv - principal) * scale
            fit = fit_homography(camera.goal_uv[vis], measured[vis] + noise[vis], k_mat, fit_params)
            if fit is None:
                out.fit_failures += 1
                failing[i] += 1
                if failing[i] >= max_failures:
                    out.end, out.time, out.error = 'lost', t, _goal_error(pose, gx, gy, gpsi)
                    continue
                u = (0.0, 0.0, 0.0)
            else:
                failing[i] = 0
                c = _command(law, fit.H, cfg, alpha0)
                u = (c.vx, c.vy, c.wz)
            if yaw_noise:
                rot, tr = relative_pose(goal, pose)
                exact = _command(law, rot + np.outer(tr, n_over_d), cfg, alpha0)  # Eq. 3
                out.wz_noise_sq += (u[2] - exact.wz) ** 2
            if out.steps > 0:
                out.dwz_sq += (u[2] - last_wz[i]) ** 2
            last_wz[i] = u[2]
            out.steps += 1
            if out.trace is not None:
                out.trace.commands.append(u)
            held[i] = (pose, u)
            poses[i] = integrate_twist(pose, u, dt)
            still.append(i)
        self.active = still
        return bool(still)


def simulate(camera: FeatureCamera, vehicles: Sequence[LawSpec], n_hat, noise_range,
             rng: np.random.Generator, settings: FeatureLoopOptions, *,
             yaw_noise: bool = False, d_hat: float | None = None,
             factor_rng: np.random.Generator | None = None) -> list[Outcome]:
    """Run the vehicles from the scenario's start until each has reached the goal or failed.

    Args:
        camera: feature points and camera model (its scenario gives start, goal and wall).
        vehicles: one LawSpec per vehicle, all starting at the scenario's start; they share the noise.
        n_hat: the erroneous normal the laws use, shape (3,).
        noise_range: (low, high) of the uniform pixel noise nu_f added to each coordinate.
        rng: the run's random generator (the pixel offsets are its only draw).
        settings: simulation settings.
        yaw_noise: also evaluate each law on the exact H to measure the yaw-rate error
            (Outcome.wz_noise_sq); costs one more law evaluation per step.
        d_hat: the distance the laws use; None: the exact d of the goal camera.
        factor_rng: the generator of the multiplicative feature noise (settings.feature_factors);
            a stream of its own, so that switching it on leaves the pixel offsets unchanged.

    Returns:
        One Outcome per vehicle, in order.
    """
    run = _Run(camera, vehicles, n_hat, noise_range, settings, yaw_noise, d_hat, factor_rng)
    lo, hi, m, factors, dt = run.lo, run.hi, run.m, run.factors, settings.dt
    scale = None
    for k in range(run.n_steps + 1):
        t = round(k * dt, 9)  # no 17.400000000000002 in the tables
        if not run.check_ends(k, t):
            break
        noise = rng.uniform(lo, hi, size=(m, 2))
        if factors is not None:
            scale = factor_rng.uniform(factors[0], factors[1], size=(m, 2))
        if not run.steer(t, noise, scale):
            break
    return run.outs
