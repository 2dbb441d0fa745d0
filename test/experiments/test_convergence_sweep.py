"""`dhc experiments convergence` (experiments/convergence_sweep.py): runs, the sweep's choice, outputs."""

import argparse
import json
import math
from pathlib import Path

import pytest

from dhc_ros.cli import experiments_command
from dhc_ros.core.convergence import CONVERGENCE_LAWS
from dhc_ros.experiments import convergence_sweep as cs
from dhc_ros.experiments.definitions import draw_normal_counted, experiment
from dhc_ros.experiments.runner import run_rng

VEHICLES = (cs.Vehicle('p', 'p'), cs.Vehicle('p_best', 'p', -5.0), cs.Vehicle('scheduled', 'scheduled'))
SHIPPED = Path(__file__).resolve().parents[2] / 'config' / 'experiments'


def _params_file(tmp_path, body: str, name='v.yaml') -> str:
    path = tmp_path / name
    path.write_text('/**:\n  ros__parameters:\n' + ''.join(f'    {line}\n' for line in body.splitlines()))
    return str(path)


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
    extra = _params_file(tmp_path, 'convergence_law: scheduled\nn_source: estimate')
    args = parser.parse_args(['convergence', '--runs', '2', '--sweep-runs', '1', '--jobs', '1', '--out',
                              str(tmp_path / 'out'), '--no-progress', '--vehicle', f'sched_est={extra}'])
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
    # The --vehicle: in the command, the settings, every run, the summary and the tables.
    assert payload['command'][-2:] == ['--vehicle', f'sched_est={extra}']
    assert payload['settings']['extra_vehicles'] == {
        'sched_est': {'convergence_law': 'scheduled', 'parameters': {'n_source': 'estimate'}}}
    assert all('sched_est' in r['vehicles'] for r in payload['runs_detail'][0])
    assert cond['laws']['sched_est']['runs'] == 2 and cond['extras']['sched_est']['over_p'] < 1.0
    text = (out / 'convergence.md').read_text()
    assert '`--vehicle sched_est`' in text and '| sched_est |' in text


def test_a_vehicle_file_gives_controller_node_parameters_over_the_defaults(tmp_path):
    f = _params_file(tmp_path, 'convergence_law: scheduled\nc1: -2.0\nn_source: estimate\nc_3: 1.0\n'
                               'n_features: 300')  # c_3: a typo; n_features: the tracker's
    (v,), warnings = cs.extra_vehicles([f'mine={f}'])
    assert (v.name, v.law, v.gain) == ('mine', 'scheduled', cs.DEFAULT_GAIN)
    assert dict(v.params) == {'c1': -2.0, 'n_source': 'estimate'}
    s = cs.settings_for(v, [-0.7, 0.0, 0.7], 4.0, 'zero', cs.DEFAULT_DT)
    assert (s.law.c1, s.law.c2, s.n_source, s.convergence_law) == (-2.0, cs.DEFAULT_GAIN, 'estimate',
                                                                     'scheduled')
    assert len(warnings) == 1 and "'c_3'" in warnings[0] and warnings[0].startswith('--vehicle mine:')
    # The files docs/convergence.md measures are valid, and name what they say.
    shipped, warnings = cs.extra_vehicles([f'{p.stem}={p}' for p in sorted(SHIPPED.glob('*.yaml'))])
    assert {v.name: (v.law, dict(v.params)) for v in shipped} == {
        'p20_estimate': ('p', {'c1': -20.0, 'c2': -20.0, 'n_source': 'estimate'}),
        'p20_keep_direction': ('p', {'c1': -20.0, 'c2': -20.0, 'keep_direction': True}),
        'scheduled_estimate': ('scheduled', {'n_source': 'estimate'})} and warnings == []


@pytest.mark.parametrize('spec, body, message', [
    ('plain', None, "expected NAME=FILE"),
    ('p_best={f}', 'c1: -2.0', 'differ from p, p_best, scheduled'),
    ('p@-2={f}', 'c1: -2.0', 'differ from'),
    ('a b={f}', 'c1: -2.0', 'letters, digits'),
    ('a={f}.missing', 'c1: -2.0', 'does not exist'),
    ('a={f}', 'n: [1.0, 0.0, 0.0]', 'sets n, which the experiment sets'),
    ('a={f}', 'timeout: 0.01\nalpha_mode: estimated', 'sets alpha_mode, timeout'),
    ('a={f}', 'camera_mount: [0.0, 0.0, 0.0, 0.0, 0.1, 0.0]', 'sets camera_mount'),
    ('a={f}', 'c1: 5.0', 'c1 must be in'),
    ('a={f}', 'convergence_law: fastest', 'convergence_law'),
])
def test_a_bad_vehicle_is_refused_naming_the_problem(tmp_path, spec, body, message):
    f = _params_file(tmp_path, body) if body else ''
    with pytest.raises(ValueError, match=message) as err:
        cs.extra_vehicles([spec.format(f=f)])
    assert str(err.value).startswith('--vehicle')
    with pytest.raises(ValueError, match='given twice'):
        good = _params_file(tmp_path, 'c1: -2.0', 'good.yaml')
        cs.extra_vehicles([f'a={good}', f'a={good}'])


def test_an_extra_vehicle_drives_the_same_data_path_as_the_laws(tmp_path):
    # A file that asks for P at c = -5 gives P best's run (c = -5 here) exactly.
    (v,), _ = cs.extra_vehicles([f'same={_params_file(tmp_path, "c1: -5.0" + chr(10) + "c2: -5.0")}'])
    out = cs.run_one(_cond('IV-C,nu_f=[-0.5,0.5]'), 1, 0, (VEHICLES[1], v))['vehicles']
    assert out['same'] == out['p_best'] and out['same']['end'] == 'reached'


def test_the_command_refuses_a_bad_vehicle_before_it_starts(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    experiments_command.add_arguments(parser)
    bad = _params_file(tmp_path, 'd: 2.0')
    for argv, message in ((['convergence', '--vehicle', f'a={bad}'], 'sets d'),
                          (['alpha', '--vehicle', f'a={bad}'], '--vehicle is for convergence only')):
        args = parser.parse_args(argv + ['--out', str(tmp_path / 'out'), '--no-progress'])
        assert experiments_command.run(args) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()
