"""system.route_run: a taught route repeated through the three node processes (ground truth)."""

import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

from dhc_ros.behavior.route import load_route
from dhc_ros.behavior.route_teach import teach_world
from dhc_ros.params import controller_params
from dhc_ros.params.package_files import config_file
from dhc_ros.system.route_run import (
    GOAL_DISTANCE,
    ROUTE_STATUS,
    RouteRun,
    keys_passed,
    path_deviation,
    route_loop_options,
    started_at,
)


def test_path_deviation_is_the_distance_to_the_nearest_segment():
    poly = [(0.0, 0.0), (4.0, 0.0), (4.0, 0.0), (4.0, 3.0)]  # a turn in place: a zero-length segment
    pts = [(1.0, 0.5), (5.0, 1.0), (4.0, 4.0), (-1.0, 0.0), (3.0, 1.5)]
    np.testing.assert_allclose(path_deviation(pts, poly), [0.5, 1.0, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(path_deviation([(3.0, 4.0)], [(0.0, 0.0)]), [5.0])


def test_route_options_repeat_the_route_and_stop_near_a_far_last_key(tmp_path):
    route = _short_route(tmp_path)
    opts = route_loop_options(route, route.folder, _world(tmp_path), (0.1, 0.0, 0.0), reverse=True)
    first = route.keys[0]
    assert opts.tracker == {'goal_source': 'route', 'route_folder': str(route.folder), 'route_reverse': True,
                            'route_autostart': False}  # RouteRun.start, once route/status is heard
    assert opts.sim['goal_pose'] == list(first.pose) and opts.sim['start_pose'] == [0.1, 0.0, 0.0]
    default = controller_params.TABLE.defaults()['goal_tolerance']
    # The first key sees the wall 8 m away: the goal test must pass within GOAL_DISTANCE of it.
    assert first.d == pytest.approx(8.0)
    assert opts.controller['goal_tolerance'] == pytest.approx(min(default, GOAL_DISTANCE / first.d))
    assert ROUTE_STATUS in opts.record_topics


# -- through the processes -------------------------------------------------------------------------
def _world(tmp_path) -> str:
    """The shipped L world with a shorter route: 3 m along leg 1, then a 0.6 rad turn at the end."""
    path = tmp_path / 'short.yaml'
    if not path.exists():
        doc = yaml.safe_load(open(config_file('worlds/l_route.yaml')))
        doc['route'] = [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 0.0, 0.6]]
        path.write_text(yaml.safe_dump(doc))
    return str(path)


def _short_route(tmp_path):
    folder = tmp_path / 'route'
    if not folder.exists():
        teach_world(folder, _world(tmp_path))
    return load_route(folder)


@pytest.fixture
def cpu_load():
    """A busy process on one of the two cores while the repeat runs (stopped by its PID)."""
    proc = subprocess.Popen([sys.executable, '-c', 'while True: pass'])
    try:
        yield proc
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.slow
def test_a_route_is_repeated_forwards_and_home_under_load(tmp_path, cpu_load):
    route = _short_route(tmp_path)
    assert len(route.keys) >= 3  # keys on the leg and in the turn: switches to make
    end = None
    for reverse, start in ((False, np.add(route.keys[0].pose, (0.12, -0.1, 0.05))), (True, None)):
        start = end if start is None else start
        opts = route_loop_options(route, route.folder, _world(tmp_path), start, reverse)
        opts.t_max = 90.0
        with RouteRun(route, opts, log_dir=tmp_path / f'logs_{reverse}', reverse=reverse) as run:
            reached = run.run()
            s = run.summary(reached)
        r = s['route']
        assert reached, (reverse, r['final_key_error'], r['status'], s['tracker_status'])
        err = r['final_key_error']
        assert err['distance_m'] < 0.02 and err['psi_deg'] < 0.5, err
        assert r['path_deviation_rms_m'] < 0.10 and r['path_deviation_max_m'] < 0.25, r
        # Every key handed over in the repeat's order, none skipped (the events tracker_node logged).
        order = route.order(reverse)
        passed = keys_passed(r['events'])
        assert sum('started at key' in e for _, e in r['events']) == 1, r['events']  # heard from the start
        first = started_at(r['events'])
        assert first is not None and passed == order[order.index(first):-1], r['events']
        assert s['dead_processes'] == []
        end = [float(v) for v in run.loop.monitor.rec.poses[-1][1:]]  # homing starts where this ended


@pytest.mark.slow
def test_dhc_demo_route_is_refused_with_law_only(tmp_path):
    env = dict(os.environ)
    out = subprocess.run([sys.executable, '-m', 'dhc_ros.cli.main', 'demo', '--route', '--law-only',
                          '--out', str(tmp_path)], capture_output=True, text=True, env=env, timeout=60)
    assert out.returncode == 2 and '--route cannot go with --law-only' in out.stderr
    assert not any(tmp_path.iterdir())  # nothing half-written


def test_route_demo_targets_are_the_issues():
    from dhc_ros.cli.route_demo import TARGETS, targets_met

    assert TARGETS == {'final_distance_m': 0.02, 'final_psi_deg': 0.5, 'path_deviation_rms_m': 0.10,
                       'path_deviation_max_m': 0.25}
    good = {'final_key_error': {'distance_m': 0.01, 'psi_deg': 0.1}, 'path_deviation_rms_m': 0.05,
            'path_deviation_max_m': 0.2}
    assert all(targets_met(good).values())
    bad = dict(good, path_deviation_max_m=0.3, final_key_error=None)
    met = targets_met(bad)
    assert not met['path_deviation_max_m'] and not met['final_distance_m'] and met['path_deviation_rms_m']
