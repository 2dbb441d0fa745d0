"""`dhc experiments convergence` (experiments/convergence_sweep.py): runs, the sweep's choice, outputs."""

import argparse
import json
import math

import pytest

from dhc_ros.cli import experiments_command
from dhc_ros.core.convergence import CONVERGENCE_LAWS
from dhc_ros.experiments import convergence_sweep as cs
from dhc_ros.experiments.definitions import draw_normal_counted, experiment
from dhc_ros.experiments.runner import run_rng

VEHICLES = (cs.Vehicle('p', 'p'), cs.Vehicle('p_best', 'p', -5.0), cs.Vehicle('scheduled', 'scheduled'))


def _cond(key):
    return [c.key for c in cs.CONDITIONS].index(key)


def test_conditions_are_the_papers_and_take_the_experiments_random_numbers():
    keys = [c.key for c in cs.CONDITIONS]
    assert keys[:3] == ['IV-A', 'IV-B,alpha_s=0', 'IV-B,alpha_s=est'] and len(keys) == 9
    assert [experiment(c.experiment).conditions[c.index].pixel_noise for c in cs.CONDITIONS[3:]] == [
        (-0.1, 0.1), (-0.2, 0.25), (-0.5, 0.5), (-0.75, 0.75), (-1.0, 1.0), (-2.0, 2.0)]
    assert experiment('alpha').conditions[cs.CONDITIONS[1].index].key == 'alpha_s=0'
    assert cs.CONDITIONS[2].alpha_mode == 'estimated'
    # Run 3 here draws the n_hat of run 3 of the existing experiment.
    c = cs.CONDITIONS[_cond('IV-C,nu_f=[-1,1]')]
    base = experiment(c.experiment).conditions[c.index]
    rng = run_rng(0, c.experiment, 3)
    n_hat, _ = draw_normal_counted(rng, base.scenario.goal_normal()[0], base.n_factors)
    out = cs.run_one(_cond('IV-C,nu_f=[-1,1]'), 3, 0, VEHICLES[:1])
    assert out['n_hat'] == pytest.approx([n_hat[0], n_hat[2]])
    assert set(experiments_command.EXTRA) >= {'convergence'} and set(CONVERGENCE_LAWS) == {'p', 'scheduled'}


@pytest.fixture(scope='module')
def noisy_run():
    return cs.run_one(_cond('IV-C,nu_f=[-0.75,0.75]'), 0, 0, VEHICLES, record=True)


def test_one_noisy_run_all_laws_reach_the_goal_and_scheduled_beats_p(noisy_run):
    v = noisy_run['vehicles']
    for name in ('p', 'p_best', 'scheduled'):
        assert v[name]['end'] == 'reached', (name, v[name])
        assert v[name]['time_le'] < v[name]['time_goal']
        assert v[name]['position_error'] < cs.L_E
        assert v[name]['noise_v'] is not None and v[name]['std_wz'] is not None
    bound = cs.minimum_time_bound(cs.experiment('compete').conditions[0].scenario.start,
                                  cs.experiment('compete').conditions[0].scenario.goal, cs.Limits())
    assert bound < v['scheduled']['time_goal'] < 0.75 * v['p']['time_goal']
    assert v['p_best']['time_goal'] < v['p']['time_goal']
    # The traces are on (t, pose error, ||H - I||_F), ending at goal_reached.
    tr = v['scheduled']['trace']
    assert tr[-1][0] == pytest.approx(v['scheduled']['time_goal']) and tr[-1][2] < 0.005


def test_runs_are_deterministic_and_a_vehicle_does_not_change_the_others(noisy_run):
    again = cs.run_one(_cond('IV-C,nu_f=[-0.75,0.75]'), 0, 0, VEHICLES[::2])
    for name in ('p', 'scheduled'):
        a, b = dict(noisy_run['vehicles'][name]), again['vehicles'][name]
        a.pop('trace')
        assert a == b


def test_best_gain_is_the_fastest_that_keeps_the_default_p_laws_success():
    names = [cs._gain_name(g) for g in (cs.DEFAULT_GAIN,) + cs.SWEEP_GAINS]

    def run(times, ends):
        return {'vehicles': {n: {'end': e, 'time_goal': t, 'time_le': t, 'position_error': 0.0,
                                 'overshoot': [0.0, 0.0], 'noise_v': 0.0, 'noise_wz': 0.0, 'std_v': 0.0,
                                 'std_wz': 0.0} for n, t, e in zip(names, times, ends, strict=True)}}
    ok = ['reached'] * 6
    # -20 is the fastest but loses a run that the default reaches: -10 is the best.
    rows = [run([19, 15, 14, 13, 12.5, 12.0], ok), run([19, 15, 14, 13, 12.5, 60.0], ok[:5] + ['lost'])]
    assert cs.best_gains([rows])[0]['best_gain'] == -10.0
    # Every gain loses a run the default reaches: the default stays.
    rows = [run([19, 15, 14, 13, 12.5, 12.0], ['reached'] + ['lost'] * 5)]
    assert cs.best_gains([rows])[0]['best_gain'] == cs.DEFAULT_GAIN


def test_summary_and_tables_state_the_targets(noisy_run):
    rows = [[noisy_run]] * len(cs.CONDITIONS)
    best = [{'best_gain': -5.0, 'gains': {}}] * len(cs.CONDITIONS)
    summary = cs.summarize(rows, best, {'goal': 12.157, 'l_e': 12.086})
    e = summary[0]
    assert e['laws']['scheduled']['reached'] == 1 and e['targets']['success_ge_p']
    assert e['scheduled_over_p'] == pytest.approx(noisy_run['vehicles']['scheduled']['time_goal']
                                                  / noisy_run['vehicles']['p']['time_goal'])
    text = cs.markdown(summary, 1, 1)
    assert '12.157 s to the goal' in text and '**scheduled**' in text and 'P best, c = -5' in text
    assert text.count('\n| IV-C: factors [0.9, 1.1], nu_f [-0.75, 0.75] px |') == 2  # both tables


def test_the_command_writes_tables_figure_and_json(tmp_path, monkeypatch):
    # One condition and one run per phase keep it short; the same code runs every condition.
    monkeypatch.setattr(cs, 'CONDITIONS', cs.CONDITIONS[3:4])
    monkeypatch.setattr(cs, 'SWEEP_GAINS', (-2.0,))
    parser = argparse.ArgumentParser()
    experiments_command.add_arguments(parser)
    args = parser.parse_args(['convergence', '--runs', '2', '--sweep-runs', '1', '--jobs', '1', '--out',
                              str(tmp_path / 'out'), '--no-progress'])
    assert experiments_command.run(args) == 0
    out = tmp_path / 'out'
    assert {p.name for p in out.iterdir()} == {'convergence.md', 'convergence_error_vs_time.png',
                                              'results.json'}
    payload = json.loads((out / 'results.json').read_text())
    assert payload['runs'] == 2 and payload['sweep_runs'] == 1
    assert payload['command'][:7] == ['dhc', 'experiments', 'convergence', '--runs', '2', '--sweep-runs', '1']
    assert payload['bounds_s']['goal'] == pytest.approx(12.157, abs=1e-3)
    assert payload['sweep'][0]['best_gain'] in (-0.5, -2.0)
    (cond,) = payload['conditions']
    assert cond['laws']['scheduled']['runs'] == 2 and math.isfinite(cond['laws']['p']['time_goal_median'])
