"""Drive the simulated vehicle to the goal image through sim_node, tracker_node and controller_node.

The three nodes run as three processes from their installed executables with config/*.yaml
(what `ros2 run dhc_ros ...` starts on a Jazzy system), DDS kept on localhost on a private
domain. The run stops when the vehicle is within the paper's tolerance of the goal (0.05 on
(x, y, psi), ground truth) and the controller reports goal_reached, or at the time limit. A run
folder gets summary.json, fig5.png (path and psi over time, like the paper's Fig. 5) and an
MCAP rosbag of the run. Exit status 0 only when the goal was reached.

With --law-only, the loop is closed on the kinematic model with analytic homographies instead
(the law alone: no images, no DDS). With --realistic, the simulated camera looks like a real one
(REALISTIC: a tilted, offset camera, lens distortion, compressed transport, 1280x720, exposure
drift, noise, blur, vignetting; docs/simulator.md "Camera realism").
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

from dhc_ros.cli.args import positive_int
from dhc_ros.params.presets import REALISTIC, REALISTIC_BASE, apply_preset

# core.convergence.CONVERGENCE_LAWS, spelled out so that `dhc --help` does not import numpy
# (a test checks that they agree).
CONVERGENCE_LAW_NAMES = ('p', 'scheduled')
# convergence_gain_far of the scheduled law on a base with dynamics (--realistic, --realistic-base)
# unless --gain-far says otherwise: the node's default 10 suits the ideal base and rings on this one
# (docs/convergence.md, "A real base"; 1.5 kept the overshoot below 2 cm in `dhc demo --realistic`).
# convergence_gain_near likewise: the node's default 2 overshoots this base by 3-4 cm, 1.5 by 1-1.5 cm.
REALISTIC_GAIN_FAR = 1.5
REALISTIC_GAIN_NEAR = 1.5


def _pose(text: str) -> tuple[float, float, float]:
    try:
        vals = tuple(float(v) for v in text.split(','))
    except ValueError:
        raise argparse.ArgumentTypeError(f'pose must be x,y,psi (numbers), got {text!r}') from None
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f'pose must be three finite numbers x,y,psi, got {text!r}')
    return vals


def _positive(text: str) -> float:
    v = _non_negative(text)
    if v == 0.0:
        raise argparse.ArgumentTypeError('must be > 0')
    return v


def _fraction(text: str) -> float:
    v = float(text)
    if not 0.0 <= v < 1.0:
        raise argparse.ArgumentTypeError(f'must be in [0, 1), got {text}')
    return v


def _non_negative(text: str) -> float:
    v = float(text)
    if not (math.isfinite(v) and v >= 0.0):
        raise argparse.ArgumentTypeError(f'must be a finite number >= 0, got {text}')
    return v


def _negative(text: str) -> float:
    v = float(text)
    if not (math.isfinite(v) and v < 0.0):
        raise argparse.ArgumentTypeError(f'gains must be < 0 (Theorem 1), got {text}')
    return v


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `dhc demo`."""
    parser.add_argument('--start', type=_pose, default=None, metavar='X,Y,PSI',
                        help="start pose in the world frame (default: the paper's -4,-4,0.785)")
    parser.add_argument('--texture', default=None,
                        help='texture of the wall: a scikit-image photo name or an image file')
    parser.add_argument('--noise', type=_non_negative, default=None, metavar='STD',
                        help='Gaussian pixel noise of the camera (grey levels, default 0)')
    parser.add_argument('--drop', type=_fraction, default=0.0, metavar='P',
                        help='probability that a camera frame is dropped (default 0)')
    parser.add_argument('--realistic-base', action='store_true',
                        help='a base with dynamics (delay, lag, acceleration limits, velocity noise: '
                             'params/presets.py) instead of the ideal one')
    parser.add_argument('--realistic', action='store_true',
                        help='a camera and a base like real ones: tilted and offset camera, distortion, '
                             'compressed transport, 1280x720, exposure drift, noise, blur, and the base of '
                             '--realistic-base (--noise still overrides its noise)')
    parser.add_argument('--c1', type=_negative, default=None, help='translation gain (< 0)')
    parser.add_argument('--c2', type=_negative, default=None, help='rotation gain (< 0)')
    parser.add_argument('--convergence-law', choices=CONVERGENCE_LAW_NAMES, default=None,
                        help="controller_node's convergence_law: p (the paper's P law, the default) or "
                             'scheduled (docs/convergence.md)')
    parser.add_argument('--gain-far', type=_positive, default=None, metavar='G',
                        help='convergence_gain_far of the scheduled law (1/s; default 10, or '
                             f'{REALISTIC_GAIN_FAR:g} with --realistic or --realistic-base)')
    parser.add_argument('--gain-near', type=_non_negative, default=None, metavar='G',
                        help='convergence_gain_near of the scheduled law (1/s; default 2, or '
                             f'{REALISTIC_GAIN_NEAR:g} with --realistic or --realistic-base; 0: the P law '
                             'inside the vicinity)')
    parser.add_argument('--t-max', type=_non_negative, default=120.0, help='time limit in seconds')
    parser.add_argument('--out', default='runs', help='parent folder of the run folder (default runs/)')
    parser.add_argument('--no-bag', action='store_true', help='do not record an MCAP bag')
    parser.add_argument('--law-only', action='store_true',
                        help='close the loop on analytic homographies (no images, no DDS)')
    parser.add_argument('--route', action='store_true',
                        help='teach the L-shaped route of config/worlds/l_route.yaml in the simulator, then '
                             'repeat it forwards and home again through the three nodes (docs/route.md); '
                             '--start moves the forwards start (default: 0.15 m, -0.1 m, 0.05 rad off the '
                             'first key)')
    parser.add_argument('--robots', type=positive_int, default=1, metavar='N',
                        help='N robots under /robot1../robotN on one DDS domain, each with its own three '
                             'nodes and its own start and goal along the wall (docs/fleets.md; default 1: '
                             'one robot, no namespace)')


def run(args: argparse.Namespace) -> int:
    """Run the demo; exit status 0 only if the goal was reached (by every robot)."""
    robots = getattr(args, 'robots', 1)
    if robots > 1:
        given = {'--law-only': args.law_only, '--start': args.start is not None,
                 '--route': getattr(args, 'route', False)}
        refused = [flag for flag, on in given.items() if on]
        if refused:
            why = {'--law-only': 'has no nodes to put under namespaces',
                   '--route': 'repeats one route with one robot',
                   '--start': "sets one start; the fleet layout places every robot's start and goal"}
            print('dhc demo: --robots > 1 cannot go with ' + '; '.join(f'{f} ({why[f]})' for f in refused),
                  file=sys.stderr)
            return 2
        return _run_fleet(args)
    if getattr(args, 'route', False):
        if args.law_only or args.texture:
            print('dhc demo: --route cannot go with --law-only (the repeat needs the nodes) or --texture '
                  '(the world has its own photos)', file=sys.stderr)
            return 2
        from dhc_ros.cli.route_demo import run_route_demo

        return run_route_demo(args, _loop_options, run_dir)
    if args.law_only:
        if args.realistic_base:
            print('dhc demo: --realistic-base needs sim_node; --law-only has no base to slow down',
                  file=sys.stderr)
            return 2
        return _run_law_only(args)
    return _run_closed_loop(args)


def run_dir(base: str | os.PathLike = 'runs') -> Path:
    """A new run folder runs/YYYYmmdd-HHMMSS[-k]."""
    stamp = time.strftime('%Y%m%d-%H%M%S')
    for k in range(100):
        p = Path(base) / (stamp if k == 0 else f'{stamp}-{k}')
        try:
            p.mkdir(parents=True)
            return p
        except FileExistsError:
            continue
    raise FileExistsError(f'cannot create a run folder under {base}')


def _run_closed_loop(args: argparse.Namespace) -> int:
    import numpy as np

    from dhc_ros.core.scenario import paper_scenario
    from dhc_ros.experiments.figures import write_run_figure
    from dhc_ros.system.closed_loop import ClosedLoop, progress_line

    sc = paper_scenario()
    start = args.start or sc.start
    opts = _loop_options(args, start)
    out = run_dir(args.out)
    print(f'dhc demo: run folder {out}')
    reached = False
    interrupted = False
    loop = ClosedLoop(opts, log_dir=out / 'logs', bag_path=None if args.no_bag else out / 'bag')
    with loop:
        recorder = loop.recorder
        print(f'started sim_node, tracker_node, controller_node (ROS_DOMAIN_ID={loop.domain_id}, '
              f'localhost only); start {tuple(round(v, 3) for v in start)}, goal {sc.goal}')
        try:
            if recorder is not None:
                # DDS discovery can take seconds: the run starts over from the start pose once
                # the bag hears every topic, so that it holds the whole run.
                if not loop.spin_until(recorder.ready, 30.0):
                    print(f'warning: the bag does not hear {recorder.missing()}', file=sys.stderr)
                loop.restart()
                recorder.arm()
                print('recorder ready: the run starts again at the start pose', flush=True)
            reached = loop.run_to_goal(on_tick=lambda lp: print(progress_line(lp), flush=True))
        except KeyboardInterrupt:
            interrupted = True
            print('interrupted: stopping the nodes', file=sys.stderr)
        if recorder is not None:
            loop.drain()  # the monitor's figures and the bag end with the same messages
        summary = loop.summary(reached)
        if recorder is not None:
            recorder.close()
            summary['bag'] = {'path': str(recorder.path), 'messages': recorder.counts}
    summary['exit_codes'] = loop.exit_codes
    summary['interrupted'] = interrupted
    summary['arrival'] = arrival_figures(loop.monitor.rec.poses, loop.t_start, summary['goal'] or sc.goal,
                                         start, time_goal=summary['time_s'] if reached else None,
                                         reset_at=loop.t_reset)
    summary['options'] = {'start': list(start), **_options_summary(args, opts)}
    with open(out / 'summary.json', 'w') as f:
        json.dump(summary, f, indent=2)
    poses = np.array(loop.monitor.rec.poses)
    if len(poses):
        poses[:, 0] -= poses[0, 0]
        write_run_figure(out / 'fig5.png', {'C_D (direct homography control)': poses},
                         summary['goal'] or sc.goal, start, sc.wall_endpoints(),
                         title='dhc demo: ' + ('goal reached' if reached else 'goal NOT reached'))
    _print_summary(summary, out)
    if interrupted:
        return 130
    return 0 if reached else 1


def _loop_options(args: argparse.Namespace, start=None):
    """LoopOptions of the demo's switches, with sim_node's start_pose if start is given."""
    from dhc_ros.system.closed_loop import LoopOptions

    opts = LoopOptions(t_max=args.t_max)
    realistic = getattr(args, 'realistic', False)
    if realistic:
        apply_preset(opts, REALISTIC)
    if start is not None:
        opts.sim['start_pose'] = list(start)
    opts.sim['drop_probability'] = args.drop
    if args.noise is not None or not realistic:
        opts.sim['noise_std'] = args.noise or 0.0
    if args.texture:
        opts.sim['texture'] = args.texture
    if args.realistic_base and not realistic:  # --realistic holds REALISTIC_BASE already
        opts.sim.update(REALISTIC_BASE)
    for name in ('c1', 'c2'):
        if getattr(args, name) is not None:
            opts.controller[name] = getattr(args, name)
    if getattr(args, 'convergence_law', None) is not None:
        opts.controller['convergence_law'] = args.convergence_law
    # The scheduled law's gains: the flags, else the demo's on a base with dynamics, else the node's.
    dynamics = opts.controller.get('convergence_law') == 'scheduled' and (realistic or args.realistic_base)
    for flag, param, on_dynamics in (('gain_far', 'convergence_gain_far', REALISTIC_GAIN_FAR),
                                     ('gain_near', 'convergence_gain_near', REALISTIC_GAIN_NEAR)):
        if getattr(args, flag, None) is not None:
            opts.controller[param] = getattr(args, flag)
        elif dynamics:
            opts.controller[param] = on_dynamics
    return opts


def _options_summary(args: argparse.Namespace, opts) -> dict:
    """The demo's switches as summary.json's options (the overrides too with --realistic)."""
    realistic = getattr(args, 'realistic', False)
    out = {'texture': args.texture, 'noise_std': opts.sim.get('noise_std', 0.0),
           'drop_probability': args.drop, 'c1': args.c1, 'c2': args.c2, 't_max': args.t_max,
           'convergence_law': getattr(args, 'convergence_law', None) or 'p',
           'gain_far': getattr(args, 'gain_far', None), 'gain_near': getattr(args, 'gain_near', None),
           'realistic': realistic, 'realistic_base': args.realistic_base}
    if realistic:
        out['overrides'] = {'sim': opts.sim, 'tracker': opts.tracker, 'controller': opts.controller}
    return out


def _run_fleet(args: argparse.Namespace) -> int:
    """`dhc demo --robots N`: N robots under /robot1../robotN on one domain, each to its own goal."""
    import numpy as np

    from dhc_ros.core.scenario import paper_scenario
    from dhc_ros.experiments.figures import write_run_figure
    from dhc_ros.system.closed_loop import progress_line
    from dhc_ros.system.fleet import Fleet, fleet_options

    sc = paper_scenario()
    base = _loop_options(args)
    try:
        robots = fleet_options(base, args.robots)
    except ValueError as exc:
        print(f'dhc demo: {exc}', file=sys.stderr)
        return 2
    out = run_dir(args.out)
    print(f'dhc demo: run folder {out}')
    reached = False
    interrupted = False
    fleet = Fleet(robots, log_dir=out / 'logs', bag_path=None if args.no_bag else out / 'bag')
    with fleet:
        recorder = fleet.recorder
        print(f'started {args.robots} x (sim_node, tracker_node, controller_node) under '
              f'{", ".join(fleet.namespaces)} (ROS_DOMAIN_ID={fleet.domain_id}, localhost only)')
        for o in robots:
            print(f'  {o.namespace}: start {tuple(round(v, 3) for v in o.sim["start_pose"])}, '
                  f'goal {tuple(round(v, 3) for v in o.sim["goal_pose"])}')
        try:
            if recorder is not None:
                if not fleet.spin_until(recorder.ready, 30.0):
                    print(f'warning: the bag does not hear {recorder.missing()}', file=sys.stderr)
                fleet.restart()
                recorder.arm()
                print('recorder ready: every robot starts again at its start pose', flush=True)

            def progress(f: Fleet) -> None:
                for loop in f.loops:
                    mark = '  arrived' if loop.t_arrived is not None else ''
                    print(f'{loop.namespace:<9} {progress_line(loop)}{mark}', flush=True)

            reached = fleet.run_to_goal(on_tick=progress)
        except KeyboardInterrupt:
            interrupted = True
            print('interrupted: stopping the nodes', file=sys.stderr)
        if recorder is not None:
            fleet.drain()
        summary = fleet.summary()
        if recorder is not None:
            recorder.close()
            summary['bag'] = {'path': str(recorder.path), 'messages': recorder.counts}
    for entry, loop in zip(summary['robots'], fleet.loops, strict=True):
        entry['exit_codes'] = loop.exit_codes
    summary['interrupted'] = interrupted
    summary['options'] = {'robots': args.robots, **_options_summary(args, base)}
    with open(out / 'summary.json', 'w') as f:
        json.dump(summary, f, indent=2)
    runs, goals, starts = {}, [], []
    for o, loop in zip(robots, fleet.loops, strict=True):
        poses = np.array(loop.monitor.rec.poses)
        if len(poses):
            poses[:, 0] -= poses[0, 0]
            runs[o.namespace] = poses
        goals.append(o.sim['goal_pose'])
        starts.append(o.sim['start_pose'])
    if runs:
        write_run_figure(out / 'fig5.png', runs, goals, starts, sc.wall_endpoints(),
                         title=f'dhc demo, {args.robots} robots: '
                               + ('every goal reached' if reached else 'NOT every goal reached'))
    for entry in summary['robots']:
        print(f'\n{entry["namespace"]}:', end='')
        _print_summary(entry, None)
    print(f'run folder: {os.fspath(out)} (summary.json, fig5.png' + (', bag/)' if 'bag' in summary else ')'))
    if interrupted:
        return 130
    return 0 if reached else 1


# The ground truth counts as still while within this of its first pose (m, rad): the motion starts
# at the last pose before it leaves (a pose's noise-free value: the simulator's odometry).
STILL_M, STILL_RAD = 1e-3, 1e-3


def motion_start(poses, start) -> float | None:
    """When the base starts moving, on the poses' clock; None if the first pose is not the start.

    poses: (t, x, y, psi) of the ground truth. The record may begin late (the monitor discovers
    the simulator's topics after its start): if the base has already left the start pose (1 cm,
    0.01 rad) by the first pose heard, the start of the motion is unknown.
    """
    if not poses:
        return None
    t0, x0, y0, psi0 = poses[0][:4]
    if (math.hypot(x0 - start[0], y0 - start[1]) > 0.01
            or abs(math.remainder(psi0 - start[2], math.tau)) > 0.01):
        return None
    last = t0
    for t, x, y, psi in (p[:4] for p in poses):
        if math.hypot(x - x0, y - y0) > STILL_M or abs(math.remainder(psi - psi0, math.tau)) > STILL_RAD:
            return last
        last = t
    return None


def arrival_figures(poses, t_start, goal, start, limits=None, time_goal=None, reset_at=None) -> dict:
    """Time to l_e and to the goal, overshoot and the lower bound on the minimum time, from the record.

    poses: (t, x, y, psi) of the ground truth; t_start: the run's start on the same clock (the
    nodes are started then); time_goal: the run's time to the goal (summary's time_s), from
    t_start, or None; reset_at: when the simulator's reset to the start pose was asked for, on
    the same clock (ClosedLoop.t_reset), or None.
    The lower bound is on the time of the motion, so the times are also given from the motion's
    start (`motion_start_s`, motion_start): the nodes' start-up (processes, DDS discovery, the
    tracker's first detection: 1.5-3.5 s here) is not the law's time. After a reset the nodes
    drive on at once, and the first pose heard may already be a frame's travel (1.7 cm at
    0.5 m/s) off the start: then the motion's start is taken as reset_at, which is no later than
    the true one, so the times from it are upper bounds (`motion_start_from`: 'ground truth' or
    'reset').
    Overshoot: how far x and y went beyond the goal, away from the start (m, the norm of both).
    lower_bound_s: core.convergence.minimum_time_bound for the default saturation limits.
    """
    import numpy as np

    from dhc_ros.core.convergence import minimum_time_bound
    from dhc_ros.core.paper import L_E
    from dhc_ros.core.vehicle import Limits

    limits = limits or Limits()
    t0 = t_start or 0.0
    out = {'time_to_l_e_s': None, 'overshoot_m': None,
           'lower_bound_s': minimum_time_bound(start, goal, limits),
           'lower_bound_l_e_s': minimum_time_bound(start, goal, limits, L_E),
           'motion_start_s': None, 'motion_start_from': None, 'motion_to_l_e_s': None,
           'motion_to_goal_s': None, 'motion_to_goal_over_bound': None}
    if not poses:
        return out
    a = np.array(poses, dtype=float)
    e = a[:, 1:] - np.asarray(goal, dtype=float)
    e[:, 2] = (e[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
    inside = np.flatnonzero(np.linalg.norm(e, axis=1) < L_E)
    if inside.size:
        out['time_to_l_e_s'] = round(float(a[inside[0], 0]) - t0, 3)
    away = np.sign(np.asarray(goal[:2], dtype=float) - np.asarray(start[:2], dtype=float))
    out['overshoot_m'] = float(np.hypot(*np.maximum(0.0, e[:, :2] * away).max(axis=0)))
    moved, source = motion_start(poses, start), 'ground truth'
    if moved is None and reset_at is not None and reset_at <= poses[0][0]:
        moved, source = reset_at, 'reset'
    if moved is not None:
        out['motion_start_from'] = source
        m = out['motion_start_s'] = round(moved - t0, 3)
        if out['time_to_l_e_s'] is not None:
            out['motion_to_l_e_s'] = round(out['time_to_l_e_s'] - m, 3)
        if time_goal is not None:
            out['motion_to_goal_s'] = round(time_goal - m, 3)
            out['motion_to_goal_over_bound'] = round(out['motion_to_goal_s'] / out['lower_bound_s'], 4)
    return out


def _print_summary(s: dict, out) -> None:
    e = s['final_error'] or {'x': math.nan, 'y': math.nan, 'psi': math.nan}
    tr, ct = s['tracker_status'], s['controller_status']
    verdict = 'GOAL REACHED' if s['reached'] else 'goal NOT reached'
    print(f'\n{verdict} after {s["time_s"]:.1f} s; final error x {e["x"]:+.4f} m, y {e["y"]:+.4f} m, '
          f'psi {e["psi"]:+.4f} rad (tolerance {s["tolerance"]} on the norm)')
    print('tracker:    ' + ', '.join(f'{k}={v}' for k, v in tr.items()))
    print('controller: ' + ', '.join(f'{k}={v}' for k, v in ct.items()))
    a = s.get('arrival')
    if a:
        t_le = a['time_to_l_e_s']
        print(f"convergence_law {s.get('options', {}).get('convergence_law', 'p')}: within l_e after "
              f"{'-' if t_le is None else f'{t_le:.2f} s'}, overshoot {a['overshoot_m'] or 0.0:.3f} m; "
              f"lower bound {a['lower_bound_l_e_s']:.2f} s to l_e, {a['lower_bound_s']:.2f} s to the goal")
        if a.get('motion_start_s') is not None:
            def t(key):
                return '-' if a.get(key) is None else f'{a[key]:.2f} s'
            ratio = a.get('motion_to_goal_over_bound')
            since = '' if a.get('motion_start_from') != 'reset' else ', the reset'
            print(f"from the start of the motion (at {a['motion_start_s']:.2f} s{since}): within l_e after "
                  f"{t('motion_to_l_e_s')}, goal after {t('motion_to_goal_s')}"
                  + ('' if ratio is None else f' ({ratio:.3f} x the bound)'))
    if s['dead_processes']:
        print(f'processes that died: {s["dead_processes"]}', file=sys.stderr)
    if out is None:
        return
    print(f'run folder: {os.fspath(out)} (summary.json, fig5.png' + (', bag/)' if 'bag' in s else ')'))


def _law_only_settings(args: argparse.Namespace, n, d):
    """controller_node's settings for --law-only: the table's defaults, the true n and d, the flags."""
    from dhc_ros.params.controller_params import TABLE, ControllerSettings

    p = dict(TABLE.defaults(), n=[float(v) for v in n], d=float(d))
    overrides = {'c1': args.c1, 'c2': args.c2, 'convergence_law': getattr(args, 'convergence_law', None),
                 'convergence_gain_far': getattr(args, 'gain_far', None),
                 'convergence_gain_near': getattr(args, 'gain_near', None)}
    p.update({k: v for k, v in overrides.items() if v is not None})
    return ControllerSettings.from_parameters(p)


def _run_law_only(args: argparse.Namespace) -> int:
    import numpy as np

    from dhc_ros.core.convergence import law_command
    from dhc_ros.core.law_sim import run_analytic
    from dhc_ros.core.paper import L_E
    from dhc_ros.core.scenario import paper_scenario

    sc = paper_scenario()
    n, d = sc.goal_normal()
    settings = _law_only_settings(args, n, d)
    start = args.start or sc.start
    dt = 1.0 / 30.0
    law, conv = settings.convergence_law, settings.convergence
    res = run_analytic(sc.goal, start, sc.plane, settings.law, dt=dt, t_max=args.t_max,
                       law=lambda h, c: law_command(law, h, c, None, conv))
    print(f'law only (analytic H): goal {sc.goal}, start {tuple(round(v, 3) for v in start)}, '
          f'n = {np.round(n, 4)}, d = {d:.4f}')
    print(f'{"t [s]":>6} {"x":>7} {"y":>7} {"psi":>7} {"vx":>7} {"vy":>7} {"wz":>7}')
    for k in range(0, len(res.commands), 30):
        (x, y, psi), (vx, vy, wz) = res.poses[k], res.commands[k]
        print(f'{k * dt:6.2f} {x:7.3f} {y:7.3f} {psi:7.3f} {vx:7.3f} {vy:7.3f} {wz:7.3f}')
    e = res.final_error
    print(f'goal {"reached" if res.reached else "NOT reached"} after {res.time:.2f} s: error x {e[0]:+.4f}, '
          f'y {e[1]:+.4f}, psi {e[2]:+.4f} (tolerance {L_E})')
    _print_supervised(settings, sc, start, args.t_max)
    return 0 if res.reached else 1


def _print_supervised(settings, sc, start, t_max: float) -> None:
    """--law-only's second loop: controller_node's supervisor (its goal test) on the same analytic H."""
    import numpy as np

    from dhc_ros.behavior.supervised_loop import run_supervised
    from dhc_ros.behavior.supervisor import CommandSupervisor
    from dhc_ros.core.convergence import minimum_time_bound
    from dhc_ros.core.vehicle import Limits

    run = run_supervised(CommandSupervisor(settings), sc.goal, start, sc.plane, t_max=t_max)
    bound = minimum_time_bound(start, sc.goal, Limits())
    if run.t_goal is None:
        print(f'goal_reached (controller_node\'s goal test): not within {t_max:g} s')
        return
    e = run.poses[-1] - np.asarray(sc.goal, dtype=float)
    print(f'goal_reached (controller_node\'s goal test) after {run.t_goal:.2f} s ({run.t_goal / bound:.3f} x '
          f'the lower bound {bound:.3f} s), {float(np.hypot(e[0], e[1])):.4f} m from the goal')
