"""`dhc experiments normal-estimate`: scenarios inside (17), seeding independent of the workers."""

import json
import math

import numpy as np

from dhc_ros.cli.main import main
from dhc_ros.core.homography import plane_in_camera
from dhc_ros.experiments import normal_sweep as ne
from dhc_ros.experiments.feature_loop import FeatureLoopOptions


def test_scenarios_are_inside_17_and_seen_from_the_start():
    for run in range(30):
        sc, cam, _ = ne.draw_scenario(ne.run_rng(0, run))
        n, d = plane_in_camera(sc.plane, sc.goal)
        gamma = math.degrees(math.atan2(n[2], n[0]))
        assert ne.GAMMA_DEG[0] <= gamma <= ne.GAMMA_DEG[1]
        assert ne.D_RANGE[0] <= d <= ne.D_RANGE[1]
        assert 0.0 < math.radians(gamma) - sc.start[2] < math.pi
        assert np.count_nonzero(cam.project(sc.start)[1]) >= ne.MIN_START_FEATURES


def test_a_run_reaches_the_goal_with_the_estimate_and_is_reproducible():
    a = ne.run_one(3, 2, 0, FeatureLoopOptions())
    b = ne.run_one(3, 2, 0, FeatureLoopOptions())
    assert a == b
    assert a['vehicles']['estimate']['end'] == 'reached'
    assert a['estimate']['trusted_error_deg'] < 2.0


def test_one_job_two_jobs_and_a_dask_cluster_give_identical_outputs(tmp_path):
    out = {}
    for where in (('--jobs', '1'), ('--jobs', '2'), ('--scheduler', 'local:2')):
        d = tmp_path / where[1].replace(':', '')
        assert main(['experiments', 'normal-estimate', '--runs', '2', *where,
                     '--no-progress', '--out', str(d)]) == 0
        data = json.loads((d / 'results.json').read_text())
        out[where] = data['runs_detail'], data['levels']
        assert data['command'][-2:] == list(where)
        assert (d / 'normal_estimate_accuracy.png').stat().st_size > 0
    assert out['--jobs', '1'] == out['--jobs', '2'] == out['--scheduler', 'local:2']
    assert data['scheduler'] == 'local:2' and data['workers'] == 2


def test_trusted_share_counts_only_the_runs_that_travelled_that_far():
    from dhc_ros.experiments.normal_sweep import _trusted_share

    # Two runs trusted, one untrusted (nan), two that reached the goal before (None).
    assert _trusted_share([0.1, 0.2, math.nan, None, None]) == 2 / 3
    assert math.isnan(_trusted_share([None, None]))
