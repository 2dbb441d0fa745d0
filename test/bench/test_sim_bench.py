"""`dhc bench sim --world`: the renderer timed along a world's route."""

import argparse
import math

import numpy as np
import pytest

from dhc_ros.bench import sim_bench


def test_route_poses_spread_over_the_route_turns_included():
    route = [(0.0, 0.0, 0.0), (6.0, 0.0, 0.0), (6.0, 0.0, math.pi / 2), (6.0, 6.0, math.pi / 2)]
    poses = sim_bench._route_poses(route, 200)
    assert poses.shape == (200, 3)
    np.testing.assert_allclose(poses[0], route[0])
    np.testing.assert_allclose(poses[-1], route[-1])
    # Evenly spaced in metres plus radians turned: 12 + pi/2 over 199 steps.
    steps = np.hypot(*np.diff(poses[:, :2], axis=0).T) + np.abs(np.diff(poses[:, 2]))
    np.testing.assert_allclose(steps, (12.0 + math.pi / 2) / 199, rtol=1e-9)


def test_render_only_with_a_world():
    parser = argparse.ArgumentParser()
    sim_bench.add_arguments(parser)
    args = parser.parse_args(['--world', 'l_route', '--render-only', '--frames', '12', '--repeats', '1'])
    f = sim_bench.run(args)
    assert f['render_world'].endswith('config/worlds/l_route.yaml')
    assert f['render_frames'] == 12 and f['render_ms'] > 0 and f['render_ms_mono8'] > 0
    assert f['sim_overrides'] == {'world_file': 'l_route', 'start_pose': [0.0, 0.0, 0.0]}
    assert 'cpu_percent_30hz' not in f  # sim_node was not started


def test_the_default_is_the_paper_wall():
    parser = argparse.ArgumentParser()
    sim_bench.add_arguments(parser)
    f = sim_bench.run(parser.parse_args(['--render-only', '--frames', '5', '--repeats', '1']))
    assert f['render_world'] == "the paper's wall" and f['sim_overrides'] == {}
    with pytest.raises(FileNotFoundError, match='no_such_world'):
        sim_bench.run(parser.parse_args(['--render-only', '--world', 'no_such_world']))
