"""`dhc demo`'s switches."""

import argparse

import pytest

from dhc_ros.cli import demo


def test_realistic_is_a_demo_switch():
    parser = argparse.ArgumentParser()
    demo.add_arguments(parser)
    assert parser.parse_args(['--realistic']).realistic
    assert not parser.parse_args([]).realistic and parser.parse_args([]).noise is None


def parse(*argv):
    parser = argparse.ArgumentParser()
    demo.add_arguments(parser)
    return parser.parse_args(list(argv))


@pytest.mark.parametrize('value', ['0', '-2', 'two', '1.5'])
def test_demo_robots_must_be_a_whole_number_of_at_least_one(value, capsys):
    with pytest.raises(SystemExit):
        parse('--robots', value)
    assert '--robots' in capsys.readouterr().err
    assert parse().robots == 1


@pytest.mark.parametrize('flags, named', [(['--law-only'], '--law-only'), (['--start', '0,0,0'], '--start')])
def test_demo_refuses_switches_that_make_no_sense_with_several_robots(flags, named, tmp_path, capsys):
    assert demo.run(parse('--robots', '2', '--out', str(tmp_path), *flags)) == 2
    err = capsys.readouterr().err
    assert named in err and '--robots' in err
    assert not any(tmp_path.iterdir())  # refused before a run folder is made


def test_demo_refuses_more_robots_than_the_wall_allows(tmp_path, capsys):
    assert demo.run(parse('--robots', '9', '--out', str(tmp_path))) == 2
    assert 'robot 9 of 9' in capsys.readouterr().err
