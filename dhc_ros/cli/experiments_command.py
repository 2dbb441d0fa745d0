"""Reproduce Section IV of the paper: `dhc experiments NAME` writes tables, results.json and figures.

NAME is normal-error (IV-A), boundary (IV-A near the limits of condition 17), alpha (IV-B,
Table I), compete (IV-C, Table II, Fig. 5 and the yaw jitter) or all. See docs/experiments.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

from dhc_ros.cli.args import positive_int

# The experiment names, without importing the simulation (kept equal to definitions.NAMES;
# a test checks it).
NAMES = ('normal-error', 'boundary', 'alpha', 'compete')
# Experiments run by name only, not by `all` (their own module; see docs/experiments.md).
EXTRA = ('normal-estimate', 'convergence', 'route')
# robust_fit.FIT_METHODS' keys, spelled out so that `dhc --help` does not import OpenCV.
FIT_METHOD_NAMES = ('magsac', 'ransac', 'usac_fast')
FIG5_LEVEL = 'nu_f=[-0.75,0.75]'
# feature_loop.ARRIVALS, spelled out for the same reason.
ARRIVAL_NAMES = ('crossing', 'step')


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a whole number, got {text!r}') from None
    if v < 0:
        raise argparse.ArgumentTypeError(f'must be >= 0, got {v}')
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a number, got {text!r}') from None
    if not (v > 0 and v < float('inf')):
        raise argparse.ArgumentTypeError(f'must be finite and > 0, got {text}')
    return v


def _scheduler(text: str) -> str:
    # workers.py imports no Dask at module level, so `dhc --help` stays fast.
    from dhc_ros.experiments.workers import parse_scheduler
    try:
        return parse_scheduler(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def open_workers(args: argparse.Namespace):
    """The workers that --jobs or --scheduler chose (default: --jobs = the CPUs available)."""
    from dhc_ros.experiments import runner, workers

    if args.scheduler is not None:
        return workers.open_workers(scheduler=args.scheduler)
    return workers.open_workers(jobs=args.jobs or runner.cpu_count())


class _Range(argparse.Action):
    """LOW HIGH, two positive numbers with LOW <= HIGH, stored as a tuple."""

    def __call__(self, parser, namespace, values, option_string=None):
        lo, hi = values
        if lo > hi:
            parser.error(f'argument {option_string}: LOW must be <= HIGH, got {lo:g} {hi:g}')
        setattr(namespace, self.dest, (float(lo), float(hi)))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `dhc experiments`."""
    parser.add_argument('name', choices=NAMES + EXTRA + ('all',), metavar='NAME',
                        help=f'experiment: {", ".join(NAMES + EXTRA)} or all ({", ".join(EXTRA)} '
                             f'is not part of all)')
    parser.add_argument('--runs', type=positive_int, default=1000,
                        help='runs per condition (default 1000, as in the paper)')
    parser.add_argument('--sweep-runs', type=positive_int, default=100,
                        help='convergence only: runs per condition of the P-gain sweep that picks P\'s '
                             'best gains (default 100; at most --runs)')
    parser.add_argument('--vehicle', action='append', default=None, metavar='NAME=FILE',
                        help='convergence only, repeatable: one more vehicle in the comparison, with '
                             "controller_node's parameters from the ROS parameter file FILE (e.g. "
                             'convergence_law, c1, c2, n_source, keep_direction) on the same runs and noise')
    parser.add_argument('--seed', type=_seed, default=0, help='base seed (default 0)')
    where = parser.add_mutually_exclusive_group()
    where.add_argument('--jobs', type=positive_int, default=None,
                       help='worker processes (default: the CPUs available)')
    where.add_argument('--scheduler', type=_scheduler, default=None, metavar='ADDRESS',
                       help='run on a Dask cluster: the scheduler\'s address (tcp://host:8786) or '
                            'local:N (a local cluster of N worker processes); same results as --jobs '
                            '(see docs/experiments.md)')
    # No default here: route writes a new folder under runs/ (like `dhc demo`), the others
    # replace runs/experiments (run() fills it in).
    parser.add_argument('--out', default=None,
                        help='output directory, replaced as a whole (default runs/experiments); route: '
                             'the parent of a new run folder (default runs/)')
    parser.add_argument('--dt', type=_positive_float, default=None,
                        help='control period in seconds (default 0.2, see docs/experiments.md)')
    parser.add_argument('--fit-method', choices=FIT_METHOD_NAMES, default=None,
                        help='robust fit of the homography (default usac_fast: the points have noise '
                             'but no outliers; see docs/experiments.md)')
    parser.add_argument('--arrival', choices=ARRIVAL_NAMES, default=None,
                        help='goal test: crossing (default: the time the path enters the goal ball, '
                             'resolved within the control step) or step (at the control steps only)')
    parser.add_argument('--feature-factors', type=_positive_float, nargs=2, metavar=('LOW', 'HIGH'),
                        default=None, action=_Range,
                        help='multiplicative feature noise (the paper\'s second model): each current-'
                             'image coordinate about the principal point times a factor uniform in '
                             '[LOW, HIGH], e.g. 0.999 1.001, on top of the pixel offsets (default: none)')
    parser.add_argument('--d-factors', type=_positive_float, nargs=2, metavar=('LOW', 'HIGH'),
                        default=None, action=_Range,
                        help='error of d: the laws use f_d d, f_d uniform in [LOW, HIGH] once per run '
                             '(default: exact d)')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    route = parser.add_argument_group('route (docs/route.md)',
                                      'repeats of the taught l_route through the three nodes')
    route.add_argument('--repeats', type=positive_int, default=20,
                       help='repeats, alternately forwards and homing (default 20: 10 each)')
    route.add_argument('--max-offset-m', type=float, default=0.3, metavar='M',
                       help="start offset from the first key's pose (homing: the last key's): uniform in a "
                            'disc of this radius (default 0.3)')
    route.add_argument('--max-offset-deg', type=float, default=10.0, metavar='DEG',
                       help='start yaw offset: uniform in [-DEG, DEG] (default 10)')
    route.add_argument('--ideal', action='store_true',
                       help='the ideal camera and base (default: the realistic ones, `dhc demo --realistic`)')
    route.add_argument('--t-max', type=float, default=120.0, metavar='S',
                       help='time limit of each repeat in seconds (default 120)')


def _settings_doc() -> dict:
    """The choices that are code, not numbers, written next to the numbers."""
    return {
        'pixel_noise': 'nu_f uniform in [low, high], drawn independently for each feature point and '
                       'image coordinate in every step, added to the current image measurements '
                       '(the goal image is the exact projection); C_D and C_H of one run get the '
                       'same noise for the same point in the same step',
        'normal_error': 'n_hat = (f1 n1, 0, f3 n3), f1 and f3 independent uniform in the '
                        "condition's range, drawn once per run; a draw the controller refuses "
                        '(n_hat3 <= 0) is drawn again: it never becomes a run and is never counted '
                        'as a failure (normal_redraws counts them)',
        'distance_d': 'exact (d of the goal camera to the wall) unless d_factors is set: then '
                      'd_hat = f_d d, f_d uniform in d_factors, drawn once per run from a stream of '
                      'its own (SeedSequence(seed, spawn_key=(index of E, i, 2)))',
        'feature_factors': 'none unless set: each current-image coordinate about the principal '
                           'point (the normalized coordinate m = K^-1 p) times an independent factor '
                           'uniform in feature_factors, per point, coordinate and step, shared by the '
                           'vehicles of a run, drawn from a stream of its own (spawn_key=(index of E, '
                           'i, 1)), before the pixel offsets are added',
        'arrival': 'crossing: within each step the vehicle moves on the exact arc of the held '
                   'twist; the arrival time is the first instant the arc enters the goal ball, found '
                   'by halving with a Lipschitz bound to arrival_resolution_s, and the run ends there. '
                   'step: the first control step whose pose is inside',
        'feature_set': 'regular grid over the whole textured wall at the condition\'s spacing; a '
                       'point is measured when it is in front of the camera (depth > min_depth_m) '
                       'and inside the image, in the goal image and in the current one',
        'camera': 'pinhole, no distortion: TUM RGB-D freiburg1 (fx 517.3, fy 516.5, cx 318.6, '
                  'cy 255.3, 640x480); the boundary experiment uses the same focal lengths on an '
                  'image covering +-85 deg (see docs)',
        'homography': 'robust_fit.fit_homography (the tracker\'s code) on the measured points, '
                      'Euclidean H = normalize(K^-1 G K)',
        'fit_failure': 'no homography: zero command for that step',
        'lost': 'fewer than min_points measured features (a zero command cannot bring them '
                'back), or no homography for max_fit_failures steps in a row: the run ends',
        'diverged': 'farther from the goal (x, y) than diverge_factor times the start distance: '
                    'the run ends',
        'laws': {
            'direct': 'C_D: control.direct_command, policy auto, alpha_s = 0',
            'direct_alpha0': 'C_D with alpha_s = alpha_0 = psi - psi_goal (ground truth)',
            'decomposition': 'C_H: decomposition.decomposition_command: OpenCV '
                             'decomposeHomographyMat, solution with the plane in front and the '
                             'normal nearest n_hat, u = (-c1 t3, c1 t1, c2 alpha), same gains, d '
                             'and saturation',
        },
        'vehicle': 'vehicle.integrate_twist (exact SE(2)) of the saturated body twist, held over dt',
        'goal_test': '|(x, y, psi) - goal| < l_e on the ground truth, see arrival',
        'mean_deviations': 'mean over all runs of |dx|, |dy|, |dpsi| (rad) where each run ended '
                           '(a reached run: where its path entered the ball)',
        'winner': 'first to converge; arrival crossing: arrivals closer than arrival_resolution_s '
                  'are ties, given to neither; arrival step: same step goes to the nearer to the '
                  'goal; neither within the time limit: the nearer one at the end is "closest"',
        'yaw_rate_jitter': 'RMS over a run of w_k - w_(k-1), the successive differences of the '
                           'yaw-rate command (rad/s); equals RMS of the second difference of psi / dt',
        'yaw_rate_noise': 'RMS over a run of w_k - w_k(exact H): the yaw-rate command minus the '
                          'command of the same law at the same pose from the exact homography',
        'seeding': 'run i of experiment E: numpy SeedSequence(seed, spawn_key=(index of E, i)); the '
                   "conditions of one experiment share run i's numbers (common random numbers)",
        'noise_free_run': 'per condition one extra run with exact n and no pixel noise',
    }


def _settings(args: argparse.Namespace):
    """FeatureLoopOptions with the command line's --dt and --fit-method over the defaults."""
    import dataclasses

    from dhc_ros.experiments.feature_loop import FeatureLoopOptions

    s = FeatureLoopOptions()
    if args.dt is not None:
        s = dataclasses.replace(s, dt=args.dt)
    if args.fit_method is not None:
        s = dataclasses.replace(s, fit=dataclasses.replace(s.fit, method=args.fit_method))
    if args.arrival is not None:
        s = dataclasses.replace(s, arrival=args.arrival)
    return dataclasses.replace(s, feature_factors=args.feature_factors, d_factors=args.d_factors)


def _terminate(signum, frame):
    raise KeyboardInterrupt(f'signal {signum}')


def run(args: argparse.Namespace) -> int:
    """Run the experiments, write the outputs into --out, print the tables.

    SIGTERM is handled like Ctrl-C: the workers are stopped and no output is left behind.
    """
    import signal

    if args.out is None:
        args.out = 'runs' if args.name == 'route' else os.path.join('runs', 'experiments')
    extras = ()
    if getattr(args, 'vehicle', None):
        if args.name != 'convergence':
            print(f'dhc experiments {args.name}: --vehicle is for convergence only', file=sys.stderr)
            return 2
        from dhc_ros.experiments import convergence_sweep
        try:
            extras, warnings = convergence_sweep.extra_vehicles(args.vehicle)
        except ValueError as exc:
            print(f'dhc experiments convergence: {exc}', file=sys.stderr)
            return 2
        for w in warnings:
            print(f'dhc experiments convergence: warning: {w}', file=sys.stderr)
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        if args.name == 'route':
            return _route(args)
        if args.name == 'normal-estimate':
            from dhc_ros.experiments import normal_sweep
            with open_workers(args) as workers:
                return normal_sweep.run(args, _settings(args), workers)
        if args.name == 'convergence':
            from dhc_ros.experiments import convergence_sweep
            with open_workers(args) as workers:
                return convergence_sweep.run(args, _settings(args), workers, extras)
        return _run(args)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _route(args: argparse.Namespace) -> int:
    """`dhc experiments route` (system/route_experiment.py) with the demo's options and folder."""
    from dhc_ros.cli import demo
    from dhc_ros.system import route_experiment

    def loop_options(start):
        # The demo's LoopOptions for `dhc demo [--realistic] --t-max S`, from a Namespace its
        # parser builds (parsed once the runner has checked --t-max).
        parser = argparse.ArgumentParser()
        demo.add_arguments(parser)
        flags = ['--t-max', repr(args.t_max)] + ([] if args.ideal else ['--realistic'])
        return demo._loop_options(parser.parse_args(flags), start)

    return route_experiment.run(args, loop_options, demo.run_dir)


def _run(args: argparse.Namespace) -> int:
    import cv2
    from tqdm import tqdm

    from dhc_ros.core.robust_fit import FIT_METHODS
    from dhc_ros.experiments import definitions, report, runner

    if NAMES != definitions.NAMES:  # pragma: no cover (guarded by a test)
        raise RuntimeError(f'cli.NAMES {NAMES} differs from definitions.NAMES {definitions.NAMES}')
    if FIT_METHOD_NAMES != tuple(FIT_METHODS):  # pragma: no cover (guarded by a test)
        raise RuntimeError(f'cli.FIT_METHOD_NAMES {FIT_METHOD_NAMES} differs from {tuple(FIT_METHODS)}')
    from dhc_ros.experiments import equivalence
    from dhc_ros.experiments.feature_loop import ARRIVALS

    if ARRIVAL_NAMES != ARRIVALS:  # pragma: no cover (guarded by a test)
        raise RuntimeError(f'cli.ARRIVAL_NAMES {ARRIVAL_NAMES} differs from {ARRIVALS}')
    names = list(NAMES) if args.name == 'all' else [args.name]
    settings = _settings(args)
    total = sum(args.runs * len(definitions.experiment(n).conditions) for n in names)
    t0 = time.perf_counter()
    results, timing = {}, {}
    with open_workers(args) as workers, \
            tqdm(total=total, unit='run', disable=args.no_progress, file=sys.stderr,
                 dynamic_ncols=True) as bar:
        for name in names:
            bar.set_description(name)
            res = runner.run_experiment(name, args.runs, args.seed, settings,
                                        progress=bar.update, workers=workers)
            results[name] = res
            timing[name] = res.wall_s
    sim_wall = time.perf_counter() - t0

    summaries = {name: runner.summarize(res) for name, res in results.items()}
    comparison = None
    if 'compete' in results:
        cond = results['compete'].experiment.conditions[0]
        cam = runner.FeatureCamera(cond.scenario, cond.grid)
        comparison = {'paths': equivalence.noise_free_paths(cam, settings),
                      'command_gap': equivalence.command_gap_near_goal(cond.scenario)}
    markdown = {}
    for name, rows in summaries.items():
        exp = results[name].experiment
        if exp.table == 'compete':
            markdown[name] = report.compete_markdown(exp, rows, args.runs, comparison)
        else:
            markdown[name] = report.reach_markdown(exp, rows, args.runs)

    with report.output_dir(args.out) as tmp:
        for name, text in markdown.items():
            with open(os.path.join(tmp, f'{name}.md'), 'w') as f:
                f.write(text)
            report.write_csv(os.path.join(tmp, f'{name}_runs.csv'), results[name].experiment,
                             results[name].rows)
        with open(os.path.join(tmp, 'summary.md'), 'w') as f:
            f.write('\n'.join(markdown[n] for n in names))
        figures = []
        if 'compete' in results:
            exp = results['compete'].experiment
            ci = [c.key for c in exp.conditions].index(FIG5_LEVEL)
            threads = cv2.getNumThreads()
            cv2.setNumThreads(1)
            try:
                _, outs = runner.run_one('compete', ci, 0, args.seed, settings, record=True)
            finally:
                cv2.setNumThreads(threads)
            traces = {law: o.trace.arrays() for law, o in zip(exp.conditions[ci].laws, outs, strict=True)}
            report.write_fig5(os.path.join(tmp, 'fig5_paths.png'), traces, exp.conditions[ci].scenario,
                              exp.conditions[ci].label)
            # The paper's six levels (the exact-n rows repeat three of them).
            report.write_jitter_figure(os.path.join(tmp, 'yaw_jitter.png'),
                                       [r for r in summaries['compete'] if r['condition']['paper']])
            figures = ['fig5_paths.png', 'yaw_jitter.png']
        payload = {
            'command': ['dhc', 'experiments', args.name, '--runs', str(args.runs), '--seed',
                        str(args.seed), *workers.command()]
                       + ([] if args.dt is None else ['--dt', str(args.dt)])
                       + ([] if args.fit_method is None else ['--fit-method', args.fit_method])
                       + ([] if args.arrival is None else ['--arrival', args.arrival])
                       + ([] if args.feature_factors is None
                          else ['--feature-factors', *map(str, args.feature_factors)])
                       + ([] if args.d_factors is None else ['--d-factors', *map(str, args.d_factors)]),
            'name': args.name, 'runs': args.runs, 'seed': args.seed, **workers.describe(),
            'settings': {**settings.as_dict(), **_settings_doc()},
            'timing': {'simulation_wall_s': sim_wall, 'experiments_wall_s': timing,
                       'total_wall_s': time.perf_counter() - t0, 'cpus': runner.cpu_count(),
                       'python': sys.version.split()[0], 'platform': platform.platform()},
            'figures': figures,
            'experiments': {
                name: {'section': results[name].experiment.section,
                       'title': results[name].experiment.title,
                       'paper': results[name].experiment.paper_summary,
                       'conditions': summaries[name],
                       **({'noise_free_comparison': comparison} if name == 'compete' else {})}
                for name in names},
        }
        report.write_json(os.path.join(tmp, report.MARKER), payload)
    print('\n'.join(markdown[n] for n in names))
    print(f'wrote {os.path.abspath(args.out)} in {time.perf_counter() - t0:.1f} s '
          f'({workers})', file=sys.stderr)
    return 0
