"""`dhc demo --route`: teach the world's route in the simulator, repeat it forwards, then home.

The teach is `dhc route teach`'s (behavior/route_teach.teach_world) into the run folder; each
repeat is a system/route_run.RouteRun through the three node processes (sim_node in the world,
tracker_node with goal_source route, controller_node driving with each key's plane). The
forwards repeat starts at the first key's pose moved by START_OFFSET; the homing one (route
reversed) starts where the forwards one ended. The run folder gets the route, summary.json (both
repeats' figures and whether they meet TARGETS), route.png (the taught path and both repeats)
and, unless --no-bag, one MCAP bag per repeat with route/status. Exit status 0 only when both
repeats reached their last key.
"""

from __future__ import annotations

import json
import math
import sys

# (dx, dy, dpsi) of the forwards start from the first key's taught pose: off the taught path.
START_OFFSET = (0.15, -0.1, 0.05)
# Issue 26's targets for a demo repeat: final error against the last key, path deviation.
TARGETS = {'final_distance_m': 0.02, 'final_psi_deg': 0.5, 'path_deviation_rms_m': 0.10,
           'path_deviation_max_m': 0.25}
WORLD = 'l_route'


def targets_met(route: dict) -> dict[str, bool]:
    """Each target of TARGETS: met by a repeat's summary['route']."""
    err = route['final_key_error'] or {}
    got = {'final_distance_m': err.get('distance_m', math.inf), 'final_psi_deg': err.get('psi_deg', math.inf),
           'path_deviation_rms_m': route['path_deviation_rms_m'] or math.inf,
           'path_deviation_max_m': route['path_deviation_max_m'] or math.inf}
    return {k: bool(got[k] <= v) for k, v in TARGETS.items()}


def run_route_demo(args, loop_options, run_dir) -> int:
    """The demo (loop_options(args, start) -> LoopOptions, run_dir(base) -> a new folder)."""
    import numpy as np

    from dhc_ros.behavior.route import load_route
    from dhc_ros.behavior.route_teach import teach_world
    from dhc_ros.experiments.figures import write_route_figure
    from dhc_ros.params.presets import REALISTIC
    from dhc_ros.params.sim_params import load_sim_world
    from dhc_ros.system.closed_loop import progress_line
    from dhc_ros.system.route_run import RouteRun, route_loop_options

    out = run_dir(args.out)
    print(f'dhc demo --route: run folder {out}')
    sim_camera = dict(REALISTIC['sim']) if args.realistic else {}
    teach = teach_world(out / 'route', WORLD, sim_overrides=sim_camera)
    print(f'taught {teach["keys"]} keys over {teach["length_m"]:g} m ({teach["keys_per_m"]} keys/m) '
          f'in {teach["seconds"]:.1f} s')
    route = load_route(out / 'route')
    world = load_sim_world(WORLD)
    first = np.asarray(route.keys[0].pose, dtype=float)
    start = args.start or tuple(float(v) for v in first + START_OFFSET)
    summary = {'teach': teach, 'targets': TARGETS, 'repeats': {}}
    paths, reached_all, interrupted = {}, True, False
    for name, reverse in (('forwards', False), ('homing', True)):
        opts = route_loop_options(route, out / 'route', WORLD, start, reverse, loop_options(args, start))
        print(f'\n{name}: from {tuple(round(v, 3) for v in start)} to key {route.order(reverse)[-1]} '
              f'{tuple(round(v, 3) for v in route.keys[route.order(reverse)[-1]].pose)}', flush=True)
        bag = None if args.no_bag else out / f'bag_{name}'
        reached = False
        with RouteRun(route, opts, log_dir=out / f'logs_{name}', bag_path=bag, reverse=reverse) as run:
            loop = run.loop
            try:
                if loop.recorder is not None:
                    if not loop.spin_until(loop.recorder.ready, 30.0):
                        print(f'warning: the bag does not hear {loop.recorder.missing()}', file=sys.stderr)
                    run.restart()
                    loop.recorder.arm()
                reached = run.run(on_tick=lambda lp: print(
                    f'{progress_line(lp)}  key={run.route_status.get("route_key", "?")}', flush=True))
            except KeyboardInterrupt:
                interrupted = True
                print('interrupted: stopping the nodes', file=sys.stderr)
            if loop.recorder is not None:
                loop.drain()
            s = run.summary(reached)
            if loop.recorder is not None:
                loop.recorder.close()
                s['bag'] = {'path': str(loop.recorder.path), 'messages': loop.recorder.counts}
            poses = np.array([p[1:] for p in loop.monitor.rec.poses], dtype=float).reshape(-1, 3)
        s['exit_codes'] = loop.exit_codes
        s['route']['targets_met'] = targets_met(s['route'])
        summary['repeats'][name] = s
        paths[f'{name} ({"reached" if reached else "NOT reached"})'] = poses
        reached_all &= reached
        _print_repeat(name, s)
        if interrupted or not len(poses):
            break
        start = tuple(float(v) for v in poses[-1])
    summary['interrupted'] = interrupted
    summary['all_targets_met'] = all(all(r['route']['targets_met'].values())
                                     for r in summary['repeats'].values())
    with open(out / 'summary.json', 'w') as f:
        json.dump(summary, f, indent=2)
    keys = np.array([k.pose for k in route.keys])
    write_route_figure(out / 'route.png', keys, paths, world.walls(),
                       title=f'dhc demo --route: {len(keys)} keys taught, repeated forwards and home')
    print(f'\nrun folder: {out} (route/, summary.json, route.png' + ('' if args.no_bag else ', bag_*/') + ')')
    if interrupted:
        return 130
    return 0 if reached_all and len(summary['repeats']) == 2 else 1


def _print_repeat(name: str, s: dict) -> None:
    r = s['route']
    e = r['final_key_error'] or {'distance_m': math.nan, 'psi_deg': math.nan}
    met = r['targets_met']
    verdict = 'LAST KEY REACHED' if s['reached'] else 'last key NOT reached'
    rms, worst = (100 * (r[k] or math.nan) for k in ('path_deviation_rms_m', 'path_deviation_max_m'))
    print(f'{name}: {verdict} after {s["time_s"]:.1f} s; final error {100 * e["distance_m"]:.2f} cm, '
          f'{e["psi_deg"]:.3f} deg; path deviation RMS {rms:.1f} cm, max {worst:.1f} cm; targets '
          + ', '.join(f'{k} {"met" if v else "MISSED"}' for k, v in met.items()))
    if s['dead_processes']:
        print(f'processes that died: {s["dead_processes"]}', file=sys.stderr)
