"""`dhc demo --convergence-law` (and --gain-far): the controller's law, and the arrival figures."""

import argparse
import math

import pytest

from dhc_ros.cli import demo
from dhc_ros.core.convergence import CONVERGENCE_LAWS
from dhc_ros.core.scenario import paper_scenario

SC = paper_scenario()


def parse(*argv):
    parser = argparse.ArgumentParser()
    demo.add_arguments(parser)
    return parser.parse_args(list(argv))


def test_the_cli_spells_the_core_laws():
    assert demo.CONVERGENCE_LAW_NAMES == CONVERGENCE_LAWS


def test_convergence_law_and_gain_far_become_controller_overrides():
    opts = demo._loop_options(parse('--convergence-law', 'scheduled', '--gain-far', '2.5'))
    assert opts.controller['convergence_law'] == 'scheduled'
    assert opts.controller['convergence_gain_far'] == 2.5
    # A base with dynamics: the demo's gain_far for it unless --gain-far is given.
    for flag in ('--realistic', '--realistic-base'):
        opts = demo._loop_options(parse(flag, '--convergence-law', 'scheduled'))
        assert opts.controller['convergence_law'] == 'scheduled'
        assert opts.controller['convergence_gain_far'] == demo.REALISTIC_GAIN_FAR
        assert demo._loop_options(parse(flag, '--convergence-law', 'scheduled', '--gain-far', '3')
                                  ).controller['convergence_gain_far'] == 3.0
        assert 'convergence_gain_far' not in demo._loop_options(parse(flag)).controller
    assert 'convergence_law' not in demo._loop_options(parse()).controller  # the node's default: p


@pytest.mark.parametrize('argv', [['--convergence-law', 'pid'], ['--gain-far', '0'], ['--gain-far', '-1']])
def test_bad_values_are_refused(argv, capsys):
    with pytest.raises(SystemExit):
        parse(*argv)
    assert argv[0] in capsys.readouterr().err


def test_law_only_with_the_scheduled_law_arrives_sooner(capsys):
    assert demo.run(parse('--law-only')) == 0
    p_line = capsys.readouterr().out.strip().splitlines()[-1]
    assert demo.run(parse('--law-only', '--convergence-law', 'scheduled')) == 0
    s_line = capsys.readouterr().out.strip().splitlines()[-1]

    def t(line):
        return float(line.split('after ')[1].split(' s')[0])
    assert t(s_line) < 0.75 * t(p_line)


def test_arrival_figures_from_poses():
    start, goal = SC.start, SC.goal
    # A straight line to the goal that goes 3 cm beyond it on x, then back; t from 10 s.
    poses = [(10.0 + k, start[0] + (goal[0] + 0.03 - start[0]) * k / 10,
              start[1] + (goal[1] - start[1]) * k / 10, start[2] * (1 - k / 10)) for k in range(11)]
    poses.append((21.0, *goal))
    a = demo.arrival_figures(poses, 10.0, goal, start)
    assert a['overshoot_m'] == pytest.approx(0.03)
    assert a['time_to_l_e_s'] == pytest.approx(10.0)  # the first pose within l_e: 3 cm beyond, at t = 20 s
    assert a['lower_bound_s'] == pytest.approx(12.157, abs=1e-3)
    assert a['lower_bound_l_e_s'] < a['lower_bound_s']
    empty = demo.arrival_figures([], None, goal, start)
    assert empty['time_to_l_e_s'] is None and math.isfinite(empty['lower_bound_s'])
