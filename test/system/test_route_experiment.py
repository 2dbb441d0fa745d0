"""`dhc experiments route` (system/route_experiment.py): offsets, the table, arguments, one short run."""

import argparse
import json
import math

import numpy as np
import pytest

from dhc_ros.cli import experiments_command
from dhc_ros.system import route_experiment as rx


def _args(*argv):
    parser = argparse.ArgumentParser()
    experiments_command.add_arguments(parser)
    return parser.parse_args(['route', *argv])


def test_offsets_are_seeded_within_the_bounds_and_take_both_signs():
    a = rx.sample_offsets(200, 3, 0.3, 10.0)
    np.testing.assert_array_equal(a, rx.sample_offsets(200, 3, 0.3, 10.0))
    assert not np.array_equal(a, rx.sample_offsets(200, 4, 0.3, 10.0))
    assert a.shape == (200, 3)
    assert np.hypot(a[:, 0], a[:, 1]).max() <= 0.3 and np.abs(a[:, 2]).max() <= math.radians(10.0)
    assert (a.min(axis=0) < 0).all() and (a.max(axis=0) > 0).all()
    # Uniform over the disc's area: about a quarter of the draws inside half the radius.
    assert 0.15 < np.mean(np.hypot(a[:, 0], a[:, 1]) < 0.15) < 0.35
    assert not rx.sample_offsets(5, 0, 0.0, 0.0).any()
    assert rx.directions(5) == ['forwards', 'homing', 'forwards', 'homing', 'forwards']


def _summary(reached, dist, rms, worst, time_s, events):
    return {'reached': reached, 'time_s': time_s, 'dead_processes': [],
            'route': {'final_key_error': {'distance_m': dist, 'psi_deg': 0.1}, 'path_deviation_rms_m': rms,
                      'path_deviation_max_m': worst, 'keys': 4, 'keys_per_m': 0.5, 'events': events}}


def test_records_and_the_table_from_synthetic_repeats():
    fwd, home = [0, 1, 2, 3], [3, 2, 1, 0]
    ok = [(1.0, 'started at key 0 (...)'), (5.0, 'key 0 passed (x): key 1 | key 1 passed (y): key 2'),
          (9.0, 'key 2 passed (z): key 3')]
    one_home, one_fwd = [(2.0, 'key 3 passed (x): key 2')], [(1.0, 'key 0 passed (x): key 1')]
    runs = [(0, 'forwards', (0.1, -0.1, 0.05), _summary(True, 0.01, 0.04, 0.1, 20.0, ok), fwd),
            (1, 'homing', (0.0, 0.2, 0.0), _summary(True, 0.02, 0.06, 0.2, 30.0, one_home), home),
            (2, 'forwards', (0.0, 0.0, 0.0), _summary(False, 0.5, 0.08, 0.3, 40.0, one_fwd), fwd)]
    records = [rx.repeat_record(i, d, off, off, s, order, 10.0) for i, d, off, s, order in runs]
    assert records[0]['keys_passed'] == [0, 1, 2] and records[0]['keys_in_order']
    assert records[0]['started_at_key'] == 0 and records[1]['started_at_key'] is None
    assert records[1]['keys_passed'] == [3] and not records[1]['keys_in_order']  # 2 and 1 never passed
    assert records[0]['time_ratio'] == pytest.approx(2.0)
    assert records[0]['offset']['distance_m'] == pytest.approx(math.hypot(0.1, 0.1))
    agg = rx.aggregate(records)
    assert list(agg) == ['forwards', 'homing', 'all']
    f = agg['forwards']
    assert (f['repeats'], f['reached'], f['reached_pct'], f['keys_in_order']) == (2, 1, 50.0, 1)
    assert f['final_distance_cm']['median'] == pytest.approx(25.5) and f['final_distance_cm']['max'] == 50.0
    assert f['max_deviation_cm']['max'] == pytest.approx(30.0)
    assert f['time_ratio_median'] == pytest.approx(3.0)
    assert agg['all']['repeats'] == 3 and agg['homing']['rms_deviation_cm']['median'] == pytest.approx(6.0)
    table = rx.table_markdown(agg)
    assert '| forwards | 2 | 1 (50 %) | 1 | 25.50 / 50.00 |' in table
    assert len(table.strip().split('\n')) == 5  # header, rule and three rows
    json.dumps(records)  # results.json must take them


@pytest.mark.parametrize('flag, value, named', [
    ('--max-offset-m', '-0.1', '--max-offset-m'), ('--max-offset-m', 'nan', '--max-offset-m'),
    ('--max-offset-deg', '120', '--max-offset-deg'), ('--t-max', '0', '--t-max'),
])
def test_bad_arguments_exit_2_naming_the_argument_before_any_folder(tmp_path, capsys, flag, value, named):
    assert experiments_command.run(_args(flag, value, '--out', str(tmp_path / 'out'))) == 2
    assert named in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()


def test_argparse_refuses_zero_repeats(capsys):
    with pytest.raises(SystemExit) as exc:
        _args('--repeats', '0')
    assert exc.value.code == 2 and '--repeats' in capsys.readouterr().err
    assert _args().out is None and _args().repeats == 20  # run() puts route's runs under runs/


@pytest.mark.slow
def test_two_ideal_repeats_reach_the_last_key_and_write_the_run_folder(tmp_path):
    # About 100 s on 2 cores: one forwards and one homing repeat of the 12 m route.
    args = _args('--repeats', '2', '--ideal', '--max-offset-m', '0.05', '--max-offset-deg', '2',
                 '--t-max', '90', '--out', str(tmp_path))
    assert experiments_command.run(args) == 0
    (out,) = tmp_path.iterdir()
    for name in ('results.json', 'table.md', 'route.png', 'route/route.yaml'):
        assert (out / name).is_file(), name
    res = json.loads((out / 'results.json').read_text())
    assert res['complete'] and [r['direction'] for r in res['repeats']] == ['forwards', 'homing']
    assert all(r['reached'] for r in res['repeats']), res['repeats']
    assert res['machine']['cpus'] >= 1 and res['teach']['keys'] >= 10
    assert '| all | 2 | 2 (100 %) |' in (out / 'table.md').read_text()
