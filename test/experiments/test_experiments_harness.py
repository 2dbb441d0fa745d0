"""End-to-end checks of `dhc experiments` with tens of runs (budget: under 60 s on 2 cores)."""

import argparse
import csv
import json
import math
import os

import numpy as np
import pytest

from dhc_ros.cli import experiments_command
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.experiments import definitions, report, runner
from dhc_ros.experiments.feature_loop import FeatureCamera, FeatureLoopOptions, LawSpec, simulate

SETTINGS = FeatureLoopOptions()
# Section IV-A reports 100 % in 1000 runs; 20 runs must reach at least this rate.
NORMAL_ERROR_FLOOR = 0.95


def _args(*argv):
    parser = argparse.ArgumentParser()
    experiments_command.add_arguments(parser)
    return parser.parse_args(list(argv))


def _conditions_without_timing(path):
    with open(os.path.join(path, 'results.json')) as f:
        data = json.load(f)
    return {name: e['conditions'] for name, e in data['experiments'].items()}


@pytest.fixture(scope='module')
def all_out(tmp_path_factory):
    """One small `dhc experiments all` run shared by the output checks."""
    out = tmp_path_factory.mktemp('exp') / 'all'
    assert experiments_command.run(_args('all', '--runs', '3', '--seed', '7', '--jobs', '2',
                                         '--out', str(out), '--no-progress')) == 0
    return str(out)


def test_names_match_definitions():
    from dhc_ros.core.robust_fit import FIT_METHODS

    assert experiments_command.NAMES == definitions.NAMES
    assert experiments_command.FIT_METHOD_NAMES == tuple(FIT_METHODS)


def test_fit_method_and_dt_come_from_the_command_line():
    default = experiments_command._settings(_args('alpha'))
    assert default.fit.method == 'usac_fast' and default.dt == SETTINGS.dt
    chosen = experiments_command._settings(_args('alpha', '--fit-method', 'magsac', '--dt', '0.25'))
    assert chosen.fit.method == 'magsac' and chosen.dt == 0.25
    assert chosen.fit.reproj_threshold == default.fit.reproj_threshold
    with pytest.raises(SystemExit):
        _args('alpha', '--fit-method', 'lmeds')


def test_command_is_registered():
    from dhc_ros.cli.main import COMMANDS
    assert COMMANDS['experiments'][0] == 'dhc_ros.cli.experiments_command'


def test_same_seed_same_numbers_and_other_seed_differs():
    a = runner.run_experiment('alpha', 3, 11, SETTINGS)
    b = runner.run_experiment('alpha', 3, 11, SETTINGS)
    c = runner.run_experiment('alpha', 3, 12, SETTINGS)
    assert a.rows == b.rows
    assert a.rows != c.rows


def test_one_job_and_two_jobs_give_identical_outputs(tmp_path):
    one, two = tmp_path / 'one', tmp_path / 'two'
    for out, jobs in ((one, '1'), (two, '2')):
        assert experiments_command.run(_args('alpha', '--runs', '6', '--seed', '5', '--jobs', jobs,
                                         '--out', str(out), '--no-progress')) == 0
    assert _conditions_without_timing(one) == _conditions_without_timing(two)
    assert (one / 'alpha_runs.csv').read_text() == (two / 'alpha_runs.csv').read_text()
    assert (one / 'alpha.md').read_text() == (two / 'alpha.md').read_text()


def test_results_json_is_well_formed(all_out):
    with open(os.path.join(all_out, 'results.json')) as f:
        data = json.load(f)
    assert data['runs'] == 3 and data['seed'] == 7 and data['jobs'] == 2
    for key in ('dt_s', 'time_limit_s', 'c1', 'c2', 'limits', 'fit', 'pixel_noise', 'normal_error',
                'laws', 'winner', 'yaw_rate_jitter', 'seeding'):
        assert key in data['settings'], key
    assert data['settings']['fit']['function'] == 'dhc_ros.core.robust_fit.fit_homography'
    assert data['timing']['simulation_wall_s'] > 0
    assert set(data['experiments']) == set(definitions.NAMES)
    for name, exp in data['experiments'].items():
        conds = exp['conditions']
        assert len(conds) == len(definitions.experiment(name).conditions)
        for c in conds:
            assert c['runs'] == 3
            for k in ('mean_dx', 'mean_dy', 'mean_dpsi'):
                assert k in c
            if name == 'compete':
                counts = [c[k] for k in ('cd_wins', 'cd_closest', 'ch_wins', 'ch_closest')]
                assert sum(counts) + c['ties'] == 3
                assert {'cd', 'ch'} <= set(c)
            else:
                assert c['reached'] + c['not_reached'] == 3
                assert all(math.isfinite(c[k]) for k in ('mean_dx', 'mean_dy', 'mean_dpsi'))


def _markdown_tables(text):
    """Tables of a markdown text as lists of rows (cells stripped)."""
    tables, cur = [], []
    for line in text.splitlines():
        if line.startswith('|'):
            cur.append([c.strip() for c in line.strip('|').split('|')])
        elif cur:
            tables.append(cur)
            cur = []
    if cur:
        tables.append(cur)
    return tables


def test_markdown_tables_have_the_papers_format(all_out):
    with open(os.path.join(all_out, 'alpha.md')) as f:
        table = _markdown_tables(f.read())[0]
    assert table[0][1:] == ['Target reached', 'Target not reached', 'mean dx', 'mean dy', 'mean dpsi']
    assert [r[0] for r in table[2:]] == ['alpha_s = alpha_0', 'alpha_s = 0']
    assert all(int(r[1]) + int(r[2]) == 3 for r in table[2:])
    with open(os.path.join(all_out, 'compete.md')) as f:
        table = _markdown_tables(f.read())[0]
    assert table[0][1:] == ['C_D wins', 'C_D closest', 'C_H wins', 'C_H closest', 'ties']
    assert len(table) == 2 + 6 + len(definitions.EXACT_N_LEVELS)
    for name in definitions.NAMES:
        assert os.path.getsize(os.path.join(all_out, f'{name}.md')) > 0
    with open(os.path.join(all_out, 'summary.md')) as f:
        assert len(_markdown_tables(f.read())) >= 4


def test_csv_has_one_line_per_run_and_vehicle(all_out):
    with open(os.path.join(all_out, 'compete_runs.csv')) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == (6 + len(definitions.EXACT_N_LEVELS)) * 3 * 2
    assert {r['law'] for r in rows} == {'direct', 'decomposition'}
    assert {r['end'] for r in rows} <= set(runner.ENDS)


def test_figures_exist_and_decode(all_out):
    import matplotlib.image as mpimg
    for name in ('fig5_paths.png', 'yaw_jitter.png'):
        img = mpimg.imread(os.path.join(all_out, name))
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
        assert np.ptp(img) > 0  # not blank


def test_no_temporary_directories_are_left(all_out):
    parent = os.path.dirname(all_out)
    assert [e for e in os.listdir(parent) if '.tmp-' in e or '.old-' in e] == []


def test_convergence_rate_of_the_papers_scenario():
    res = runner.run_experiment('normal-error', 20, 0, SETTINGS)
    row = runner.summarize(res)[0]
    assert row['convergence_rate'] >= NORMAL_ERROR_FLOOR
    assert row['noise_free_run'][0]['end'] == 'reached'


def test_shared_noise_gives_identical_vehicles_for_the_same_law():
    sc = paper_scenario()
    cam = FeatureCamera(sc, (17, 13))
    n, _ = sc.goal_normal()
    outs = simulate(cam, [LawSpec('direct'), LawSpec('direct')], n, (-1.0, 1.0),
                    np.random.default_rng(3), SETTINGS)
    assert outs[0].end == outs[1].end == 'reached'
    assert outs[0].time == outs[1].time
    np.testing.assert_array_equal(outs[0].error, outs[1].error)


def test_pixel_noise_changes_the_run():
    sc = paper_scenario()
    cam = FeatureCamera(sc, (17, 13))
    n, _ = sc.goal_normal()
    quiet = simulate(cam, [LawSpec('direct')], n, (0.0, 0.0), np.random.default_rng(3), SETTINGS)[0]
    noisy = simulate(cam, [LawSpec('direct')], n, (-2.0, 2.0), np.random.default_rng(3), SETTINGS)[0]
    assert quiet.reached and noisy.reached
    assert not np.array_equal(quiet.error, noisy.error)


def test_feature_camera_measures_only_points_in_front_and_inside_the_image():
    sc = paper_scenario()
    cam = FeatureCamera(sc, (33, 25))
    uv, vis = cam.project(sc.goal)
    assert vis.all()
    np.testing.assert_allclose(uv, cam.goal_uv)
    assert cam.n_points < cam.all_points.shape[0]  # the goal does not see the whole wall
    _, vis = cam.project((2.0, 2.0, math.pi))  # facing away from the wall
    assert not vis.any()


def test_projection_matches_the_camera_frame_of_homography_py():
    from dhc_ros.core.homography import camera_rotation
    sc = paper_scenario()
    cam = FeatureCamera(sc, (33, 25))
    rng = np.random.default_rng(1)
    for _ in range(10):
        pose = np.array([rng.uniform(-4, 2), rng.uniform(-4, 2), rng.uniform(-0.5, 1.2)])
        uv, vis = cam.project(pose)
        xc = (cam.points - np.array([pose[0], pose[1], 0.0])) @ camera_rotation(pose[2])
        k = cam.K
        expect = np.column_stack([k[0, 0] * xc[:, 0] / xc[:, 2] + k[0, 2],
                                  k[1, 1] * xc[:, 1] / xc[:, 2] + k[1, 2]])
        np.testing.assert_allclose(uv[vis], expect[vis], rtol=0, atol=1e-9)
        assert np.all(xc[vis, 2] > cam.min_z)


def test_a_diverging_vehicle_ends_early():
    # The boundary experiment's reference: the paper's geometry seen by the wide camera. A
    # normal tilted past the start's alpha (gamma_hat = 27 deg < alpha_0 = 45 deg) is what
    # its diverging runs have in common.
    cond = definitions.experiment('boundary').conditions[0]
    cam = FeatureCamera(cond.scenario, cond.grid)
    g = math.radians(27.0)
    out = simulate(cam, [LawSpec('direct')], np.array([math.cos(g), 0.0, math.sin(g)]), (0.0, 0.0),
                   np.random.default_rng(0), SETTINGS)[0]
    assert out.end == 'diverged'
    assert out.time < SETTINGS.time_limit
    assert np.hypot(out.error[0], out.error[1]) > SETTINGS.diverge_factor * math.hypot(6.0, 6.0)


def test_a_vehicle_without_homography_stops_and_is_lost(monkeypatch):
    from dhc_ros.experiments import feature_loop
    monkeypatch.setattr(feature_loop, 'fit_homography', lambda *args, **kwargs: None)
    sc = paper_scenario()
    cam = FeatureCamera(sc, (17, 13))
    n, _ = sc.goal_normal()
    out = simulate(cam, [LawSpec('direct', record=True)], n, (-1.0, 1.0), np.random.default_rng(0),
                   SETTINGS)[0]
    assert out.end == 'lost'
    assert out.fit_failures == SETTINGS.max_fit_failures
    assert out.time == pytest.approx((SETTINGS.max_fit_failures - 1) * SETTINGS.dt)
    poses = out.trace.arrays()['poses']
    np.testing.assert_array_equal(poses, np.broadcast_to(sc.start, poses.shape))  # zero command


def test_draw_normal_stays_in_range_and_redraws_refused_normals():
    n = np.array([-math.sqrt(0.5), 0.0, math.sqrt(0.5)])
    rng = np.random.default_rng(0)
    for _ in range(200):
        f = definitions.draw_normal(rng, n, (0.6, 1.4)) / np.where(n == 0, 1, n)
        assert 0.6 <= f[0] <= 1.4 and 0.6 <= f[2] <= 1.4
        strong = definitions.draw_normal(rng, n, definitions.STRONG_FACTORS)
        assert strong[2] > 0  # the controller refuses n3 <= 0
        assert -1.0 <= strong[0] / n[0] <= 3.0


def test_winner_rules():
    def v(end, t, err):
        return {'end': end, 'time': t, 'error': [err, 0.0, 0.0]}
    assert runner.winner(v('reached', 10.0, 0.04), v('reached', 10.2, 0.01)) == ('cd_wins', False)
    assert runner.winner(v('reached', 10.2, 0.01), v('reached', 10.0, 0.04)) == ('ch_wins', False)
    assert runner.winner(v('reached', 10.0, 0.04), v('reached', 10.0, 0.01)) == ('ch_wins', True)
    assert runner.winner(v('timeout', 60.0, 0.2), v('reached', 30.0, 0.04)) == ('ch_wins', False)
    assert runner.winner(v('timeout', 60.0, 0.2), v('timeout', 60.0, 0.3)) == ('cd_closest', True)
    assert runner.winner(v('lost', 3.0, 5.0), v('timeout', 60.0, 0.3)) == ('ch_closest', True)
    assert runner.winner(v('timeout', 60.0, 0.2), v('timeout', 60.0, 0.2)) == ('tie', True)


@pytest.mark.parametrize('argv, message', [
    (['bogus'], 'invalid choice'),
    (['alpha', '--runs', '0'], 'must be >= 1'),
    (['alpha', '--runs', 'many'], 'expected a whole number'),
    (['alpha', '--jobs', '0'], 'must be >= 1'),
    (['alpha', '--dt', '-0.1'], 'must be finite and > 0'),
])
def test_bad_arguments_give_a_clear_error(argv, message, capsys):
    from dhc_ros.cli.main import main
    with pytest.raises(SystemExit) as exc:
        main(['experiments'] + argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_refuses_to_replace_a_foreign_directory(tmp_path, capsys):
    from dhc_ros.cli.main import main
    out = tmp_path / 'mine'
    out.mkdir()
    (out / 'notes.txt').write_text('keep me')
    assert main(['experiments', 'normal-error', '--runs', '1', '--jobs', '1', '--out', str(out),
                 '--no-progress']) == 2
    assert 'refusing to replace' in capsys.readouterr().err
    assert (out / 'notes.txt').read_text() == 'keep me'


def test_interrupted_output_leaves_nothing(tmp_path):
    out = tmp_path / 'out'
    with pytest.raises(KeyboardInterrupt):
        with report.output_dir(str(out)) as tmp:
            with open(os.path.join(tmp, 'results.json'), 'w') as f:
                f.write('{')
            raise KeyboardInterrupt
    assert os.listdir(tmp_path) == []


def test_previous_output_is_replaced_as_a_whole(tmp_path):
    out = tmp_path / 'out'
    for text in ('old', 'new'):
        with report.output_dir(str(out)) as tmp:
            with open(os.path.join(tmp, report.MARKER), 'w') as f:
                f.write(text)
    assert (out / report.MARKER).read_text() == 'new'
    assert os.listdir(tmp_path) == ['out']
