"""`dhc experiments convergence`: the P law against the scheduled law (issue 25), side by side.

Every run of a condition drives several vehicles from the same start with the same draw of n_hat
and the same pixel noise in every step (common random numbers, as Section IV-C's "equally
disturbed"). Each vehicle is controller_node's own data path (behavior.supervisor.
CommandSupervisor, built from the node's parameter table with `convergence_law` p or scheduled),
fed at 30 Hz by feature_loop's feature-point homographies (projection, pixel noise, the tracker's
robust fit), and runs until the supervisor's `goal_reached` turns true (the goal test on the
measured H, ||H - I||_F < goal_tolerance for goal_consecutive frames), the features are lost, it
diverges or the time limit passes.

Two phases, the same run indices and random numbers in both:
1. the sweep: the P law at SWEEP_GAINS (c1 = c2 = c) on the first `sweep_runs` runs; per
   condition the best gain is the fastest median time to goal_reached among the gains that reach
   it at least as often as the P law at the default gains does;
2. the comparison, on all runs: 'p' (c = -0.5, the defaults), 'p_best' (that condition's best
   gain) and 'scheduled' (the defaults of convergence_*), and any vehicles given with `--vehicle
   NAME=FILE` (extra_vehicles: controller_node's parameters from a ROS parameter file), on the
   same runs, noise and data path.

The conditions are the paper's: IV-A (n factors [0.6, 1.4], no pixel noise), IV-B (factors
[0.8, 1.2], nu_f in [-1, 1] px, alpha_s = 0 and alpha_s from H) and IV-C (factors [0.9, 1.1], the
six pixel-noise levels). The conditions take the scenario, the grid and run i's random numbers
of the existing experiments (runner.run_rng with their names): run i here sees the n_hat of run i
there. IV-B's alpha_s = alpha_0 (ground truth, not something a node has) becomes alpha_mode
estimated, alpha_s read from H and n_hat, which is what controller_node can do.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
import time
from dataclasses import dataclass, replace

import numpy as np

from dhc_ros.behavior.supervisor import CommandSupervisor
from dhc_ros.core.control import homography_error
from dhc_ros.core.convergence import law_command, minimum_time_bound
from dhc_ros.core.homography import relative_pose, wrap_angle
from dhc_ros.core.paper import L_E
from dhc_ros.core.robust_fit import fit_homography
from dhc_ros.core.vehicle import Limits, integrate_twist
from dhc_ros.experiments import report, runner
from dhc_ros.experiments.definitions import draw_normal_counted, experiment
from dhc_ros.experiments.feature_loop import FeatureCamera, FeatureLoopOptions
from dhc_ros.experiments.figures import new_figure
from dhc_ros.params.controller_params import TABLE, ControllerSettings
from dhc_ros.params.files import load_parameter_files, overrides_for
from dhc_ros.params.unknown import unknown_parameter_warnings

__all__ = ['CONDITIONS', 'DEFAULT_DT', 'EXPERIMENT_SET', 'LAWS', 'NAME', 'SWEEP_GAINS', 'Vehicle',
           'best_gains', 'extra_vehicles', 'markdown', 'run', 'run_one', 'summarize']

NAME = 'convergence'
DEFAULT_DT = 1.0 / 30.0  # the simulated camera's rate: the goal test counts frames at it
TIME_LIMIT = 60.0
SWEEP_GAINS = (-1.0, -2.0, -5.0, -10.0, -20.0)
DEFAULT_GAIN = -0.5
NEAR_GOAL_S = 1.0  # the jitter window: the last second before goal_reached
_CHUNK = 5
# The comparison's own vehicles, in the tables' order; `--vehicle` names must differ from them.
LAWS = ('p', 'p_best', 'scheduled')
# Parameters the experiment sets for every vehicle: the condition's n_hat, the exact d and its
# alpha_mode, a watchdog that does not fire between two steps, and the camera on the base (the
# simulated camera is the base: a mount would map the twists for a camera it does not have). A
# --vehicle file that sets one is refused rather than silently overridden: its author would
# believe the value was used.
EXPERIMENT_SET = ('n', 'd', 'alpha_mode', 'timeout', 'camera_mount')
_VEHICLE_NAME = re.compile(r'[A-Za-z0-9][A-Za-z0-9_.+-]*')


@dataclass(frozen=True)
class Cond:
    """One condition: an existing experiment's condition, and the alpha_mode of its vehicles."""

    key: str
    label: str
    section: str
    experiment: str  # definitions' experiment whose condition, scenario and random numbers it takes
    index: int
    alpha_mode: str = 'zero'


def _conditions() -> tuple[Cond, ...]:
    out = [Cond('IV-A', 'IV-A: n factors [0.6, 1.4], no pixel noise', 'IV-A', 'normal-error', 0),
           Cond('IV-B,alpha_s=0', 'IV-B: alpha_s = 0, factors [0.8, 1.2], nu_f [-1, 1] px', 'IV-B',
                'alpha', 1),
           Cond('IV-B,alpha_s=est', 'IV-B: alpha_s from H (for alpha_0), factors [0.8, 1.2], nu_f [-1, 1] px',
                'IV-B', 'alpha', 0, 'estimated')]
    for i, c in enumerate(experiment('compete').conditions):
        if c.paper:  # the paper's six levels (not the exact-n repeats)
            lo, hi = c.pixel_noise
            out.append(Cond(f'IV-C,{c.key}', f'IV-C: factors [0.9, 1.1], nu_f [{lo:g}, {hi:g}] px', 'IV-C',
                            'compete', i))
    return tuple(out)


CONDITIONS = _conditions()


@dataclass(frozen=True)
class Vehicle:
    """One vehicle of a run: a name, the convergence law, the gains c1 = c2 = gain, other parameters.

    params: further controller parameters (name, value) pairs, e.g. (('convergence_gain_near', 2.0),).
    """

    name: str
    law: str
    gain: float = DEFAULT_GAIN
    params: tuple = ()


def settings_for(v: Vehicle, n_hat, d: float, alpha_mode: str, dt: float,
                 **convergence) -> ControllerSettings:
    """controller_node's settings of a vehicle: the table's defaults, its gains, params, law, n_hat and d.

    v.params come after the gains (a --vehicle file's c1, c2 win over v.gain) and before what
    the experiment sets (EXPERIMENT_SET, which extra_vehicles refuses in a file).

    Raises:
        ParameterError (a ValueError): a value controller_node would refuse, naming it.
    """
    p = dict(TABLE.defaults(), c1=v.gain, c2=v.gain)
    p.update(v.params)
    p.update(n=[float(x) for x in n_hat], d=float(d), alpha_mode=alpha_mode, convergence_law=v.law,
             # One H per step: the watchdog must not fire between steps.
             timeout=max(0.5, 2.0 * dt), **convergence)
    return ControllerSettings.from_parameters(p)


def extra_vehicles(specs) -> tuple[tuple[Vehicle, ...], list[str]]:
    """The vehicles of `--vehicle NAME=FILE` options, and warnings for the files' unknown names.

    FILE is a ROS parameter file (`/**:` or `controller_node:` then `ros__parameters:`), read as
    controller_node reads it: its values override the table's defaults (convergence_law among
    them, default p; c1 and c2 default to the P law's -0.5); names only other dhc_ros nodes declare
    are ignored, as the node ignores them, and names no node declares are returned as warnings.
    Each file is checked as a run would use it, so a bad value stops the command before any run.

    Raises:
        ValueError: naming the option and what is wrong: not NAME=FILE, a name that is taken or
            not a plain word, a missing or malformed file, a parameter the experiment sets itself
            (EXPERIMENT_SET), or a value controller_node would refuse.
    """
    vehicles: list[Vehicle] = []
    warnings: list[str] = []
    sc = experiment(CONDITIONS[0].experiment).conditions[CONDITIONS[0].index].scenario
    n_true, d_true = sc.goal_normal()
    for spec in specs or ():
        name, sep, path = str(spec).partition('=')
        if not sep or not name or not path:
            raise ValueError(f'--vehicle {spec!r}: expected NAME=FILE')
        if not _VEHICLE_NAME.fullmatch(name) or name in LAWS or name.startswith('p@'):
            raise ValueError(f'--vehicle {spec!r}: the name must be letters, digits and _.+- and differ '
                             f'from {", ".join(LAWS)} (and the sweep\'s p@GAIN)')
        if any(v.name == name for v in vehicles):
            raise ValueError(f'--vehicle {spec!r}: the name {name!r} is given twice')
        try:
            over = overrides_for('/' + TABLE.node, load_parameter_files([path]))
        except ValueError as exc:  # ParameterFileError: names the file
            raise ValueError(f'--vehicle {name}: {exc}') from None
        fixed = [k for k in EXPERIMENT_SET if k in over]
        if fixed:
            raise ValueError(f'--vehicle {name}: {path} sets {", ".join(fixed)}, which the experiment sets '
                             'for every vehicle (the run\'s n_hat, the exact d, the condition\'s alpha_mode, '
                             'a watchdog longer than a step, the camera on the base): remove them from '
                             'the file')
        warnings += [f'--vehicle {name}: {w}' for w in unknown_parameter_warnings(TABLE.node, over)]
        params = {k: v for k, v in over.items() if k in TABLE.names}
        v = Vehicle(name, params.pop('convergence_law', 'p'), DEFAULT_GAIN, tuple(sorted(params.items())))
        try:
            settings_for(v, n_true, d_true, 'zero', DEFAULT_DT)
        except ValueError as exc:
            raise ValueError(f'--vehicle {name}: {path}: {exc}') from None
        vehicles.append(v)
    return tuple(vehicles), warnings


_cameras: dict[str, FeatureCamera] = {}  # per process


def _cam(cond: Cond) -> FeatureCamera:
    if cond.key not in _cameras:
        c = experiment(cond.experiment).conditions[cond.index]
        _cameras[cond.key] = FeatureCamera(c.scenario, c.grid)
    return _cameras[cond.key]


def run_one(cond_index: int, run: int, seed: int, vehicles: tuple[Vehicle, ...], dt: float = DEFAULT_DT,
            loop: FeatureLoopOptions | None = None, record: bool = False) -> dict:
    """One run of a condition: every vehicle from the start with the run's n_hat and pixel noise.

    Returns a JSON-ready dict: the n_hat, and per vehicle its end ('reached': goal_reached turned
    true; 'timeout', 'lost', 'diverged'), time_goal (s, goal_reached), time_le (s, first step
    within l_e on the ground truth; None if never), final position and yaw error at the end,
    overshoot (m, how far x and y went beyond the goal, per axis toward the side away from the
    start), and the near-goal jitter of the last NEAR_GOAL_S before goal_reached: noise_v,
    noise_wz (RMS of the command minus the same law's command for the exact H at the same pose)
    and std_v, std_wz (standard deviation of |(vx, vy)| and wz). With record, also the traces
    (t, pose error norm, ||H - I||_F of the measured H).
    """
    loop = loop or FeatureLoopOptions()
    cond = CONDITIONS[cond_index]
    base = experiment(cond.experiment).conditions[cond.index]
    sc = base.scenario
    cam = _cam(cond)
    rng = runner.run_rng(seed, cond.experiment, run)
    n_true, d_true = sc.goal_normal()
    n_hat, _ = draw_normal_counted(rng, n_true, base.n_factors)
    lo, hi = base.pixel_noise
    sups = [CommandSupervisor(settings_for(v, n_hat, d_true, cond.alpha_mode, dt)) for v in vehicles]
    goal = np.asarray(sc.goal, dtype=float)
    start = np.asarray(sc.start, dtype=float)
    away = np.sign(goal[:2] - start[:2])  # the direction of approach on x and y
    n_over_d = np.asarray(n_true) / d_true
    far = loop.diverge_factor * float(np.linalg.norm(start[:2] - goal[:2]))
    k_near = max(1, int(round(NEAR_GOAL_S / dt)))
    state = [{'pose': start.copy(), 'end': None, 'time_goal': None, 'time_le': None, 'over': np.zeros(2),
              'cmds': [], 'exact': [], 'trace': [] if record else None} for _ in vehicles]
    steps = int(round(TIME_LIMIT / dt))
    active = list(range(len(vehicles)))
    for k in range(steps + 1):
        t = round(k * dt, 9)
        noise = rng.uniform(lo, hi, size=(cam.n_points, 2)) if hi > lo or lo != 0.0 else None
        still = []
        for i in active:
            st, pose = state[i], state[i]['pose']
            e = pose - goal
            e[2] = wrap_angle(float(e[2]))
            if st['time_le'] is None and float(np.linalg.norm(e)) < L_E:
                st['time_le'] = t
            st['over'] = np.maximum(st['over'], away * e[:2])
            if float(np.linalg.norm(e[:2])) > far:
                st['end'] = 'diverged'
            elif k == steps:
                st['end'] = 'timeout'
            if st['end'] is not None:
                st['time_goal'] = t
                continue
            uv, vis = cam.project(pose)
            if np.count_nonzero(vis) < loop.min_points:
                st['end'], st['time_goal'] = 'lost', t
                continue
            meas = uv[vis] if noise is None else uv[vis] + noise[vis]
            fit = fit_homography(cam.goal_uv[vis], meas, cam.K, loop.fit)
            u = (0.0, 0.0, 0.0)
            if fit is not None:
                sup = sups[i]
                up = sup.on_homography(fit.H, int(round(t * 1e9)))
                if up.goal_reached:
                    st['end'], st['time_goal'] = 'reached', t
                    if record:
                        st['trace'].append((t, float(np.linalg.norm(e)), homography_error(fit.H)))
                    continue
                if up.command is not None:
                    u = (up.command.vx, up.command.vy, up.command.wz)
                rot, tr = relative_pose(goal, pose)
                ex = law_command(sup.settings.convergence_law, rot + np.outer(tr, n_over_d), sup.law_config(),
                                 None, sup.settings.convergence)
                st['exact'].append((ex.vx, ex.vy, ex.wz))
                st['cmds'].append(u)
                if len(st['cmds']) > k_near:
                    del st['cmds'][0], st['exact'][0]
                if record:
                    st['trace'].append((t, float(np.linalg.norm(e)), homography_error(fit.H)))
            st['pose'] = integrate_twist(pose, u, dt)
            still.append(i)
        active = still
        if not active:
            break
    return {'run': run, 'n_hat': [float(n_hat[0]), float(n_hat[2])],
            'vehicles': {v.name: _result(st, goal) for v, st in zip(vehicles, state, strict=True)}}


def _result(st: dict, goal: np.ndarray) -> dict:
    """One vehicle's entry of run_one from its state at the end (see run_one)."""
    e = st['pose'] - goal
    e[2] = wrap_angle(float(e[2]))
    c = np.array(st['cmds'], dtype=float).reshape(-1, 3)
    x = np.array(st['exact'], dtype=float).reshape(-1, 3)
    near = st['end'] == 'reached' and len(c) > 1
    d = c - x
    entry = {'end': st['end'], 'time_goal': st['time_goal'], 'time_le': st['time_le'],
             'position_error': float(np.hypot(e[0], e[1])), 'yaw_error': abs(float(e[2])),
             'overshoot': [float(o) for o in st['over']],
             'noise_v': float(np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2))) if near else None,
             'noise_wz': float(np.sqrt(np.mean(d[:, 2] ** 2))) if near else None,
             'std_v': float(np.std(np.hypot(c[:, 0], c[:, 1]))) if near else None,
             'std_wz': float(np.std(c[:, 2])) if near else None}
    if st['trace'] is not None:
        entry['trace'] = st['trace']
    return entry


def _work(task) -> tuple[tuple[int, int, str], list[dict]]:
    phase, ci, start, stop, seed, vehicles, dt, loop = task
    return (phase, ci, start), [run_one(ci, r, seed, vehicles, dt, loop) for r in range(start, stop)]


def _task_key(task) -> tuple[int, int, str]:
    return task[0], task[1], task[2]


def _median(values) -> float | None:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.median(v)) if v else None


def law_summary(rows: list[dict], name: str) -> dict:
    """Per law of a condition: success, the medians of the times, errors, overshoot and jitter."""
    vs = [r['vehicles'][name] for r in rows]
    ok = [v for v in vs if v['end'] == 'reached']
    ends = [v['end'] for v in vs]
    over = [math.hypot(*v['overshoot']) for v in vs]
    return {
        'runs': len(vs), 'reached': len(ok), 'rate': len(ok) / len(vs) if vs else math.nan,
        'reached_le': sum(v['time_le'] is not None for v in vs),
        'ends': {e: ends.count(e) for e in ('reached', 'timeout', 'lost', 'diverged')},
        'time_goal_median': _median(v['time_goal'] for v in ok),
        'time_goal_p95': float(np.percentile([v['time_goal'] for v in ok], 95)) if ok else None,
        'time_le_median': _median(v['time_le'] for v in vs),
        'position_error_median': _median(v['position_error'] for v in ok),
        'position_error_max': max((v['position_error'] for v in ok), default=None),
        'overshoot_median': _median(over), 'overshoot_max': max(over, default=None),
        **{k: _median(v[k] for v in ok) for k in ('noise_v', 'noise_wz', 'std_v', 'std_wz')},
    }


def best_gains(sweep_rows: list[list[dict]]) -> list[dict]:
    """Per condition, the sweep's gains (runs, reached, median time) and the best one.

    The best is the fastest median time to goal_reached among the gains whose success count is at
    least that of the P law at the default gains on the same runs; the default itself if none is.
    """
    out = []
    for rows in sweep_rows:
        table = {_gain_name(g): law_summary(rows, _gain_name(g)) for g in (DEFAULT_GAIN,) + SWEEP_GAINS}
        need = table[_gain_name(DEFAULT_GAIN)]['reached']
        ok = [(s['time_goal_median'], g) for g in SWEEP_GAINS
              for s in (table[_gain_name(g)],) if s['reached'] >= need and s['time_goal_median'] is not None]
        best = min(ok)[1] if ok else DEFAULT_GAIN
        out.append({'best_gain': best, 'gains': {k: {'reached': s['reached'], 'runs': s['runs'],
                                                      'time_goal_median': s['time_goal_median']}
                                                  for k, s in table.items()}})
    return out


def _gain_name(g: float) -> str:
    return f'p@{g:g}'


def summarize(rows: list[list[dict]], best: list[dict], bounds: dict, extras=()) -> list[dict]:
    """The comparison's rows: per condition the laws, ratios to P and the bound, the targets.

    extras: the names of the --vehicle vehicles, summarized like the laws, with their ratios to P
    and to P best (the targets are the scheduled law's).
    """
    out = []
    for cond, cond_rows, b in zip(CONDITIONS, rows, best, strict=True):
        laws = {name: law_summary(cond_rows, name) for name in LAWS + tuple(extras)}
        p, pb, s = laws['p'], laws['p_best'], laws['scheduled']

        def ratio(a, c, key):
            return None if a[key] is None or not c[key] else a[key] / c[key]

        entry = {'key': cond.key, 'label': cond.label, 'runs': len(cond_rows), 'best_gain': b['best_gain'],
                 'laws': laws, 'bound_s': bounds['goal'], 'bound_le_s': bounds['l_e'],
                 'scheduled_over_p': ratio(s, p, 'time_goal_median'),
                 'scheduled_over_p_best': ratio(s, pb, 'time_goal_median'),
                 'jitter_ratio': {k: ratio(s, p, k) for k in ('noise_v', 'noise_wz', 'std_v', 'std_wz')},
                 'extras': {name: {'over_p': ratio(laws[name], p, 'time_goal_median'),
                                   'over_p_best': ratio(laws[name], pb, 'time_goal_median'),
                                   'noise_v_over_p': ratio(laws[name], p, 'noise_v')} for name in extras}}
        jit = [entry['jitter_ratio'][k] for k in ('noise_v', 'noise_wz')]
        entry['targets'] = {
            'time_le_0.7_p': (entry['scheduled_over_p'] or math.inf) <= 0.7,
            'below_p_best': (entry['scheduled_over_p_best'] or math.inf) < 1.0,
            'success_ge_p': s['reached'] >= p['reached'],
            'success_ge_p_best': s['reached'] >= pb['reached'],
            # No pixel noise (IV-A): the noise of the commands is ~0 for every law; None is met.
            'jitter_le_1.5_p': all(r is None or r <= 1.5 for r in jit),
        }
        out.append(entry)
    return out


def _ms(x):
    return None if x is None else 1e3 * x


def _f(v, digits=2) -> str:
    return '-' if v is None else f'{v:.{digits}f}'


def markdown(summary: list[dict], runs: int, sweep_runs: int) -> str:
    """The comparison table and the targets' table."""
    b = summary[0]
    lines = [f'# Convergence: P law against the scheduled law ({runs} runs per condition; the P sweep '
             f'{sweep_runs} runs)', '',
             f'Lower bound on the minimum time from the start (any law, the saturation limits): '
             f'{b["bound_s"]:.3f} s to the goal, {b["bound_le_s"]:.3f} s to within l_e.', '',
             '| condition | law | goal_reached | l_e | median to l_e (s) | median to goal_reached (s) | '
             '/ bound | / P | final position error (median / max, m) | overshoot (median / max, m) | '
             'near-goal noise v (mm/s), wz (mrad/s) | near-goal std v (mm/s), wz (mrad/s) |',
             '|' + '---|' * 12]
    for e in summary:
        p_t = e['laws']['p']['time_goal_median']
        for name in LAWS + tuple(e['extras']):
            s = e['laws'][name]
            label = {'p': f'P, c = {DEFAULT_GAIN:g}', 'p_best': f'P best, c = {e["best_gain"]:g}',
                     'scheduled': '**scheduled**'}.get(name, f'`--vehicle {name}`')
            t = s['time_goal_median']
            lines.append(
                f'| {e["label"] if name == "p" else ""} | {label} | {s["reached"]}/{s["runs"]} | '
                f'{s["reached_le"]}/{s["runs"]} | {_f(s["time_le_median"])} | {_f(t)} | '
                f'{_f(None if t is None else t / e["bound_s"], 3)} | '
                f'{_f(None if t is None or not p_t else t / p_t, 3)} | '
                f'{_f(s["position_error_median"], 4)} / {_f(s["position_error_max"], 4)} | '
                f'{_f(s["overshoot_median"], 3)} / {_f(s["overshoot_max"], 3)} | '
                f'{_f(_ms(s["noise_v"]), 1)}, {_f(_ms(s["noise_wz"]), 1)} | '
                f'{_f(_ms(s["std_v"]), 1)}, {_f(_ms(s["std_wz"]), 1)} |')
    lines += ['', '| condition | scheduled / P (<= 0.7) | scheduled / P best (< 1) | success >= P and '
              'P best | noise v, wz / P (<= 1.5) | std v, wz / P |', '|---|---|---|---|---|---|']
    for e in summary:
        tg, j = e['targets'], e['jitter_ratio']
        lines.append(f'| {e["label"]} | {_f(e["scheduled_over_p"], 3)} '
                     f'{"yes" if tg["time_le_0.7_p"] else "no"} | '
                     f'{_f(e["scheduled_over_p_best"], 3)} {"yes" if tg["below_p_best"] else "no"} | '
                     f'{"yes" if tg["success_ge_p"] and tg["success_ge_p_best"] else "no"} | '
                     f'{_f(j["noise_v"])}, {_f(j["noise_wz"])} {"yes" if tg["jitter_le_1.5_p"] else "no"} | '
                     f'{_f(j["std_v"])}, {_f(j["std_wz"])} |')
    if summary[0]['extras']:
        lines += ['', '| condition | `--vehicle` | median to goal_reached / P | / P best | goal_reached '
                  '(P, P best) | near-goal noise v / P |', '|---|---|---|---|---|---|']
        for e in summary:
            for i, (name, x) in enumerate(e['extras'].items()):
                lw = e['laws']
                lines.append(f'| {e["label"] if i == 0 else ""} | {name} | {_f(x["over_p"], 3)} | '
                             f'{_f(x["over_p_best"], 3)} | {lw[name]["reached"]}/{lw[name]["runs"]} '
                             f'({lw["p"]["reached"]}, {lw["p_best"]["reached"]}) | '
                             f'{_f(x["noise_v_over_p"])} |')
    return '\n'.join(lines) + '\n'


def write_figure(path: str, traces: dict, label: str, bound: float) -> None:
    """Pose error and ||H - I||_F of the measured H against time, one run, each law; the bound."""
    fig = new_figure((11, 4.2))
    axes = fig.subplots(1, 2)
    for name, tr in traces.items():
        a = np.array(tr, dtype=float).reshape(-1, 3)
        axes[0].plot(a[:, 0], a[:, 1], label=name)
        axes[1].plot(a[:, 0], a[:, 2], label=name)
    whats = ('|(x, y, psi) - goal| (ground truth)', '||H - I||_F (measured H)')
    for ax, what in zip(axes, whats, strict=True):
        ax.axvline(bound, color='k', ls=':', label=f'lower bound {bound:.2f} s')
        ax.set_yscale('log')
        ax.set_xlabel('t (s)')
        ax.set_ylabel(what)
        ax.grid(True, alpha=0.3)
    axes[0].axhline(L_E, color='gray', ls='--', label='l_e')
    axes[1].axhline(TABLE.defaults()['goal_tolerance'], color='gray', ls='--', label='goal_tolerance')
    axes[0].legend(fontsize=8)
    axes[1].legend(fontsize=8)
    fig.suptitle(f'error against time, run 0, {label}', fontsize=10)
    fig.savefig(path)


def _phase(workers, phase: int, runs: int, seed: int, vehicles_of, dt, loop, bar) -> list[list[dict]]:
    tasks = [(phase, ci, s, min(s + _CHUNK, runs), seed, vehicles_of(ci), dt, loop)
             for ci in range(len(CONDITIONS)) for s in range(0, runs, _CHUNK)]
    rows: list[list] = [[None] * runs for _ in CONDITIONS]
    for (_, ci, start), chunk in workers.run(_work, tasks, _task_key):
        rows[ci][start:start + len(chunk)] = chunk
        bar.update(len(chunk))
    return rows


def run(args: argparse.Namespace, loop: FeatureLoopOptions, workers, extras: tuple[Vehicle, ...] = ()) -> int:
    """Run both phases with the command line of `dhc experiments` and write the outputs into --out.

    extras: extra_vehicles' vehicles of the --vehicle options (checked before the workers start).
    """
    import platform

    from tqdm import tqdm

    t0 = time.perf_counter()
    dt = DEFAULT_DT if args.dt is None else args.dt
    loop = replace(loop, dt=dt)
    runs, sweep_runs = args.runs, min(args.sweep_runs, args.runs)
    sweep_vehicles = tuple(Vehicle(_gain_name(g), 'p', g) for g in (DEFAULT_GAIN,) + SWEEP_GAINS)
    sc = experiment(CONDITIONS[0].experiment).conditions[CONDITIONS[0].index].scenario
    lim = TABLE.defaults()
    limits = Limits(lim['vx_max'], lim['vy_max'], lim['wz_max'])
    bounds = {'goal': minimum_time_bound(sc.start, sc.goal, limits),
              'l_e': minimum_time_bound(sc.start, sc.goal, limits, L_E)}
    with tqdm(total=(sweep_runs + runs) * len(CONDITIONS), unit='run', disable=args.no_progress,
              file=sys.stderr, dynamic_ncols=True, desc=NAME) as bar:
        sweep = _phase(workers, 0, sweep_runs, args.seed, lambda ci: sweep_vehicles, dt, loop, bar)
        best = best_gains(sweep)

        def main_vehicles(ci):
            return (Vehicle('p', 'p'), Vehicle('p_best', 'p', best[ci]['best_gain']),
                    Vehicle('scheduled', 'scheduled')) + tuple(extras)
        rows = _phase(workers, 1, runs, args.seed, main_vehicles, dt, loop, bar)
    wall = time.perf_counter() - t0
    summary = summarize(rows, best, bounds, [v.name for v in extras])
    text = markdown(summary, runs, sweep_runs)
    # Fig. 5's noise level, or the first condition when a test runs fewer.
    fig_ci = next((i for i, c in enumerate(CONDITIONS) if c.key.endswith('nu_f=[-0.75,0.75]')), 0)
    rec = run_one(fig_ci, 0, args.seed, main_vehicles(fig_ci), dt, loop, record=True)
    traces = {f'{n} (c = {best[fig_ci]["best_gain"]:g})' if n == 'p_best' else n: v['trace']
              for n, v in rec['vehicles'].items()}
    with report.output_dir(args.out) as tmp:
        with open(os.path.join(tmp, f'{NAME}.md'), 'w') as f:
            f.write(text)
        write_figure(os.path.join(tmp, 'convergence_error_vs_time.png'), traces, CONDITIONS[fig_ci].label,
                     bounds['goal'])
        report.write_json(os.path.join(tmp, report.MARKER), {
            'command': ['dhc', 'experiments', NAME, '--runs', str(runs), '--sweep-runs', str(sweep_runs),
                        '--seed', str(args.seed), *workers.command()]
                       + ([] if args.dt is None else ['--dt', str(args.dt)])
                       + [a for spec in (getattr(args, 'vehicle', None) or ()) for a in ('--vehicle', spec)],
            'name': NAME, 'runs': runs, 'sweep_runs': sweep_runs, 'seed': args.seed, **workers.describe(),
            'settings': {**loop.as_dict(), 'time_limit_s': TIME_LIMIT, 'sweep_gains': list(SWEEP_GAINS),
                         'default_gain': DEFAULT_GAIN, 'near_goal_window_s': NEAR_GOAL_S,
                         'vehicles': 'behavior.supervisor.CommandSupervisor with params/controller_params '
                                     'defaults, c1 = c2 = gain, n = n_hat, d exact, convergence_law',
                         'lower_bound': 'core.convergence.minimum_time_bound',
                         'extra_vehicles': {v.name: {'convergence_law': v.law, 'parameters': dict(v.params)}
                                            for v in extras}},
            'timing': {'wall_s': wall, 'cpus': runner.cpu_count(), 'platform': platform.platform()},
            'bounds_s': bounds, 'sweep': best, 'conditions': summary, 'runs_detail': rows,
        })
    print(text)
    print(f'wrote {os.path.abspath(args.out)} in {time.perf_counter() - t0:.1f} s ({workers})',
          file=sys.stderr)
    return 0
