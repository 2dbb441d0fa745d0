"""What Table II and the other experiments claim, checked: sub-step arrivals, ties, exact n,
the multiplicative feature noise, the error of d, and results independent of --jobs."""

import argparse
import dataclasses
import json
import math
import os

import numpy as np
import pytest

from dhc_ros.cli import experiments_command
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.core.vehicle import integrate_twist
from dhc_ros.experiments import definitions, equivalence, runner
from dhc_ros.experiments import feature_loop as fl
from dhc_ros.experiments.feature_loop import (
    FeatureCamera,
    FeatureLoopOptions,
    LawSpec,
    first_entry,
    simulate,
)

SETTINGS = FeatureLoopOptions()
STEP = dataclasses.replace(SETTINGS, arrival='step')


def _args(*argv):
    parser = argparse.ArgumentParser()
    experiments_command.add_arguments(parser)
    return parser.parse_args(list(argv))


@pytest.fixture(scope='module')
def paper_camera():
    sc = paper_scenario()
    return FeatureCamera(sc, (33, 25))


def _exact_n():
    return paper_scenario().goal_normal()[0]


# --- first_entry ----------------------------------------------------------------------------

def test_first_entry_finds_a_linear_crossing_to_the_resolution():
    tau = first_entry(lambda t: 0.3 - t, 0.0, 0.3, 0.5, -0.2, 1.0, 1e-6)
    assert 0.3 < tau <= 0.3 + 1e-6


def test_first_entry_finds_a_dip_that_both_ends_miss():
    # Outside the ball at both ends of the step, inside between 0.09 and 0.11.
    def f(t):
        return abs(t - 0.1) - 0.01
    tau = first_entry(f, 0.0, f(0.0), 0.2, f(0.2), 1.0, 1e-6)
    assert 0.09 < tau <= 0.09 + 1e-6


def test_first_entry_returns_none_when_the_bound_rules_a_crossing_out():
    calls = []

    def f(t):
        calls.append(t)
        return 1.0 + t
    assert first_entry(f, 0.0, 1.0, 0.2, 1.2, 1.0, 1e-6) is None
    assert calls == []  # the certificate alone decides
    # A path that comes near (0.005 above the ball) but never enters: found by halving.
    def g(t):
        return abs(t - 0.1) + 0.005
    assert first_entry(g, 0.0, g(0.0), 0.2, g(0.2), 1.0, 1e-6) is None


# --- arrivals between steps -----------------------------------------------------------------

def test_a_run_crossing_between_steps_gets_the_interpolated_time(paper_camera):
    n = _exact_n()
    step = simulate(paper_camera, [LawSpec('direct', record=True)], n, (0.0, 0.0),
                    np.random.default_rng(0), STEP)[0]
    cross = simulate(paper_camera, [LawSpec('direct', record=True)], n, (0.0, 0.0),
                     np.random.default_rng(0), SETTINGS)[0]
    assert step.reached and cross.reached
    dt = SETTINGS.dt
    # The step test reports the first control step inside; the crossing lies in the step before.
    assert step.time - dt < cross.time < step.time
    assert abs(cross.time / dt - round(cross.time / dt)) > 1e-3  # not on the step grid
    # The reported pose is on the held arc at the reported time, at the ball's border.
    tr = cross.trace.arrays()
    k = int(round(step.time / dt)) - 1  # the step in which the path entered
    np.testing.assert_allclose(tr['t'][k], k * dt)
    pose = integrate_twist(tr['poses'][k], tr['commands'][k], cross.time - k * dt)
    goal = np.asarray(paper_scenario().goal)
    np.testing.assert_allclose(pose[:2] - goal[:2], cross.error[:2], atol=1e-9)
    assert SETTINGS.tolerance - 1e-5 < cross.distance < SETTINGS.tolerance
    assert np.linalg.norm(tr['poses'][k] - goal) > SETTINGS.tolerance


def test_same_step_arrivals_are_ordered_by_time_not_by_distance(paper_camera):
    # Noise-free C_D and C_H arrive in the same 0.2 s step; the step test gives that race to
    # the nearer one, the crossing test to the earlier one, and reports how far apart they are.
    n = _exact_n()
    vehicles = [LawSpec('direct'), LawSpec('decomposition')]
    step = simulate(paper_camera, vehicles, n, (0.0, 0.0), np.random.default_rng(0), STEP)
    cross = simulate(paper_camera, vehicles, n, (0.0, 0.0), np.random.default_rng(0), SETTINGS)
    rows = [{'end': o.end, 'time': o.time, 'error': list(o.error)} for o in step]
    assert rows[0]['time'] == rows[1]['time']
    assert runner.winner(*rows)[1] is True  # decided by distance
    rows = [{'end': o.end, 'time': o.time, 'error': list(o.error)} for o in cross]
    verdict, by_distance = runner.winner(*rows, tie_s=SETTINGS.arrival_resolution)
    assert not by_distance
    assert verdict == ('cd_wins' if cross[0].time < cross[1].time else 'ch_wins')
    assert abs(cross[0].time - cross[1].time) > 10 * SETTINGS.arrival_resolution


def test_a_constructed_tie_is_reported_as_a_tie(paper_camera):
    # Two vehicles with the same law and the same noise arrive at the same instant.
    outs = simulate(paper_camera, [LawSpec('direct'), LawSpec('direct')], _exact_n(), (-1.0, 1.0),
                    np.random.default_rng(4), SETTINGS)
    rows = [{'end': o.end, 'time': o.time, 'error': list(o.error)} for o in outs]
    assert runner.winner(*rows, tie_s=SETTINGS.arrival_resolution) == ('tie', False)


def test_winner_with_a_tie_resolution():
    def v(end, t, err):
        return {'end': end, 'time': t, 'error': [err, 0.0, 0.0]}
    res = 1e-6
    assert runner.winner(v('reached', 17.2000001, 0.05), v('reached', 17.2000006, 0.01), res) == \
        ('tie', False)
    assert runner.winner(v('reached', 17.21, 0.01), v('reached', 17.2, 0.05), res) == ('ch_wins', False)
    assert runner.winner(v('timeout', 60.0, 0.2), v('timeout', 60.0, 0.3), res) == ('cd_closest', True)
    assert runner.winner(v('lost', 3.0, 5.0), v('reached', 30.0, 0.05), res) == ('ch_wins', False)


def test_arrival_settings_are_checked():
    with pytest.raises(ValueError, match='arrival must be one of'):
        FeatureLoopOptions(arrival='sometimes')
    with pytest.raises(ValueError, match='arrival_resolution'):
        FeatureLoopOptions(arrival_resolution=0.5)
    assert experiments_command.ARRIVAL_NAMES == fl.ARRIVALS


# --- the exact-n rows -------------------------------------------------------------------------

def test_table_ii_has_exact_n_rows_with_the_same_pixel_noise():
    conds = definitions.experiment('compete').conditions
    exact = [c for c in conds if c.key.endswith(definitions.EXACT_N_SUFFIX)]
    assert [c.pixel_noise for c in exact] == list(definitions.EXACT_N_LEVELS)
    assert all(c.n_factors == (1.0, 1.0) and c.laws == ('direct', 'decomposition') for c in exact)
    for c in exact:
        twin = next(p for p in conds if p.key == c.key[:-len(definitions.EXACT_N_SUFFIX)])
        assert twin.pixel_noise == c.pixel_noise and twin.n_factors == (0.9, 1.1)
    # The exact draw consumes the same numbers as the 10 % one: the pixel noise that follows
    # is the same, so the two rows differ by the normal alone.
    n = _exact_n()
    a, b = runner.run_rng(0, 'compete', 5), runner.run_rng(0, 'compete', 5)
    n_exact, _ = definitions.draw_normal_counted(a, n, (1.0, 1.0))
    definitions.draw_normal_counted(b, n, (0.9, 1.1))
    np.testing.assert_array_equal(n_exact, [n[0], 0.0, n[2]])
    np.testing.assert_array_equal(a.uniform(-1, 1, 8), b.uniform(-1, 1, 8))


def test_exact_n_rows_report_wins_ties_and_the_f3_split():
    res = runner.run_experiment('compete', 2, 3, SETTINGS)
    rows = {r['key']: r for r in runner.summarize(res)}
    for lo, hi in definitions.EXACT_N_LEVELS:
        r = rows[f'nu_f=[{lo:g},{hi:g}]{definitions.EXACT_N_SUFFIX}']
        assert r['cd_wins'] + r['cd_closest'] + r['ch_wins'] + r['ch_closest'] + r['ties'] == 2
        assert r['wins_decided_by_distance_same_step'] == 0
        assert r['cd_win_share_by_n3_factor']['f3>=1']['runs'] == 2  # f3 = 1 exactly
    ci = [c.key for c in res.experiment.conditions].index(f'nu_f=[-2,2]{definitions.EXACT_N_SUFFIX}')
    n = _exact_n()
    assert all(r['n_hat'] == [n[0], n[2]] for r in res.rows[ci])


# --- multiplicative feature noise and the error of d ----------------------------------------

def test_feature_factors_scale_the_coordinates_about_the_principal_point(monkeypatch, paper_camera):
    seen = []
    real = fl.fit_homography

    def spy(goal_uv, cur_uv, k, params):
        seen.append(np.array(cur_uv))
        return real(goal_uv, cur_uv, k, params)
    monkeypatch.setattr(fl, 'fit_homography', spy)
    s = dataclasses.replace(SETTINGS, feature_factors=(1.01, 1.01), time_limit=0.4)
    simulate(paper_camera, [LawSpec('direct')], _exact_n(), (0.0, 0.0), np.random.default_rng(0), s,
             factor_rng=np.random.default_rng(1))
    uv, vis = paper_camera.project(paper_scenario().start)
    c = paper_camera.K[[0, 1], [2, 2]]
    np.testing.assert_allclose(seen[0], c + (uv[vis] - c) * 1.01, rtol=0, atol=1e-9)


def test_feature_factors_change_the_run_and_leave_the_other_draws_alone():
    base = runner.run_one('normal-error', 0, 2, 0, SETTINGS)
    noisy = runner.run_one('normal-error', 0, 2, 0,
                           dataclasses.replace(SETTINGS, feature_factors=(0.995, 1.005)))
    one = runner.run_one('normal-error', 0, 2, 0, dataclasses.replace(SETTINGS, feature_factors=(1.0, 1.0)))
    np.testing.assert_array_equal(base[0].n_hat, noisy[0].n_hat)
    assert base[1][0].time != noisy[1][0].time
    assert base[1][0].time == one[1][0].time  # factors of exactly 1 change nothing
    np.testing.assert_array_equal(base[1][0].error, one[1][0].error)


def test_d_factors_scale_d_and_leave_the_rotation_alone(paper_camera):
    n, d = paper_scenario().goal_normal()
    base = runner.run_one('normal-error', 0, 1, 0, SETTINGS)
    err = runner.run_one('normal-error', 0, 1, 0, dataclasses.replace(SETTINGS, d_factors=(0.5, 1.5)))
    assert base[0].d_hat == d
    assert 0.5 * d <= err[0].d_hat <= 1.5 * d and err[0].d_hat != d
    np.testing.assert_array_equal(base[0].n_hat, err[0].n_hat)  # its own stream
    # d scales the translation command only (Eq. 10): with d/20 nothing saturates at the
    # start, vx is 20 times smaller, the yaw rate the same.
    cmds = []
    for d_hat in (d, d / 20):
        out = simulate(paper_camera, [LawSpec('direct', record=True)], n, (0.0, 0.0),
                       np.random.default_rng(0), dataclasses.replace(SETTINGS, time_limit=0.2), d_hat=d_hat)
        cmds.append(out[0].trace.arrays()['commands'][0])
    assert cmds[0][0] == SETTINGS.limits.vx_max  # saturated with the exact d
    assert cmds[1][0] < SETTINGS.limits.vx_max
    assert cmds[1][2] == pytest.approx(cmds[0][2], abs=1e-12)


@pytest.mark.parametrize('argv, message', [
    (['alpha', '--feature-factors', '1.1', '0.9'], 'LOW must be <= HIGH'),
    (['alpha', '--d-factors', '0', '1'], 'must be finite and > 0'),
    (['alpha', '--d-factors', '1'], 'expected 2 arguments'),
    (['alpha', '--arrival', 'sometimes'], 'invalid choice'),
])
def test_bad_noise_options_give_a_clear_error(argv, message, capsys):
    from dhc_ros.cli.main import main
    with pytest.raises(SystemExit) as exc:
        main(['experiments'] + argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_options_reach_the_settings():
    s = experiments_command._settings(_args('alpha', '--feature-factors', '0.999', '1.001',
                                        '--d-factors', '0.8', '1.2', '--arrival', 'step'))
    assert s.feature_factors == (0.999, 1.001) and s.d_factors == (0.8, 1.2) and s.arrival == 'step'
    default = experiments_command._settings(_args('alpha'))
    assert default.feature_factors is None and default.d_factors is None and default.arrival == 'crossing'


# --- the boundary experiment's redraws --------------------------------------------------------

def test_refused_normals_are_counted():
    n = _exact_n()
    rng = np.random.default_rng(0)
    redraws = [definitions.draw_normal_counted(rng, n, definitions.STRONG_FACTORS)[1] for _ in range(4000)]
    # f3 <= 0 for a quarter of [-1, 3]: (1/4) / (3/4) redraws per accepted draw on average.
    assert np.mean(redraws) == pytest.approx(1 / 3, abs=0.04)
    assert all(definitions.draw_normal_counted(rng, n, definitions.NORMAL_FACTORS)[1] == 0
               for _ in range(200))


# --- the noise-free difference of C_D and C_H ------------------------------------------------

def test_noise_free_laws_agree_to_first_order_only():
    gaps = equivalence.command_gap_near_goal(paper_scenario(), (1.0, 0.03, 0.01, 0.003))
    for law in ('direct', 'direct_alpha0'):
        g = {r['scale']: r[f'{law}_relative_gap'] for r in gaps}
        assert g[1.0] > 0.1  # far from the goal the commands differ by more than 10 %
        # The gap is proportional to the distance: second order in the command.
        assert g[0.01] / 0.01 == pytest.approx(g[0.003] / 0.003, rel=0.05)
        assert g[0.03] / 0.03 == pytest.approx(g[0.01] / 0.01, rel=0.05)


def test_noise_free_paths_differ(paper_camera):
    cond = definitions.experiment('compete').conditions[0]
    cam = FeatureCamera(cond.scenario, cond.grid)
    paths = equivalence.noise_free_paths(cam, SETTINGS)
    assert len(paths) == 4
    main = next(p for p in paths if p['saturation'] and p['direct_law'] == 'direct')
    assert main['direct_end'] == main['ch_end'] == 'reached'
    assert main['max_dxy_m'] > 0.05 and main['max_dpsi_rad'] > 0.01
    assert main['compared_steps'] > 50


# --- independent of the number of workers ------------------------------------------------------

def _conditions(path):
    with open(os.path.join(path, 'results.json')) as f:
        return json.load(f)['experiments']


def test_compete_with_every_option_is_independent_of_jobs(tmp_path):
    outs = []
    for jobs in ('1', '2'):
        out = tmp_path / jobs
        assert experiments_command.run(_args('compete', '--runs', '3', '--seed', '9', '--jobs', jobs,
                                         '--out', str(out), '--feature-factors', '0.999', '1.001',
                                         '--d-factors', '0.9', '1.1', '--no-progress')) == 0
        outs.append(out)
    assert _conditions(outs[0]) == _conditions(outs[1])
    assert (outs[0] / 'compete_runs.csv').read_text() == (outs[1] / 'compete_runs.csv').read_text()
    assert (outs[0] / 'compete.md').read_text() == (outs[1] / 'compete.md').read_text()
    rows = _conditions(outs[0])['compete']['conditions']
    assert len(rows) == 6 + len(definitions.EXACT_N_LEVELS)
    assert 'noise_free_comparison' in _conditions(outs[0])['compete']
    assert all(math.isfinite(r['cd_win_share']) for r in rows)
