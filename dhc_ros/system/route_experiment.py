"""`dhc experiments route`: many repeats of the taught l_route, from random starts, from ground truth.

The route is taught once (behavior/route_teach.teach_world, the camera of the repeats); then each
repeat is its own system/route_run.RouteRun (fresh node processes, no bag) from the first key's
pose (forwards) or the last key's pose (homing: the route reversed), moved by a random offset:
uniform in a disc of radius max_offset_m and a yaw uniform in [-max_offset_deg, max_offset_deg],
drawn from numpy's default_rng(seed). Repeat i goes forwards when i is even, home when it is odd,
so that both directions see the same machine load over the run. A repeat reaches the final key
when RouteRun.run returns True (ground truth within the loop's tolerance of the last key and the
controller's goal_reached on it).

The run folder (a new one under --out) gets the route, results.json (every repeat, the teach,
the options, the machine), table.md (per direction) and route.png (the taught path and every
repeat). The time ratio is a repeat's time over the teach's drive duration, frames / rate of the
teach (the poses drive_route made at 0.5 m/s and 0.5 rad/s), not the teach's compute time.

This module is system/ (it starts processes); the cli passes in what lives above it: the demo's
LoopOptions and its run folder (docs/layout.md).
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dhc_ros.system.route_run import keys_passed, started_at

__all__ = ['DIRECTIONS', 'WORLD', 'aggregate', 'check_options', 'directions', 'repeat_record', 'run',
           'sample_offsets', 'table_markdown']

WORLD = 'l_route'
DIRECTIONS = ('forwards', 'homing')


def check_options(repeats, max_offset_m, max_offset_deg, t_max) -> str | None:
    """What is wrong with the options, naming the argument; None if nothing."""
    if not (isinstance(repeats, int) and repeats >= 1):
        return f'--repeats must be a whole number >= 1, got {repeats}'
    if not (math.isfinite(max_offset_m) and max_offset_m >= 0.0):
        return f'--max-offset-m must be a finite number >= 0, got {max_offset_m:g}'
    # Beyond 1 m the start can be behind a wall or out of the first key's view: not a repeat.
    if max_offset_m > 1.0:
        return f'--max-offset-m must be <= 1 m (the start must see the first key), got {max_offset_m:g}'
    if not (math.isfinite(max_offset_deg) and 0.0 <= max_offset_deg <= 90.0):
        return f'--max-offset-deg must be in [0, 90], got {max_offset_deg:g}'
    if not (math.isfinite(t_max) and t_max > 0.0):
        return f'--t-max must be a finite number > 0, got {t_max:g}'
    return None


def sample_offsets(n: int, seed: int, max_offset_m: float, max_offset_deg: float) -> np.ndarray:
    """(n, 3) start offsets (dx m, dy m, dpsi rad): uniform in the disc, yaw uniform in +-max."""
    rng = np.random.default_rng(seed)
    u = rng.random((n, 3))
    r = max_offset_m * np.sqrt(u[:, 0])  # sqrt: uniform over the disc's area, not its radius
    theta = 2.0 * math.pi * u[:, 1]
    psi = math.radians(max_offset_deg) * (2.0 * u[:, 2] - 1.0)
    return np.column_stack([r * np.cos(theta), r * np.sin(theta), psi])


def directions(n: int) -> list[str]:
    """The direction of each of n repeats: forwards, homing, forwards, ..."""
    return [DIRECTIONS[i % 2] for i in range(n)]


def repeat_record(index: int, direction: str, offset, start, summary: dict, order: list[int],
                  taught_s: float) -> dict:
    """One repeat's figures (JSON-ready) from its RouteRun summary and the route's key order."""
    r = summary['route']
    err = r['final_key_error'] or {}
    passed = keys_passed(r['events'])
    # In order and none skipped: from the key it started at up to the one before the last.
    in_order = bool(passed) and passed[0] in order and passed == order[order.index(passed[0]):-1]
    dx, dy, dpsi = (float(v) for v in offset)
    return {
        'index': index, 'direction': direction,
        'offset': {'dx_m': dx, 'dy_m': dy, 'distance_m': math.hypot(dx, dy), 'dpsi_deg': math.degrees(dpsi)},
        'start': [float(v) for v in start],
        'reached': bool(summary['reached']), 'time_s': summary['time_s'],
        'time_ratio': summary['time_s'] / taught_s if taught_s > 0 else None,
        'final_key_error': {'distance_m': err.get('distance_m'), 'psi_deg': err.get('psi_deg')},
        'path_deviation_rms_m': r['path_deviation_rms_m'], 'path_deviation_max_m': r['path_deviation_max_m'],
        'keys': r['keys'], 'keys_per_m': r['keys_per_m'], 'started_at_key': started_at(r['events']),
        'keys_passed': passed, 'keys_in_order': in_order, 'events': r['events'],
        'dead_processes': summary.get('dead_processes', []),
    }


def _stats(values, scale: float = 1.0) -> dict:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float) * scale
    if not v.size:
        return {'median': None, 'max': None, 'n': 0}
    return {'median': float(np.median(v)), 'max': float(v.max()), 'n': int(v.size)}


def aggregate(records: list[dict]) -> dict:
    """Per direction (and 'all'): repeats, reached, and medians / maxima over every repeat."""
    out = {}
    for name in (*DIRECTIONS, 'all'):
        rs = [r for r in records if name in ('all', r['direction'])]
        if not rs:
            continue
        reached = sum(r['reached'] for r in rs)
        ratio = _stats([r['time_ratio'] for r in rs])
        out[name] = {
            'repeats': len(rs), 'reached': reached, 'reached_pct': 100.0 * reached / len(rs),
            'keys_in_order': sum(r['keys_in_order'] for r in rs),
            'final_distance_cm': _stats([r['final_key_error']['distance_m'] for r in rs], 100.0),
            'final_psi_deg': _stats([r['final_key_error']['psi_deg'] for r in rs]),
            'rms_deviation_cm': _stats([r['path_deviation_rms_m'] for r in rs], 100.0),
            'max_deviation_cm': _stats([r['path_deviation_max_m'] for r in rs], 100.0),
            'time_s': _stats([r['time_s'] for r in rs]),
            'time_ratio_median': ratio['median'],
            'keys_per_m': rs[0]['keys_per_m'],
        }
    return out


def _fmt(stats: dict, digits: int) -> str:
    if stats['median'] is None:
        return 'n/a'
    return f'{stats["median"]:.{digits}f} / {stats["max"]:.{digits}f}'


def table_markdown(agg: dict) -> str:
    """The per-direction table of aggregate(); every repeat counts, reached or not."""
    lines = ['| direction | repeats | reached | keys in order | final error median / max (cm) | '
             'final yaw error median / max (deg) | RMS deviation median / max (cm) | '
             'max deviation median / max (cm) | time median / max (s) | time / teach drive (median) | '
             'keys/m |',
             '| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |']
    for name, a in agg.items():
        ratio = 'n/a' if a['time_ratio_median'] is None else f'{a["time_ratio_median"]:.2f}'
        kpm = 'n/a' if a['keys_per_m'] is None else f'{a["keys_per_m"]:.2f}'
        lines.append(f'| {name} | {a["repeats"]} | {a["reached"]} ({a["reached_pct"]:.0f} %) | '
                     f'{a["keys_in_order"]} | {_fmt(a["final_distance_cm"], 2)} | '
                     f'{_fmt(a["final_psi_deg"], 3)} | '
                     f'{_fmt(a["rms_deviation_cm"], 1)} | {_fmt(a["max_deviation_cm"], 1)} | '
                     f'{_fmt(a["time_s"], 1)} | {ratio} | {kpm} |')
    return '\n'.join(lines) + '\n'


def _write_json(path: Path, payload: dict) -> None:
    # Whole or not at all: the file is rewritten after every repeat, and a run can be stopped.
    tmp = path.with_suffix('.json.tmp')
    with open(tmp, 'w') as f:
        json.dump(payload, f, indent=2)
    os.replace(tmp, path)


def _payload(args, teach_summary: dict, taught_s: float) -> dict:
    """results.json before the repeats: the command, options, machine and the teach."""
    return {
        'command': ['dhc', 'experiments', 'route', '--repeats', str(args.repeats), '--seed',
                    str(args.seed), '--max-offset-m', f'{args.max_offset_m:g}', '--max-offset-deg',
                    f'{args.max_offset_deg:g}', '--t-max', f'{args.t_max:g}',
                    *(['--ideal'] if args.ideal else []), '--out', str(args.out)],
        'options': {'repeats': args.repeats, 'seed': args.seed, 'max_offset_m': args.max_offset_m,
                    'max_offset_deg': args.max_offset_deg, 'ideal': bool(args.ideal), 't_max': args.t_max,
                    'world': WORLD, 'offsets': 'uniform in a disc of radius max_offset_m (world frame), '
                                               'yaw uniform in [-max_offset_deg, max_offset_deg], '
                                               'numpy default_rng(seed)',
                    'directions': 'repeat i forwards when i is even, homing (reversed) when odd',
                    'time_ratio': 'repeat time_s / teach drive duration (teach frames / teach rate)'},
        'machine': {'platform': platform.platform(), 'cpus': os.cpu_count(), 'python': sys.version.split()[0],
                    'load_average_start': list(os.getloadavg())},
        'teach': teach_summary, 'teach_drive_s': taught_s,
        'repeats': [], 'complete': False,
    }


def _num(v, scale: float = 1.0) -> float:
    return math.nan if v is None else scale * v


def _print_repeat(rec: dict) -> None:
    e = rec['final_key_error']
    verdict = 'reached' if rec['reached'] else 'NOT reached'
    print(f'repeat {rec["index"] + 1} {rec["direction"]}: {verdict} in {rec["time_s"]:.1f} s; '
          f'final {_num(e["distance_m"], 100):.2f} cm {_num(e["psi_deg"]):.3f} deg; '
          f'deviation RMS {_num(rec["path_deviation_rms_m"], 100):.1f} cm, max '
          f'{_num(rec["path_deviation_max_m"], 100):.1f} cm; keys passed {rec["keys_passed"]}',
          flush=True)
    if rec['dead_processes']:
        print(f'processes that died: {rec["dead_processes"]}', file=sys.stderr)


def run(args, loop_options: Callable, run_dir: Callable) -> int:
    """The experiment for `dhc experiments route`'s args; the exit status (0: it completed).

    loop_options(start) -> LoopOptions of the repeats' camera and base (the demo's, realistic
    unless args.ideal); run_dir(base) -> a new folder. The teach is `dhc demo --route`'s
    (teach_world at its defaults).
    """
    problem = check_options(args.repeats, args.max_offset_m, args.max_offset_deg, args.t_max)
    if problem is not None:
        print(f'dhc experiments route: error: {problem}', file=sys.stderr)
        return 2

    from dhc_ros.behavior.route import load_route
    from dhc_ros.behavior.route_teach import teach_world
    from dhc_ros.experiments.figures import write_route_figure
    from dhc_ros.params.presets import REALISTIC
    from dhc_ros.params.sim_params import load_sim_world
    from dhc_ros.system.route_run import RouteRun, route_loop_options

    t0 = time.perf_counter()
    out = run_dir(args.out)
    camera = 'ideal' if args.ideal else 'realistic (params/presets.REALISTIC: camera and base)'
    print(f'dhc experiments route: run folder {out}; {args.repeats} repeats, seed {args.seed}, {camera}',
          flush=True)
    # The teach sees the camera of the repeats: the keys' images must look like their views.
    camera_overrides = {} if args.ideal else dict(REALISTIC['sim'])
    teach_summary = teach_world(out / 'route', WORLD, sim_overrides=camera_overrides)
    taught_s = teach_summary['frames'] / teach_summary['rate']
    print(f'taught {teach_summary["keys"]} keys over {teach_summary["length_m"]:g} m '
          f'({teach_summary["keys_per_m"]} keys/m); teach drive {taught_s:.1f} s', flush=True)
    route = load_route(out / 'route')
    offsets = sample_offsets(args.repeats, args.seed, args.max_offset_m, args.max_offset_deg)
    payload = _payload(args, teach_summary, taught_s)
    paths: dict[str, np.ndarray] = {}
    interrupted = False
    for i, (direction, offset) in enumerate(zip(directions(args.repeats), offsets, strict=True)):
        reverse = direction == 'homing'
        order = route.order(reverse)
        start = np.asarray(route.keys[order[0]].pose, dtype=float) + offset
        opts = route_loop_options(route, out / 'route', WORLD, start, reverse, loop_options(start))
        if i == 0:
            payload['loop_options'] = {'sim': opts.sim, 'tracker': opts.tracker,
                                       'controller': opts.controller}
        print(f'\nrepeat {i + 1}/{args.repeats} {direction}: from {tuple(round(float(v), 3) for v in start)} '
              f'(offset {100 * math.hypot(*offset[:2]):.1f} cm, {math.degrees(offset[2]):+.1f} deg)',
              flush=True)
        reached = False
        with RouteRun(route, opts, log_dir=out / 'logs' / f'{i:02d}_{direction}', reverse=reverse) as rr:
            try:
                reached = rr.run()
            except KeyboardInterrupt:
                interrupted = True
                print('interrupted: stopping the nodes', file=sys.stderr)
            s = rr.summary(reached)
            poses = np.array([p[1:] for p in rr.loop.monitor.rec.poses], dtype=float).reshape(-1, 3)
        if interrupted:
            break
        rec = repeat_record(i, direction, offset, start, s, order, taught_s)
        payload['repeats'].append(rec)
        paths[f'{i + 1} {direction}{"" if reached else " (NOT reached)"}'] = poses
        _print_repeat(rec)
        payload['wall_s'] = time.perf_counter() - t0
        _write_json(out / 'results.json', payload)

    agg = aggregate(payload['repeats'])
    table = table_markdown(agg) if agg else '(no repeat completed)\n'
    payload.update(table=agg, complete=not interrupted, wall_s=time.perf_counter() - t0)
    payload['machine']['load_average_end'] = list(os.getloadavg())
    _write_json(out / 'results.json', payload)
    header = (f'# dhc experiments route\n\n{len(payload["repeats"])} repeats of {WORLD} '
              f'({teach_summary["keys"]} keys over {teach_summary["length_m"]:g} m), seed {args.seed}, '
              f'offsets up to {args.max_offset_m:g} m and {args.max_offset_deg:g} deg, {camera}; '
              f'time / teach drive: over {taught_s:.1f} s (teach frames / rate)\n\n')
    (out / 'table.md').write_text(header + table)
    keys = np.array([k.pose for k in route.keys])
    write_route_figure(out / 'route.png', keys, paths, load_sim_world(WORLD).walls(),
                       title=f'dhc experiments route: {len(paths)} repeats of {len(keys)} keys')
    print('\n' + table)
    print(f'run folder: {out} (route/, results.json, table.md, route.png, logs/) in '
          f'{payload["wall_s"]:.0f} s', flush=True)
    return 130 if interrupted else 0
