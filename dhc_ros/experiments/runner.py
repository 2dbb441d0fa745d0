"""Run the conditions of an experiment over many seeds, in parallel, and summarize them.

Reproducibility: run i of experiment E with --seed S uses the generator
SeedSequence(S, spawn_key=(index of E in NAMES, i)) for the normal's error and the pixel
offsets, and two streams of its own for the optional multiplicative feature noise
(spawn_key=(index, i, 1)) and error of d (spawn_key=(index, i, 2)), so that switching either
on leaves the other draws unchanged. The result of a run depends on nothing else: not on
the number of jobs, the Dask cluster (workers.py), the chunking, the order in which workers
finish, or the other experiments of the same command. OpenCV runs single-threaded in every process, and
the robust fit is seeded before each call (robust_fit.FitConfig.seed).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dhc_ros.experiments.definitions import NAMES, Condition, Experiment, draw_normal_counted, experiment
from dhc_ros.experiments.feature_loop import FeatureCamera, FeatureLoopOptions, LawSpec, Outcome, simulate
from dhc_ros.experiments.workers import Workers, open_workers

__all__ = [
    'ENDS',
    'ExperimentRun',
    'run_experiment',
    'run_one',
    'run_rng',
    'summarize',
    'winner',
]

ENDS = ('reached', 'timeout', 'diverged', 'lost')
_CHUNK = 10
_cameras: dict[tuple[str, str], FeatureCamera] = {}


# The extra streams of a run: spawn_key (experiment, run, stream).
FACTOR_STREAM, D_STREAM = 1, 2


def run_rng(seed: int, experiment_name: str, run: int, stream: int | None = None) -> np.random.Generator:
    """The generator of one run, or of one of its extra streams (see the module docstring)."""
    key = (NAMES.index(experiment_name), run) + (() if stream is None else (stream,))
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def _camera(exp_name: str, cond: Condition) -> FeatureCamera:
    key = (exp_name, cond.key)
    if key not in _cameras:
        _cameras[key] = FeatureCamera(cond.scenario, cond.grid)
    return _cameras[key]


def run_one(exp_name: str, cond_index: int, run: int, seed: int, settings: FeatureLoopOptions, *,
            record: bool = False, noise_free: bool = False) -> tuple[np.ndarray, list[Outcome]]:
    """One closed-loop run of a condition.

    Args:
        exp_name: experiment name (definitions.NAMES).
        cond_index: index of the condition in the experiment.
        run: run index (selects the random numbers).
        seed: the command's --seed.
        settings: simulation settings.
        record: keep the traces of the vehicles.
        noise_free: exact n and no pixel noise (the reference run of a condition).

    Returns:
        The draw (n_hat, shape (3,); d_hat; the number of refused normal draws) and one
        Outcome per law of the condition.
    """
    cond = experiment(exp_name).conditions[cond_index]
    cam = _camera(exp_name, cond)
    rng = run_rng(seed, exp_name, run)
    n_true, d_true = cond.scenario.goal_normal()
    factor_rng = None
    if noise_free:
        n_hat, redraws, noise, d_hat = np.asarray(n_true, dtype=float), 0, (0.0, 0.0), d_true
        settings = dataclasses.replace(settings, feature_factors=None)
    else:
        n_hat, redraws = draw_normal_counted(rng, n_true, cond.n_factors)
        noise, d_hat = cond.pixel_noise, d_true
        if settings.d_factors is not None:
            d_hat = d_true * float(run_rng(seed, exp_name, run, D_STREAM).uniform(*settings.d_factors))
        if settings.feature_factors is not None:
            factor_rng = run_rng(seed, exp_name, run, FACTOR_STREAM)
    vehicles = [LawSpec(law, record=record) for law in cond.laws]
    outs = simulate(cam, vehicles, n_hat, noise, rng, settings, yaw_noise=len(cond.laws) > 1,
                    d_hat=d_hat, factor_rng=factor_rng)
    return Draw(n_hat, d_hat, redraws), outs


@dataclass(frozen=True)
class Draw:
    """What a run drew once: the normal and distance the laws used, and refused normal draws."""

    n_hat: np.ndarray
    d_hat: float
    redraws: int


def _row(run: int, draw: Draw, outs: list[Outcome]) -> dict:
    n_hat = draw.n_hat
    return {
        'run': run, 'n_hat': [float(n_hat[0]), float(n_hat[2])], 'd_hat': float(draw.d_hat),
        'normal_redraws': draw.redraws,
        'vehicles': [{'end': o.end, 'time': o.time, 'error': [float(v) for v in o.error],
                      'steps': o.steps, 'fit_failures': o.fit_failures, 'jitter': o.jitter(),
                      'yaw_noise': o.yaw_noise()} for o in outs],
    }


def _work(task: tuple) -> tuple[tuple[int, int], list[dict]]:
    exp_name, cond_index, start, stop, seed, settings = task
    rows = []
    for run in range(start, stop):
        draw, outs = run_one(exp_name, cond_index, run, seed, settings)
        rows.append(_row(run, draw, outs))
    return (cond_index, start), rows


def _task_key(task: tuple) -> tuple[int, int]:
    return task[1], task[2]


@dataclass
class ExperimentRun:
    """The per-run rows of every condition of one experiment, and how long they took."""

    experiment: Experiment
    rows: list[list[dict]]  # per condition, per run (in run order)
    noise_free: list[dict]  # per condition, the reference run's row
    wall_s: float
    settings: FeatureLoopOptions = dataclasses.field(default_factory=FeatureLoopOptions)


def run_experiment(name: str, runs: int, seed: int, settings: FeatureLoopOptions,
                   progress: Callable[[int], None] | None = None,
                   workers: Workers | None = None) -> ExperimentRun:
    """Run every condition of an experiment `runs` times.

    Args:
        name: experiment name.
        runs: runs per condition, >= 1.
        seed: base seed.
        settings: simulation settings.
        progress: called with the number of runs just finished.
        workers: where the runs run (workers.open_workers; reused across experiments);
            None: in this process.
    """
    if runs < 1:
        raise ValueError(f'runs must be >= 1, got {runs}')
    exp = experiment(name)
    t0 = time.perf_counter()
    tasks = [(name, ci, start, min(start + _CHUNK, runs), seed, settings)
             for ci in range(len(exp.conditions)) for start in range(0, runs, _CHUNK)]
    rows: list[list[dict | None]] = [[None] * runs for _ in exp.conditions]
    with contextlib.ExitStack() as stack:
        if workers is None:
            workers = stack.enter_context(open_workers(jobs=1))
        # Results come in any order; each lands at its (condition, start).
        for (ci, start), chunk in workers.run(_work, tasks, _task_key):
            rows[ci][start:start + len(chunk)] = chunk
            if progress:
                progress(len(chunk))
    noise_free = []
    for ci in range(len(exp.conditions)):
        draw, outs = run_one(name, ci, 0, seed, settings, noise_free=True)
        noise_free.append(_row(0, draw, outs))
    return ExperimentRun(exp, rows, noise_free, time.perf_counter() - t0, settings)


def cpu_count() -> int:
    """CPUs this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (not Linux)
        return os.cpu_count() or 1


# --- summaries ------------------------------------------------------------------------------

def _mean(values) -> float | None:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.mean(v)) if v else None


def _vehicle_summary(vs: list[dict]) -> dict:
    ends = {e: sum(v['end'] == e for v in vs) for e in ENDS}
    err = np.abs(np.array([v['error'] for v in vs]))
    failed = [v for v in vs if v['end'] != 'reached']
    err_f = np.abs(np.array([v['error'] for v in failed])) if failed else None
    times = [v['time'] for v in vs if v['end'] == 'reached']
    return {
        'reached': ends['reached'], 'not_reached': len(vs) - ends['reached'],
        'convergence_rate': ends['reached'] / len(vs), 'ends': ends,
        'mean_dx': float(err[:, 0].mean()), 'mean_dy': float(err[:, 1].mean()),
        'mean_dpsi': float(err[:, 2].mean()),
        'not_reached_mean_dx': float(err_f[:, 0].mean()) if failed else None,
        'not_reached_mean_dy': float(err_f[:, 1].mean()) if failed else None,
        'not_reached_mean_dpsi': float(err_f[:, 2].mean()) if failed else None,
        'mean_time_to_goal_s': _mean(times),
        'median_time_to_goal_s': float(np.median(times)) if times else None,
        'max_time_to_goal_s': float(max(times)) if times else None,
        'fit_failures': int(sum(v['fit_failures'] for v in vs)),
        'mean_yaw_rate_jitter': _mean(v['jitter'] for v in vs),
        'mean_yaw_rate_noise': _mean(v['yaw_noise'] for v in vs),
    }


def winner(cd: dict, ch: dict, tie_s: float | None = None) -> tuple[str, bool]:
    """Table II's verdict for one run of C_D (cd) against C_H (ch).

    Returns ('cd_wins' | 'cd_closest' | 'ch_wins' | 'ch_closest' | 'tie', decided_by_distance).
    The winner converges first; if neither converged, the one nearer the goal at the end is
    'closest'. Arrival times closer than tie_s (the crossing resolution of arrival
    'crossing') are a 'tie': no tie-break. With tie_s None (arrival 'step'), arrivals in the
    same step go to the one nearer the goal (decided_by_distance).
    """
    cd_in, ch_in = cd['end'] == 'reached', ch['end'] == 'reached'
    d_cd, d_ch = float(np.linalg.norm(cd['error'])), float(np.linalg.norm(ch['error']))
    if cd_in and ch_in:
        dt = cd['time'] - ch['time']
        if tie_s is not None:
            if abs(dt) <= tie_s:
                return 'tie', False
            return ('cd_wins' if dt < 0 else 'ch_wins'), False
        if dt != 0:
            return ('cd_wins' if dt < 0 else 'ch_wins'), False
    if cd_in != ch_in:
        return ('cd_wins' if cd_in else 'ch_wins'), False
    if d_cd == d_ch:
        return 'tie', True
    if cd_in:
        return ('cd_wins' if d_cd < d_ch else 'ch_wins'), True
    return ('cd_closest' if d_cd < d_ch else 'ch_closest'), True


def _tie_s(settings: FeatureLoopOptions) -> float | None:
    return settings.arrival_resolution if settings.arrival == 'crossing' else None


def _outside_17(cond: Condition, rows: list[dict]) -> dict:
    """Runs whose n_hat puts the start outside condition (17), 0 < gamma_hat - alpha_0 < pi.

    That is condition (17) of Theorem 1 evaluated with n_hat instead of n, at the start.
    """
    alpha0 = cond.scenario.start[2] - cond.scenario.goal[2]
    sel = [r for r in rows if not 0.0 < math.atan2(r['n_hat'][1], r['n_hat'][0]) - alpha0 < math.pi]
    return {'runs': len(sel), 'reached': sum(r['vehicles'][0]['end'] == 'reached' for r in sel)}


def _redraws(rows: list[dict]) -> dict:
    """How many normal draws were refused (n_hat3 <= 0) and drawn again, never run or counted."""
    return {'redrawn_draws': int(sum(r['normal_redraws'] for r in rows)),
            'runs_with_a_redraw': int(sum(r['normal_redraws'] > 0 for r in rows))}


def _win_share_by_n3(cond: Condition, rows: list[dict], tie_s: float | None) -> dict:
    """C_D's share of the wins split by the factor on n3 (C_D's translation gain is ~1/f3)."""
    n3 = cond.scenario.goal_normal()[0][2]
    out = {}
    for name, below in (('f3<1', True), ('f3>=1', False)):
        sel = [r for r in rows if (r['n_hat'][1] / n3 < 1.0) == below]
        wins = sum(winner(r['vehicles'][0], r['vehicles'][1], tie_s)[0] in ('cd_wins', 'cd_closest')
                   for r in sel)
        out[name] = {'runs': len(sel), 'cd_wins': wins, 'cd_share': wins / len(sel) if sel else None}
    return out


def summarize(result: ExperimentRun) -> list[dict]:
    """The table rows of an experiment: one dict per condition (see docs/experiments.md)."""
    tie_s = _tie_s(result.settings)
    dt = result.settings.dt
    out = []
    for cond, rows, ref in zip(result.experiment.conditions, result.rows, result.noise_free,
                               strict=True):
        entry = {'key': cond.key, 'label': cond.label, 'runs': len(rows), 'condition': cond.describe(),
                 'noise_free_run': [{'law': law, 'end': v['end'], 'time_s': v['time']}
                                    for law, v in zip(cond.laws, ref['vehicles'], strict=True)],
                 'normal_redraws': _redraws(rows)}
        per_law = {law: _vehicle_summary([r['vehicles'][i] for r in rows])
                   for i, law in enumerate(cond.laws)}
        if len(cond.laws) == 1:
            entry.update(per_law[cond.laws[0]])
            entry['start_outside_17_for_n_hat'] = _outside_17(cond, rows)
        else:
            counts = dict.fromkeys(('cd_wins', 'cd_closest', 'ch_wins', 'ch_closest', 'tie'), 0)
            by_distance = within_step = 0
            for r in rows:
                cd, ch = r['vehicles'][0], r['vehicles'][1]
                verdict, dist = winner(cd, ch, tie_s)
                counts[verdict] += 1
                if dist and verdict in ('cd_wins', 'ch_wins'):
                    by_distance += 1
                if cd['end'] == ch['end'] == 'reached' and abs(cd['time'] - ch['time']) < dt:
                    within_step += 1
            entry.update({k: counts[k] for k in ('cd_wins', 'cd_closest', 'ch_wins', 'ch_closest')})
            entry['ties'] = counts['tie']
            entry['wins_decided_by_distance_same_step'] = by_distance
            entry['arrivals_less_than_one_step_apart'] = within_step
            entry['cd_win_share'] = (counts['cd_wins'] + counts['cd_closest']) / len(rows)
            entry['cd_win_share_by_n3_factor'] = _win_share_by_n3(cond, rows, tie_s)
            entry['cd'] = per_law['direct']
            entry['ch'] = per_law['decomposition']
            # Mean deviations of the row: both controllers' (the table has one run per row).
            for k in ('mean_dx', 'mean_dy', 'mean_dpsi'):
                entry[k] = {'cd': per_law['direct'][k], 'ch': per_law['decomposition'][k]}
        out.append(entry)
    return out
