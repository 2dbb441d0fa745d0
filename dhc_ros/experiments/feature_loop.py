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

A vehicle has reached the goal when |(x, y, psi) - goal| < l_e (Section IV-A; loop.L_E);
it is lost when fewer than min_points features are measured (it cannot move again: the
command would be zero for ever) or no homography fits them for max_fit_failures steps in a
row, it has diverged when it is farther from the goal than
diverge_factor times its start distance, and it times out at the time limit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from dhc_ros.core.control import ControllerConfig, direct_command
from dhc_ros.core.decomposition import decomposition_command
from dhc_ros.core.homography import plane_in_camera, relative_pose
from dhc_ros.core.loop import L_E
from dhc_ros.core.robust_fit import FitParams, fit_homography
from dhc_ros.core.scenario import Scenario
from dhc_ros.core.vehicle import Limits, integrate_twist

__all__ = [
    'LAWS',
    'FeatureCamera',
    'Outcome',
    'FeatureLoopSettings',
    'Trace',
    'LawSpec',
    'simulate',
]

# 'direct': C_D with alpha_s = 0 (the paper's design choice); 'direct_alpha0': C_D with the
# true alpha_s = alpha_0 = psi - psi_goal (Table I, first row); 'decomposition': C_H.
LAWS = ('direct', 'direct_alpha0', 'decomposition')


@dataclass(frozen=True)
class FeatureLoopSettings:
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
    fit: FitParams = field(default_factory=lambda: FitParams(method='usac_fast', reproj_threshold=5.0,
                                                              refine=False))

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

    @property
    def steps(self) -> int:
        """Number of control steps within the time limit."""
        return int(round(self.time_limit / self.dt))

    def controller(self, n_hat) -> ControllerConfig:
        """The law's configuration with the erroneous normal n_hat (d is exact, see docs)."""
        return ControllerConfig(c1=self.c1, c2=self.c2, n=tuple(float(v) for v in n_hat),
                                limits=self.limits)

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


def simulate(camera: FeatureCamera, vehicles: Sequence[LawSpec], n_hat, noise_range,
             rng: np.random.Generator, settings: FeatureLoopSettings, *,
             yaw_noise: bool = False) -> list[Outcome]:
    """Run the vehicles from the scenario's start until each has reached the goal or failed.

    Args:
        camera: feature points and camera model (its scenario gives start, goal and wall).
        vehicles: one LawSpec per vehicle, all starting at the scenario's start; they share the noise.
        n_hat: the erroneous normal the laws use, shape (3,).
        noise_range: (low, high) of the uniform pixel noise nu_f added to each coordinate.
        rng: the run's random generator (the noise is the only draw).
        settings: simulation settings.
        yaw_noise: also evaluate each law on the exact H to measure the yaw-rate error
            (Outcome.wz_noise_sq); costs one more law evaluation per step.

    Returns:
        One Outcome per vehicle, in order.
    """
    sc = camera.scenario
    goal = np.asarray(sc.goal, dtype=float)
    gx, gy, gpsi = (float(v) for v in sc.goal)
    cfg = settings.controller(n_hat)
    lo, hi = float(noise_range[0]), float(noise_range[1])
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ValueError(f'noise range must be finite with low <= high, got {noise_range}')
    if yaw_noise:
        n_goal, d_goal = plane_in_camera(sc.plane, sc.goal)
        n_over_d = np.asarray(n_goal) / d_goal
    k_mat, fit_params, dt = camera.K, settings.fit, settings.dt
    m = camera.n_points
    far = settings.diverge_factor * math.hypot(sc.start[0] - gx, sc.start[1] - gy)
    poses = [np.asarray(sc.start, dtype=float) for _ in vehicles]
    outs = [Outcome(trace=Trace() if v.record else None) for v in vehicles]
    last_wz = [0.0] * len(vehicles)
    failing = [0] * len(vehicles)  # consecutive steps without a homography
    active = list(range(len(vehicles)))
    n_steps = settings.steps
    for k in range(n_steps + 1):
        t = round(k * dt, 9)  # no 17.400000000000002 in the tables
        still = []
        for i in active:
            pose, out = poses[i], outs[i]
            ex, ey = float(pose[0]) - gx, float(pose[1]) - gy
            epsi = (float(pose[2]) - gpsi + math.pi) % (2.0 * math.pi) - math.pi
            if out.trace is not None:
                out.trace.t.append(t)
                out.trace.poses.append(pose.copy())
            end = None
            if math.sqrt(ex * ex + ey * ey + epsi * epsi) < settings.tolerance:
                end = 'reached'
            elif math.hypot(ex, ey) > far:
                end = 'diverged'
            elif k == n_steps:
                end = 'timeout'
            if end is None:
                still.append(i)
            else:
                out.end, out.time, out.error = end, t, np.array([ex, ey, epsi])
        active = still
        if not active:
            break
        noise = rng.uniform(lo, hi, size=(m, 2))
        still = []
        for i in active:
            out, pose = outs[i], poses[i]
            uv, vis = camera.project(pose)
            if np.count_nonzero(vis) < settings.min_points:
                ex, ey = float(pose[0]) - gx, float(pose[1]) - gy
                epsi = (float(pose[2]) - gpsi + math.pi) % (2.0 * math.pi) - math.pi
                out.end, out.time, out.error = 'lost', t, np.array([ex, ey, epsi])
                continue
            law = vehicles[i].law
            alpha0 = (float(pose[2]) - gpsi + math.pi) % (2.0 * math.pi) - math.pi
            fit = fit_homography(camera.goal_uv[vis], uv[vis] + noise[vis], k_mat, fit_params)
            if fit is None:
                out.fit_failures += 1
                failing[i] += 1
                if failing[i] >= settings.max_fit_failures:
                    ex, ey = float(pose[0]) - gx, float(pose[1]) - gy
                    epsi = (float(pose[2]) - gpsi + math.pi) % (2.0 * math.pi) - math.pi
                    out.end, out.time, out.error = 'lost', t, np.array([ex, ey, epsi])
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
            poses[i] = integrate_twist(pose, u, dt)
            still.append(i)
        active = still
        if not active:
            break
    return outs
