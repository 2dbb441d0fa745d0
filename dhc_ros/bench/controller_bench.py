"""Median time per update of the direct law (Eq. 10) and of the decomposition baseline C_H."""

from __future__ import annotations

import argparse
import statistics
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `dhc bench controller`."""
    parser.add_argument('--homographies', type=int, default=600,
                        help='homographies along the paper path (default 600, 20 s at 30 Hz)')
    parser.add_argument('--repeats', type=int, default=41, help='timed passes; the median is reported')


def run(args: argparse.Namespace) -> dict:
    """Time both laws on the same homographies: the paper's start-to-goal closed-loop path."""
    import numpy as np

    from dhc_ros.core.control import ControllerConfig, direct_command
    from dhc_ros.core.decomposition import decomposition_command
    from dhc_ros.core.homography import euclidean_homography
    from dhc_ros.core.law_sim import run_analytic
    from dhc_ros.core.scenario import paper_scenario

    if args.homographies < 1 or args.repeats < 1:
        raise ValueError('--homographies and --repeats must be >= 1')
    sc = paper_scenario()
    n, d = sc.goal_normal()
    cfg = ControllerConfig(n=tuple(n), d=d)
    path = run_analytic(sc.goal, sc.start, sc.plane, cfg).poses
    idx = np.linspace(0, len(path) - 1, args.homographies).round().astype(int)
    # A little noise so that no two inputs are the same (as from a real tracker).
    rng = np.random.default_rng(0)
    hs = [euclidean_homography(sc.goal, path[i], sc.plane) + rng.normal(0, 1e-4, (3, 3)) for i in idx]

    def per_update_us(law) -> float:
        for h in hs[:50]:
            law(h, cfg)  # warm-up
        samples = []
        for _ in range(args.repeats):
            t0 = time.perf_counter_ns()
            for h in hs:
                law(h, cfg)
            samples.append((time.perf_counter_ns() - t0) / len(hs) / 1e3)
        return statistics.median(samples)

    direct = per_update_us(direct_command)
    decomp = per_update_us(decomposition_command)
    return {
        'direct_us': round(direct, 3),
        'decomposition_us': round(decomp, 3),
        'ratio': round(decomp / direct, 3),
        'homographies': len(hs),
        'repeats': args.repeats,
        'what': 'median over passes of the mean time per update of law + saturation, same inputs',
    }
