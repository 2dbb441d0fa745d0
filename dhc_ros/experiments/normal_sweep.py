"""`dhc experiments normal-estimate`: the law with the online normal estimate, on random walls.

Each run draws a wall (gamma uniform over [20, 160] deg, d uniform in [2, 6] m) seen by the goal
camera at (0, 0, 0), and a start inside condition (17); three vehicles then drive from that start
with the same pixel noise (Section IV-C's "equally disturbed"):

* exact: the law with the true n and d (n_source parameter);
* apriori: a 40 % wrong a-priori normal, n_hat = (f1 n1, 0, f3 n3) with f1, f3 each 0.6 or 1.4
  (the extremes of IV-A), and d = 1 (the user who knows neither);
* estimate: n_source estimate with odometry (the true poses), starting from the same wrong
  n_hat and d = 1 as its initial guess.

Each vehicle runs controller_node's own data path (behavior.supervisor.CommandSupervisor), fed by
the feature-point homographies of feature_loop (projection, pixel noise, the tracker's robust
fit). Run i uses SeedSequence(seed, spawn_key=(SEED_KEY, i)) for its scenario and noise, so the
numbers do not depend on the number of workers, and run i is the same scenario at every noise
level (common random numbers). Not part of `dhc experiments all` (see docs/experiments.md for its
run time).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

from dhc_ros.behavior.supervisor import CommandSupervisor
from dhc_ros.core.homography import plane_in_camera
from dhc_ros.core.paper import L_E
from dhc_ros.core.robust_fit import fit_homography
from dhc_ros.core.scenario import CAMERAS, Scenario
from dhc_ros.core.vehicle import integrate_twist
from dhc_ros.experiments import report, runner
from dhc_ros.experiments.feature_loop import FeatureCamera, FeatureLoopOptions
from dhc_ros.experiments.figures import new_figure
from dhc_ros.params.controller_params import TABLE, ControllerSettings

__all__ = ['LEVELS', 'NAME', 'VEHICLES', 'draw_scenario', 'run', 'run_one', 'summarize']

NAME = 'normal-estimate'
SEED_KEY = 1000  # spawn_key[0]; definitions.NAMES indices are small, so no run shares a stream
LEVELS = ((-0.1, 0.1), (-0.2, 0.25), (-0.5, 0.5), (-0.75, 0.75), (-1.0, 1.0), (-2.0, 2.0))  # Table II
VEHICLES = ('exact', 'apriori', 'estimate')
GAMMA_DEG = (20.0, 160.0)
D_RANGE = (2.0, 6.0)
START_DISTANCE = (3.0, 6.0)  # from the goal, m
START_BEARING_DEG = 60.0  # start direction within this of the goal's normal line (either side)
START_YAW_DEG = 30.0
MARGIN_17_DEG = 5.0  # 0 < gamma - alpha_0 < pi with this margin
MIN_START_FEATURES = 20
TIME_LIMIT = 120.0  # s: d = 1 on a 6 m wall makes the a-priori vehicle up to 6 times slower
CHECKPOINTS_M = (0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0)  # odometry travel at which n's error is read
_CHUNK = 10


def run_rng(seed: int, run: int) -> np.random.Generator:
    """The generator of run `run` (see the module docstring)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(SEED_KEY, run)))


def draw_scenario(rng: np.random.Generator) -> tuple[Scenario, FeatureCamera, int]:
    """A random wall and start inside (17) that the start camera sees; and how many redraws."""
    cam_model = CAMERAS['tum_freiburg1']
    for redraws in range(1000):
        gamma = math.radians(rng.uniform(*GAMMA_DEG))
        d = rng.uniform(*D_RANGE)
        # Goal camera at psi = 0: camera x = -world y, z = world x, so n = (cos g, 0, sin g) is
        # the world direction (sin g, -cos g).
        n_w = np.array([math.sin(gamma), -math.cos(gamma)])
        r = rng.uniform(*START_DISTANCE)
        bearing = math.radians(rng.uniform(-START_BEARING_DEG, START_BEARING_DEG))
        yaw = math.radians(rng.uniform(-START_YAW_DEG, START_YAW_DEG))
        cb, sb = math.cos(bearing), math.sin(bearing)
        back = -n_w * r
        start = (cb * back[0] - sb * back[1], sb * back[0] + cb * back[1], yaw)
        margin = math.radians(MARGIN_17_DEG)
        if not margin < gamma - yaw < math.pi - margin:  # (17) at the start
            continue
        foot = n_w * d
        sc = Scenario(goal=(0.0, 0.0, 0.0), start=start, plane_coefficients=(n_w[0], n_w[1], -d),
                      wall_center=(foot[0], foot[1], 0.0), wall_size=(30.0, 8.0), camera=cam_model)
        if sc.plane.signed_distance((start[0], start[1], 0.0)) > -1.0:  # 1 m in front of the wall
            continue
        try:
            cam = FeatureCamera(sc, (61, 17))
        except ValueError:
            continue
        if np.count_nonzero(cam.project(start)[1]) < MIN_START_FEATURES:
            continue
        return sc, cam, redraws
    raise RuntimeError('no scenario in 1000 draws')  # pragma: no cover


def _settings(loop: FeatureLoopOptions, n, d: float, source: str) -> ControllerSettings:
    p = dict(TABLE.defaults(), c1=loop.c1, c2=loop.c2, n=[float(v) for v in n], d=float(d),
             vx_max=loop.limits.vx_max, vy_max=loop.limits.vy_max, wz_max=loop.limits.wz_max,
             n_source=source, use_odom=source == 'estimate', stop_at_goal=False,
             # One H per step of dt: the watchdog must not fire between steps.
             timeout=max(0.5, 2.0 * loop.dt))
    return ControllerSettings.from_parameters(p)


def _angle_deg(a, b) -> float:
    c = abs(float(np.dot(a, b))) / float(np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(min(1.0, c)))


def run_one(run: int, level: int, seed: int, loop: FeatureLoopOptions) -> dict:
    """One run at noise level `level`: the scenario, and each vehicle's end, time and estimate."""
    rng = run_rng(seed, run)
    sc, cam, redraws = draw_scenario(rng)
    n_true, d_true = plane_in_camera(sc.plane, sc.goal)
    f = rng.choice([0.6, 1.4], size=2)
    n_hat = np.array([f[0] * n_true[0], 0.0, f[1] * n_true[2]])
    noise_rng = np.random.default_rng(rng.integers(2 ** 63))
    lo, hi = LEVELS[level]
    sups = {'exact': CommandSupervisor(_settings(loop, n_true, d_true, 'parameter')),
            'apriori': CommandSupervisor(_settings(loop, n_hat, 1.0, 'parameter')),
            'estimate': CommandSupervisor(_settings(loop, n_hat, 1.0, 'estimate'))}
    goal = np.asarray(sc.goal, dtype=float)
    start = np.asarray(sc.start, dtype=float)
    poses = {v: start.copy() for v in VEHICLES}
    travel = dict.fromkeys(VEHICLES, 0.0)
    out = {v: {'end': 'timeout', 'time': TIME_LIMIT} for v in VEHICLES}
    est_info = {'trusted_time': None, 'trusted_travel': None, 'trusted_error_deg': None,
                'd_trusted_time': None, 'checkpoints_deg': [None] * len(CHECKPOINTS_M)}
    far = loop.diverge_factor * float(np.linalg.norm(start[:2]))
    active = list(VEHICLES)
    dt = loop.dt
    steps = int(round(TIME_LIMIT / dt))
    for k in range(steps + 1):
        t = round(k * dt, 9)
        still = []
        for v in active:
            e = poses[v] - goal
            e[2] = (e[2] + math.pi) % (2.0 * math.pi) - math.pi
            if float(np.linalg.norm(e)) < L_E:
                out[v] = {'end': 'reached', 'time': t}
            elif float(np.linalg.norm(e[:2])) > far:
                out[v] = {'end': 'diverged', 'time': t}
            elif k == steps:
                out[v] = {'end': 'timeout', 'time': t}
            else:
                still.append(v)
        active = still
        if not active:
            break
        noise = noise_rng.uniform(lo, hi, size=(cam.n_points, 2))
        still = []
        for v in active:
            pose = poses[v]
            uv, vis = cam.project(pose)
            if np.count_nonzero(vis) < loop.min_points:
                out[v] = {'end': 'lost', 'time': t}
                continue
            fit = fit_homography(cam.goal_uv[vis], uv[vis] + noise[vis], cam.K, loop.fit)
            u = (0.0, 0.0, 0.0)
            if fit is not None:
                up = sups[v].on_homography(fit.H, int(round(t * 1e9)), odom=tuple(pose))
                if up.command is not None:
                    u = (up.command.vx, up.command.vy, up.command.wz)
                if v == 'estimate' and up.estimate is not None:
                    _note_estimate(est_info, up.estimate, n_true, t, travel[v])
            new = integrate_twist(pose, u, dt)
            travel[v] += float(np.linalg.norm(new[:2] - pose[:2]))
            poses[v] = new
            still.append(v)
        active = still
        if not active:
            break
    final = sups['estimate'].estimator.estimate
    return {
        'run': run, 'level': level, 'redraws': redraws,
        'gamma_deg': math.degrees(math.atan2(n_true[2], n_true[0])), 'd': float(d_true),
        'start': [float(x) for x in start], 'n_hat_error_deg': _angle_deg(n_hat, n_true),
        'vehicles': out,
        'estimate': {**est_info, 'final_error_deg': None if final.n is None else _angle_deg(final.n, n_true),
                     'final_trustworthy': final.trustworthy,
                     'final_d_rel_error': None if final.d is None else final.d / d_true - 1.0,
                     'final_n_std_deg': final.n_std_deg},
    }


def _trusted_share(readings) -> float:
    """Share of finite readings (trusted estimates) among the runs with a reading (nan: untrusted)."""
    seen = [r for r in readings if r is not None]
    return sum(math.isfinite(r) for r in seen) / len(seen) if seen else math.nan


def _note_estimate(info: dict, est, n_true, t: float, travel: float) -> None:
    if est.trustworthy and info['trusted_time'] is None:
        info.update(trusted_time=t, trusted_travel=travel, trusted_error_deg=_angle_deg(est.n, n_true))
    if est.d_trustworthy and info['d_trusted_time'] is None:
        info['d_trusted_time'] = t
    for i, c in enumerate(CHECKPOINTS_M):
        if info['checkpoints_deg'][i] is None and travel >= c:
            # The law's n at this travel: the estimate if trusted, else still the guess (None).
            info['checkpoints_deg'][i] = _angle_deg(est.n, n_true) if est.trustworthy else math.nan


def _work(task) -> tuple[tuple[int, int], list[dict]]:
    level, start, stop, seed, loop = task
    return (level, start), [run_one(r, level, seed, loop) for r in range(start, stop)]


def _task_key(task) -> tuple[int, int]:
    return task[0], task[1]


def _stats(values) -> dict:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {'n': 0, 'mean': None, 'median': None, 'p95': None, 'max': None}
    return {'n': int(v.size), 'mean': float(v.mean()), 'median': float(np.median(v)),
            'p95': float(np.percentile(v, 95)), 'max': float(v.max())}


def summarize(rows_by_level: list[list[dict]]) -> list[dict]:
    """Per noise level: convergence and time per vehicle, the time ratio, the estimate's accuracy."""
    out = []
    for level, rows in enumerate(rows_by_level):
        entry = {'level': level, 'pixel_noise_px': list(LEVELS[level]), 'runs': len(rows)}
        for v in VEHICLES:
            ends = [r['vehicles'][v]['end'] for r in rows]
            times = [r['vehicles'][v]['time'] for r in rows if r['vehicles'][v]['end'] == 'reached']
            entry[v] = {'reached': ends.count('reached'), 'rate': ends.count('reached') / len(rows),
                        'ends': {e: ends.count(e) for e in ('reached', 'timeout', 'diverged', 'lost')},
                        'time_s': _stats(times)}
        both = [r for r in rows if r['vehicles']['exact']['end'] == 'reached']
        for v in ('apriori', 'estimate'):
            ratios = [r['vehicles'][v]['time'] / r['vehicles']['exact']['time'] if
                      r['vehicles'][v]['end'] == 'reached' else math.inf for r in both]
            entry[f'{v}_time_ratio'] = {
                **_stats([x for x in ratios if math.isfinite(x)]),
                'within_2x': sum(x <= 2.0 for x in ratios) / len(both) if both else None}
        est = [r['estimate'] for r in rows]
        entry['estimate_accuracy'] = {
            'trusted_runs': sum(e['trusted_time'] is not None for e in est),
            'trusted_time_s': _stats(e['trusted_time'] for e in est),
            'trusted_travel_m': _stats(e['trusted_travel'] for e in est),
            'error_at_trust_deg': _stats(e['trusted_error_deg'] for e in est),
            'final_error_deg': _stats(e['final_error_deg'] for e in est if e['final_trustworthy']),
            'final_d_rel_error_abs': _stats(abs(e['final_d_rel_error']) for e in est
                                            if e['final_d_rel_error'] is not None),
            'checkpoints_m': list(CHECKPOINTS_M),
            'checkpoint_error_deg': [_stats(e['checkpoints_deg'][i] for e in est)
                                     for i in range(len(CHECKPOINTS_M))],
            # Of the runs that travelled that far (a run that reached the goal sooner has no
            # reading there), the share whose law uses the estimate.
            'checkpoint_trusted_share': [_trusted_share([e['checkpoints_deg'][i] for e in est])
                                         for i in range(len(CHECKPOINTS_M))],
        }
        entry['a_priori_n_error_deg'] = _stats(r['n_hat_error_deg'] for r in rows)
        entry['scenario_redraws'] = int(sum(r['redraws'] for r in rows))
        out.append(entry)
    return out


def _f(v, digits=1) -> str:
    return '-' if v is None else f'{v:.{digits}f}'


def markdown(summary: list[dict], runs: int) -> str:
    """The results table."""
    head = ('| nu_f (px) | reached exact / apriori / estimate | median time exact / apriori / estimate (s) '
            '| estimate within 2x exact | median ratio estimate/exact | apriori within 2x | '
            'trusted after (median m, s) | n error at trust (median / p95 / max deg) | '
            'final n error (median / max deg) | final d error (median / max %) |')
    lines = [f'# Normal estimate on random walls ({runs} runs per noise level)', '', head,
             '|' + '---|' * 10]
    for e in summary:
        a = e['estimate_accuracy']
        lines.append('| [{:g}, {:g}] | {} / {} / {} | {} / {} / {} | {:.1f} % | {} | {:.1f} % | {}, {} | '
                     '{} / {} / {} | {} / {} | {} / {} |'.format(
                         *e['pixel_noise_px'], e['exact']['reached'], e['apriori']['reached'],
                         e['estimate']['reached'], _f(e['exact']['time_s']['median']),
                         _f(e['apriori']['time_s']['median']), _f(e['estimate']['time_s']['median']),
                         100 * (e['estimate_time_ratio']['within_2x'] or 0.0),
                         _f(e['estimate_time_ratio']['median'], 2),
                         100 * (e['apriori_time_ratio']['within_2x'] or 0.0),
                         _f(a['trusted_travel_m']['median'], 2), _f(a['trusted_time_s']['median']),
                         _f(a['error_at_trust_deg']['median'], 2), _f(a['error_at_trust_deg']['p95'], 2),
                         _f(a['error_at_trust_deg']['max'], 2), _f(a['final_error_deg']['median'], 2),
                         _f(a['final_error_deg']['max'], 2),
                         _f(None if a['final_d_rel_error_abs']['median'] is None
                            else 100 * a['final_d_rel_error_abs']['median'], 2),
                         _f(None if a['final_d_rel_error_abs']['max'] is None
                            else 100 * a['final_d_rel_error_abs']['max'], 2)))
    return '\n'.join(lines) + '\n'


def write_figure(path: str, summary: list[dict]) -> None:
    """Median and 95th percentile of the law's n error against odometry travel, per noise level."""
    fig = new_figure((11, 4.2))
    axes = fig.subplots(1, 2)
    for e in summary:
        a = e['estimate_accuracy']
        x = a['checkpoints_m']
        label = 'nu_f [{:g}, {:g}]'.format(*e['pixel_noise_px'])
        med = [np.nan if s['median'] is None else s['median'] for s in a['checkpoint_error_deg']]
        p95 = [np.nan if s['p95'] is None else s['p95'] for s in a['checkpoint_error_deg']]
        line, = axes[0].plot(x, med, 'o-', label=label)
        axes[0].plot(x, p95, '--', color=line.get_color())
        axes[1].plot(x, [100 * v for v in a['checkpoint_trusted_share']], 'o-', label=label)
    axes[0].set_yscale('log')
    axes[0].set_xlabel('odometry travel from the start (m)')
    axes[0].set_ylabel('angle between estimate and true n (deg)')
    axes[0].set_title('error of the trusted estimate: median (solid), 95th pct (dashed)', fontsize=9)
    axes[1].set_xlabel('odometry travel from the start (m)')
    axes[1].set_ylabel('runs with a trustworthy estimate (%)')
    axes[1].set_title('runs that travelled that far: share whose law uses the estimate', fontsize=9)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.savefig(path)


def run(args: argparse.Namespace, loop: FeatureLoopOptions, workers) -> int:
    """Run the experiment with the command line of `dhc experiments` and write its outputs.

    `workers` (experiments.workers.open_workers) run the chunks; the caller opens and closes them.
    """
    import platform

    from tqdm import tqdm

    t0 = time.perf_counter()
    tasks = [(lv, s, min(s + _CHUNK, args.runs), args.seed, loop)
             for lv in range(len(LEVELS)) for s in range(0, args.runs, _CHUNK)]
    rows: list[list[dict]] = [[None] * args.runs for _ in LEVELS]
    with tqdm(total=args.runs * len(LEVELS), unit='run', disable=args.no_progress,
             file=sys.stderr, dynamic_ncols=True, desc=NAME) as bar:
        # Results come in any order; each lands at its (level, start).
        for (level, start), chunk in workers.run(_work, tasks, _task_key):
            rows[level][start:start + len(chunk)] = chunk
            bar.update(len(chunk))
    wall = time.perf_counter() - t0
    summary = summarize(rows)
    text = markdown(summary, args.runs)
    with report.output_dir(args.out) as tmp:
        with open(os.path.join(tmp, f'{NAME}.md'), 'w') as f:
            f.write(text)
        write_figure(os.path.join(tmp, 'normal_estimate_accuracy.png'), summary)
        report.write_json(os.path.join(tmp, report.MARKER), {
            'command': ['dhc', 'experiments', NAME, '--runs', str(args.runs), '--seed', str(args.seed),
                        *workers.command()],
            'name': NAME, 'runs': args.runs, 'seed': args.seed, **workers.describe(),
            'settings': {**loop.as_dict(), 'time_limit_s': TIME_LIMIT, 'gamma_deg': GAMMA_DEG,
                         'd_m': D_RANGE, 'start_distance_m': START_DISTANCE,
                         'start_bearing_deg': START_BEARING_DEG, 'start_yaw_deg': START_YAW_DEG,
                         'margin_17_deg': MARGIN_17_DEG, 'min_start_features': MIN_START_FEATURES,
                         'vehicles': {'exact': 'true n and d', 'apriori': 'n factors 0.6 or 1.4 on n1, '
                                      'n3, d = 1', 'estimate': 'n_source estimate with odometry, initial '
                                      'guess = apriori'},
                         'seeding': f'run i: SeedSequence(seed, spawn_key=({SEED_KEY}, i)), the same '
                                    'scenario at every noise level'},
            'timing': {'wall_s': wall, 'cpus': runner.cpu_count(), 'platform': platform.platform()},
            'levels': summary,
            'runs_detail': rows,
        })
    print(text)
    print(f'wrote {os.path.abspath(args.out)} in {time.perf_counter() - t0:.1f} s ({workers})',
          file=sys.stderr)
    return 0
