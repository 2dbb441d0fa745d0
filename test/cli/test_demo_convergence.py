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


def test_gain_near_becomes_an_override_and_a_base_with_dynamics_gets_the_demos():
    assert demo._loop_options(parse('--convergence-law', 'scheduled', '--gain-near', '0')
                              ).controller['convergence_gain_near'] == 0.0
    default = demo._loop_options(parse('--convergence-law', 'scheduled')).controller
    assert 'convergence_gain_near' not in default  # the node's own default
    for flag in ('--realistic', '--realistic-base'):
        c = demo._loop_options(parse(flag, '--convergence-law', 'scheduled')).controller
        assert c['convergence_gain_near'] == demo.REALISTIC_GAIN_NEAR
        assert demo._loop_options(parse(flag, '--convergence-law', 'scheduled', '--gain-near', '3')
                                  ).controller['convergence_gain_near'] == 3.0
        assert 'convergence_gain_near' not in demo._loop_options(parse(flag)).controller


@pytest.mark.parametrize('argv', [['--convergence-law', 'pid'], ['--gain-far', '0'], ['--gain-far', '-1'],
                                  ['--gain-near', '-1'], ['--gain-near', 'fast']])
def test_bad_values_are_refused(argv, capsys):
    with pytest.raises(SystemExit):
        parse(*argv)
    assert argv[0] in capsys.readouterr().err


def _times(out: str) -> tuple[float, float, float]:
    """--law-only's time to l_e, to goal_reached and that over the bound, from what it prints."""
    lines = out.strip().splitlines()
    le = next(x for x in lines if x.startswith('goal reached after'))
    goal = next(x for x in lines if x.startswith('goal_reached'))
    return (float(le.split('after ')[1].split(' s')[0]), float(goal.split('after ')[1].split(' s')[0]),
            float(goal.split('(')[2].split(' x')[0]))


def test_law_only_with_the_scheduled_law_arrives_sooner(capsys):
    assert demo.run(parse('--law-only')) == 0
    p_le, p_goal, p_ratio = _times(capsys.readouterr().out)
    assert demo.run(parse('--law-only', '--convergence-law', 'scheduled')) == 0
    s_le, s_goal, s_ratio = _times(capsys.readouterr().out)
    assert s_le < 0.75 * p_le and s_goal < 0.75 * p_goal
    assert p_le < p_goal and s_le < s_goal  # the goal test fires inside l_e
    assert p_ratio > 1.5 and 1.0 < s_ratio <= 1.15  # issue 25's 1.15 x the bound
    # gain_near 0: the P law's rate inside the vicinity, slower to goal_reached, the same to l_e.
    assert demo.run(parse('--law-only', '--convergence-law', 'scheduled', '--gain-near', '0')) == 0
    z_le, z_goal, _ = _times(capsys.readouterr().out)
    assert z_le == pytest.approx(s_le, abs=0.05) and z_goal > s_goal + 0.5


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
    # The base stands at the start until t = 10 s: the times from the motion's start are the same.
    assert a['motion_start_s'] == pytest.approx(0.0) and a['motion_to_l_e_s'] == pytest.approx(10.0)
    assert a['motion_to_goal_s'] is None  # no goal time given
    empty = demo.arrival_figures([], None, goal, start)
    assert empty['time_to_l_e_s'] is None and math.isfinite(empty['lower_bound_s'])
    assert empty['motion_start_s'] is None


def test_times_from_the_motions_start_leave_the_nodes_start_up_out():
    start, goal = SC.start, SC.goal
    # Standing at the start for 3 s of start-up (the poses stamped from t_start = 100 s), then a
    # straight drive that enters l_e at t = 115 s; the goal test fires at 16 s after t_start.
    still = [(100.0 + 0.5 * k, *start) for k in range(7)]
    drive = [(103.0 + k, start[0] + (goal[0] - start[0]) * k / 12, start[1] + (goal[1] - start[1]) * k / 12,
              start[2] * (1 - k / 12)) for k in range(1, 13)]
    a = demo.arrival_figures(still + drive, 100.0, goal, start, time_goal=16.0)
    assert a['time_to_l_e_s'] == pytest.approx(15.0)
    assert a['motion_start_s'] == pytest.approx(3.0)  # the last pose still at the start
    assert a['motion_to_l_e_s'] == pytest.approx(12.0) and a['motion_to_goal_s'] == pytest.approx(13.0)
    assert a['motion_to_goal_over_bound'] == pytest.approx(13.0 / a['lower_bound_s'], abs=1e-4)


def test_after_a_reset_a_record_that_begins_off_the_start_times_the_motion_from_the_reset():
    start, goal = SC.start, SC.goal
    # The reset asked at 99.98 s, the record (and t_start) from 100 s; the base drives on at once,
    # so the first pose heard is already a frame's travel (1.7 cm) off the start.
    off = [(100.0 + k / 30, start[0] + 0.0167 * (k + 1), start[1], start[2]) for k in range(30)]
    a = demo.arrival_figures(off, 100.0, goal, start, time_goal=13.0, reset_at=99.98)
    assert a['motion_start_from'] == 'reset' and a['motion_start_s'] == pytest.approx(-0.02)
    assert a['motion_to_goal_s'] == pytest.approx(13.02)  # an upper bound: no later start is known
    assert demo.arrival_figures(off, 100.0, goal, start, time_goal=13.0)['motion_start_s'] is None
    # A reset after the first pose says nothing of the motion that pose belongs to.
    late = demo.arrival_figures(off, 100.0, goal, start, time_goal=13.0, reset_at=100.5)
    assert late['motion_start_s'] is None and late['motion_start_from'] is None
    # A record that begins at the start keeps the ground truth's (later, closer) start.
    still = [(100.0, *start), (100.5, *start), *((t + 1.0, x, y, p) for t, x, y, p in off)]
    b = demo.arrival_figures(still, 100.0, goal, start, time_goal=13.0, reset_at=99.98)
    assert b['motion_start_from'] == 'ground truth' and b['motion_start_s'] == pytest.approx(0.5)


def test_no_motion_start_when_the_record_begins_after_the_base_left_the_start():
    start = SC.start
    late = [(5.0, start[0] + 0.5, start[1] + 0.5, start[2]), (6.0, start[0] + 1.0, start[1] + 1.0, start[2])]
    assert demo.motion_start(late, start) is None
    assert demo.arrival_figures(late, 0.0, SC.goal, start, time_goal=20.0)['motion_to_goal_s'] is None
    # Never moving: no start either; a pose within 1 mm and 1 mrad of the first counts as still.
    assert demo.motion_start([(t, *start) for t in range(5)], start) is None
    jitter = [(0.0, *start), (1.0, start[0] + 5e-4, start[1], start[2] + 5e-4),
              (2.0, start[0] + 0.1, start[1], start[2])]
    assert demo.motion_start(jitter, start) == 1.0
