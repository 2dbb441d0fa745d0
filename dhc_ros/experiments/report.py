"""Outputs of `dhc experiments`: markdown tables, results.json, per-run CSV and PNG figures.

Everything is written into a temporary directory next to the output directory and moved
into place at the end (output_dir), so an interrupted command leaves either the previous
output or the new one, never half of one.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator

import numpy as np

from dhc_ros.experiments.definitions import Experiment
from dhc_ros.experiments.figures import draw_fig5, new_figure

__all__ = [
    'MARKER',
    'compete_markdown',
    'output_dir',
    'reach_markdown',
    'write_csv',
    'write_fig5',
    'write_jitter_figure',
    'write_json',
]

# The file that marks a directory as an output of `dhc experiments` (it may be replaced).
MARKER = 'results.json'


@contextlib.contextmanager
def output_dir(path: str) -> Iterator[str]:
    """A temporary directory that becomes `path` when the block ends without an exception.

    An existing `path` is replaced only if it is empty or a previous output (it holds
    results.json); anything else is refused, so a mistyped --out never deletes a user's data.

    Raises:
        ValueError: if path exists and is not a directory, or is a non-empty directory that
            is not an output of this command.
    """
    final = os.path.abspath(path)
    if os.path.exists(final):
        if not os.path.isdir(final):
            raise ValueError(f'--out {path} exists and is not a directory')
        if os.listdir(final) and not os.path.isfile(os.path.join(final, MARKER)):
            raise ValueError(f'--out {path} is a non-empty directory without {MARKER}; '
                             f'refusing to replace it (choose a new or empty directory)')
    parent = os.path.dirname(final)
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=f'.{os.path.basename(final)}.tmp-', dir=parent)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if os.path.exists(final):
        old = tempfile.mkdtemp(prefix=f'.{os.path.basename(final)}.old-', dir=parent)
        os.rmdir(old)
        os.rename(final, old)
    os.rename(tmp, final)
    if old:
        shutil.rmtree(old, ignore_errors=True)


def _json_safe(x):
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def write_json(path: str, payload: dict) -> None:
    """Write payload as JSON (non-finite floats become null)."""
    with open(path, 'w') as f:
        json.dump(_json_safe(payload), f, indent=2)
        f.write('\n')


def _f(v, digits: int = 3) -> str:
    return '-' if v is None else f'{v:.{digits}f}'


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '|'.join('---' for _ in header) + '|']
    lines += ['| ' + ' | '.join(r) + ' |' for r in rows]
    return '\n'.join(lines)


def reach_markdown(exp: Experiment, rows: list[dict], runs: int) -> str:
    """Table I format (reached, not reached, mean |dx|, |dy|, |dpsi|) and the paper's numbers."""
    head = ['', 'Target reached', 'Target not reached', 'mean dx', 'mean dy', 'mean dpsi']
    ours = [[r['label'], str(r['reached']), str(r['not_reached']), _f(r['mean_dx']), _f(r['mean_dy']),
             _f(r['mean_dpsi'])] for r in rows]
    more = [[r['label'], f"{100 * r['convergence_rate']:.1f} %", str(r['ends']['timeout']),
             str(r['ends']['diverged']), str(r['ends']['lost']), _f(r['median_time_to_goal_s'], 1),
             _f(r['max_time_to_goal_s'], 1),
             ', '.join(f"{v['end']} ({v['time_s']:.1f} s)" for v in r['noise_free_run']),
             '{runs} ({reached} reached)'.format(**r['start_outside_17_for_n_hat']),
             str(r['normal_redraws']['redrawn_draws'])]
            for r in rows]
    paper = []
    for r in rows:
        p = r['condition']['paper']
        if 'reached' in p:
            paper.append([r['label'], str(p['reached']), str(p['not_reached']), _f(p.get('mean_dx')),
                          _f(p.get('mean_dy')), _f(p.get('mean_dpsi'))])
        else:
            paper.append([r['label'], p.get('claim', '-'), '', '', '', ''])
    return '\n\n'.join([
        f'# {exp.title} (Section {exp.section})',
        f'{runs} runs per condition. Mean deviations: mean over all runs of |x - x_goal|, '
        f'|y - y_goal| and |psi - psi_goal| (rad) where the run ended (at arrival, at the time '
        f'limit, where it diverged, or where the features were lost).',
        _table(head, ours),
        '## More figures of the same runs',
        _table(['', 'rate', 'timed out', 'diverged', 'lost', 'median time to goal (s)',
                'max time to goal (s)', 'noise-free run (exact n, no pixel noise)',
                'n_hat puts the start outside (17)', 'normal draws redrawn (n_hat3 <= 0)'], more),
        'Diverged: farther from the goal than 3 times the start distance. Lost: fewer than 8 '
        'features measured, or no homography fits them for 10 steps in a row. '
        '"n_hat puts the start outside (17)": runs whose erroneous normal gives '
        'gamma_hat - alpha_0 outside ]0, pi[ (gamma_hat = atan2(n_hat3, n_hat1)): condition (17) '
        'of Theorem 1 evaluated with n_hat instead of n, at the start. "Normal draws '
        'redrawn": draws with n_hat3 <= 0, which the controller refuses (the goal camera '
        'could not see such a plane); they are drawn again, so they never become runs and are '
        'never counted as failures.',
        '## The paper',
        exp.paper_summary + '.',
        _table(head, paper),
    ]) + '\n'


def compete_markdown(exp: Experiment, rows: list[dict], runs: int, comparison: dict | None = None) -> str:
    """Table II format (C_D wins, C_D closest, C_H wins, C_H closest, ties) and the paper's numbers.

    comparison: the noise-free C_D vs C_H measurements (equivalence.py), or None.
    """
    head = ['', 'C_D wins', 'C_D closest', 'C_H wins', 'C_H closest', 'ties']
    ours = [[r['label'], str(r['cd_wins']), str(r['cd_closest']), str(r['ch_wins']),
             str(r['ch_closest']), str(r['ties'])] for r in rows]
    paper = [[r['label']] + [str(r['condition']['paper'][k])
                             for k in ('cd_wins', 'cd_closest', 'ch_wins', 'ch_closest')]
             for r in rows if r['condition']['paper']]
    more = [[r['label'], str(r['arrivals_less_than_one_step_apart']),
             str(r['wins_decided_by_distance_same_step']),
             f"{r['cd']['reached']} / {r['ch']['reached']}",
             f"{_f(r['cd']['mean_time_to_goal_s'], 2)} / {_f(r['ch']['mean_time_to_goal_s'], 2)}",
             f"{_f(r['cd']['mean_yaw_rate_jitter'], 4)} / {_f(r['ch']['mean_yaw_rate_jitter'], 4)}",
             f"{_f(r['cd']['mean_yaw_rate_noise'], 4)} / {_f(r['ch']['mean_yaw_rate_noise'], 4)}",
             f"{_f(r['cd']['mean_dpsi'], 4)} / {_f(r['ch']['mean_dpsi'], 4)}",
             _share(r['cd_win_share_by_n3_factor'])] for r in rows]
    parts = [
        f'# {exp.title} (Section {exp.section})',
        f'{runs} runs per noise level; C_D and C_H are simulated concurrently with the same '
        f'noise. Winner: the first to converge, by the time its path enters the goal ball '
        f'(resolved within the control step); "ties": arrivals closer than the crossing '
        f'resolution, given to neither; "closest": neither converged within the time limit, '
        f'the nearer one at the end. Rows marked "exact n" are not in the paper: the same runs '
        f'(the same pixel noise) with the exact normal, so that the normal\'s error and the '
        f'pixel noise can be told apart.',
        _table(head, ours),
        '## More figures of the same runs (C_D / C_H)',
        _table(['', 'arrivals less than one control step apart',
                'same-step arrivals decided by distance', 'reached',
                'mean time to goal (s)', 'yaw-rate jitter (rad/s)', 'yaw-rate noise (rad/s)',
                'mean dpsi at the end (rad)', 'C_D share of wins: f3 < 1 / f3 >= 1'], more),
        'Yaw-rate jitter: RMS over a run of the successive differences of the yaw-rate command, '
        'w_k - w_(k-1). Yaw-rate noise: RMS over a run of w_k minus the command the same law '
        'gives at the same pose from the exact homography (the part of the command that the '
        'measurement noise makes). Both averaged over the runs. f3: the factor on n3 of the '
        'run (n_hat3 = f3 n3); the direct law\'s translation gain scales with 1/f3, while C_H '
        'uses n_hat only to pick a decomposition solution. "Same-step arrivals decided by '
        'distance" is 0 unless the arrival is tested at the control steps only (--arrival step).',
    ]
    if comparison is not None:
        parts += ['## C_D and C_H without noise (exact n, no pixel noise)', _comparison(comparison)]
    parts += ['## The paper (Table II)', exp.paper_summary + '.', _table(head[:-1], paper)]
    return '\n\n'.join(parts) + '\n'


def _comparison(comparison: dict) -> str:
    laws = {'direct': 'C_D, alpha_s = 0', 'direct_alpha0': 'C_D, alpha_s = alpha (measured)'}
    paths = [[laws[p['direct_law']], 'yes' if p['saturation'] else 'none',
              f"{p['direct_end']} {p['direct_time_s']:.3f} s / {p['ch_end']} {p['ch_time_s']:.3f} s",
              f"{p['max_dxy_m']:.3f}", f"{p['max_dpsi_rad']:.3f}"] for p in comparison['paths']]
    gaps = [[f"{g['scale']:g}", f"{100 * g['direct_relative_gap']:.2f} %",
             f"{100 * g['direct_alpha0_relative_gap']:.2f} %"] for g in comparison['command_gap']]
    return '\n\n'.join([
        'The paper: "absolutely equal". Measured: the paths differ.',
        _table(['direct law', 'saturation', 'arrival C_D / C_H',
                'largest distance of the positions (m)', 'largest difference of psi (rad)'], paths),
        'Unsaturated commands from the exact H at the pose goal + s (start - goal): '
        '|u_D - u_H| / |u_H|. The gap falls in proportion to s: the laws agree to first order '
        'about the goal (Eq. 10 inverts the Jacobian of Eq. 9 and applies it to the finite '
        'Delta h; C_H reads t and alpha exactly from the decomposition) and differ at second '
        'order, far from the goal, with or without saturation and with alpha_s = 0 or the '
        'measured alpha.',
        _table(['s', 'C_D, alpha_s = 0', 'C_D, alpha_s = alpha'], gaps),
    ])


def _share(split: dict) -> str:
    def one(v):
        if v['cd_share'] is None:
            return '-'
        return f"{v['cd_wins']} of {v['runs']} ({100 * v['cd_share']:.0f} %)"
    return f"{one(split['f3<1'])} / {one(split['f3>=1'])}"


def write_csv(path: str, exp: Experiment, result_rows: list[list[dict]]) -> None:
    """Every run of every condition, one line per vehicle."""
    with open(path, 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(['condition', 'run', 'n1_hat', 'n3_hat', 'd_hat', 'normal_redraws', 'law', 'end',
                    'time_s', 'dx', 'dy', 'dpsi', 'steps', 'fit_failures', 'yaw_rate_jitter',
                    'yaw_rate_noise'])
        for cond, rows in zip(exp.conditions, result_rows, strict=True):
            for r in rows:
                for law, v in zip(cond.laws, r['vehicles'], strict=True):
                    w.writerow([cond.key, r['run'], f"{r['n_hat'][0]:.6g}", f"{r['n_hat'][1]:.6g}",
                                f"{r['d_hat']:.6g}", r['normal_redraws'], law, v['end'],
                                f"{v['time']:.6f}", *(f'{e:.6g}' for e in v['error']),
                                v['steps'], v['fit_failures'], f"{v['jitter']:.6g}",
                                f"{v['yaw_noise']:.6g}"])


def write_fig5(path: str, traces: dict, scenario, label: str) -> None:
    """The analogue of Fig. 5: C_D and C_H paths of one shared-noise run, psi and the yaw rate.

    Args:
        path: PNG file.
        traces: law name -> Trace.arrays() of the recorded run.
        scenario: the run's scenario (start, goal, wall).
        label: the noise level, for the title.
    """
    fig = new_figure((7.0, 9.5))
    ax_xy, ax_psi, ax_w = fig.subplots(3, 1, height_ratios=[1.4, 1.0, 0.8])
    names = {'direct': 'C_D (direct, alpha_s = 0)', 'decomposition': 'C_H (decomposition)'}
    styles = {'direct': dict(color='tab:blue', lw=1.6), 'decomposition': dict(color='tab:red', lw=1.0)}
    draw_fig5(ax_xy, ax_psi, {names.get(law, law): (tr['t'], tr['poses']) for law, tr in traces.items()},
              scenario.start, scenario.goal, scenario.wall_endpoints(),
              {names.get(law, law): styles[law] for law in traces if law in styles})
    ax_xy.set_title(f'One run with {label}: paths in the world frame')
    ax_psi.set_title('Orientation over time (colours as above)')
    # Inset: the second half of psi, where the jitter would show.
    ins = ax_psi.inset_axes([0.42, 0.3, 0.55, 0.6])
    for law, tr in traces.items():
        t, psi = tr['t'], np.degrees(tr['poses'][:, 2])
        keep = t >= 0.5 * t[-1]
        ins.plot(t[keep], psi[keep], **styles.get(law, {}))
    ins.set_title('second half (zoom)', fontsize=7)
    ins.tick_params(labelsize=7)
    ins.grid(True, alpha=0.3)
    for law, tr in traces.items():
        cmd = tr['commands']
        ax_w.plot(tr['t'][:cmd.shape[0]], cmd[:, 2], **styles.get(law, {}))
    ax_w.set_xlabel('t (s)')
    ax_w.set_ylabel('yaw-rate command (rad/s)')
    ax_w.set_title('Yaw-rate command, the signal the jitter is measured on')
    ax_w.grid(True, alpha=0.3)
    fig.savefig(path)


def write_jitter_figure(path: str, rows: list[dict]) -> None:
    """Yaw-rate noise and yaw-rate jitter of C_D and C_H per noise level (means over runs).

    Top: the part of the yaw-rate command the measurement noise makes (log scale). Bottom:
    the successive differences of the command (linear scale), which also contain the smooth
    change of the command along the path.
    """
    fig = new_figure((8.0, 6.5))
    axes = fig.subplots(2, 1, sharex=True)
    labels = [r['label'].replace('nu_f in ', '') for r in rows]
    x = np.arange(len(rows))
    panels = ((axes[0], 'mean_yaw_rate_noise', 'log',
               'yaw-rate noise: RMS of w_k - w_k(exact H) at the same pose'),
              (axes[1], 'mean_yaw_rate_jitter', 'linear',
               'yaw-rate jitter: RMS of w_k - w_(k-1) (includes the smooth part of the motion)'))
    for ax, key, scale, title in panels:
        cd = [np.nan if r['cd'][key] is None else r['cd'][key] for r in rows]
        ch = [np.nan if r['ch'][key] is None else r['ch'][key] for r in rows]
        ax.bar(x - 0.2, cd, 0.4, label='C_D (direct)', color='tab:blue')
        ax.bar(x + 0.2, ch, 0.4, label='C_H (decomposition)', color='tab:red')
        ax.set_yscale(scale)
        ax.set_ylabel('rad/s (mean over runs)')
        ax.set_title(title, fontsize=10)
        ax.grid(True, axis='y', alpha=0.3)
        ax.legend(fontsize=8, loc='upper left')
    axes[1].set_xticks(x, labels)
    axes[1].set_xlabel('pixel noise nu_f (px)')
    fig.savefig(path)
