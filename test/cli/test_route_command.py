"""`dhc route teach` of the shipped L-shaped world, and `dhc route check` of good and corrupt routes."""

import json
import math
import shutil

import pytest
import yaml

from dhc_ros.behavior.route import load_route
from dhc_ros.cli.main import main

# Coarse (1 m/s, 4 frames/s) to keep the test fast; the defaults are 0.5 m/s and 10 frames/s.
COARSE = ['--speed', '1.0', '--rate', '4']


@pytest.fixture(scope='module')
def taught(tmp_path_factory):
    base = tmp_path_factory.mktemp('teach')
    out, summary = base / 'l_route', base / 'summary.json'
    rc = main(['route', 'teach', str(out), *COARSE, '--json', str(summary)])
    assert rc == 0
    return out, json.loads(summary.read_text())


def test_the_l_route_teach_has_keys_on_both_legs_and_in_the_turn(taught):
    out, summary = taught
    route = load_route(out)
    keys = route.keys
    assert summary['keys'] == len(keys) and summary['length_m'] == pytest.approx(12.0)
    assert summary['keys_per_m'] == pytest.approx(len(keys) / 12.0, abs=1e-3)
    assert 0.5 <= summary['keys_per_m'] <= 3.0
    leg1 = [k for k in keys if abs(k.pose[1]) < 1e-6 and abs(k.pose[2]) < 1e-6]
    turn = [k for k in keys
            if k.pose[:2] == pytest.approx((6.0, 0.0)) and 0.05 < k.pose[2] < math.pi / 2 - 0.05]
    leg2 = [k for k in keys if k.pose[1] > 0.5 and k.pose[2] == pytest.approx(math.pi / 2)]
    assert len(leg1) >= 3 and len(turn) >= 3 and len(leg2) >= 3
    assert keys[0].pose == (0.0, 0.0, 0.0) and keys[-1].pose == pytest.approx((6.0, 6.0, math.pi / 2))
    for k in keys:
        assert k.n[2] > 0 and k.d > 0 and k.region is not None
    # Along leg 1 the camera faces the wall x = 8, and along leg 2 the wall y = 8: n, d are theirs.
    for k in leg1:
        assert k.n == pytest.approx((0.0, 0.0, 1.0), abs=1e-9) and k.d == pytest.approx(8.0 - k.pose[0])
    for k in leg2:
        assert k.n == pytest.approx((0.0, 0.0, 1.0), abs=1e-9) and k.d == pytest.approx(8.0 - k.pose[1])
    # The poses follow the driving order.
    progress = [k.pose[0] + k.pose[1] + k.pose[2] for k in keys]
    assert progress == sorted(progress)


def test_route_check_lists_every_key(taught, capsys):
    out, summary = taught
    assert main(['route', 'check', str(out)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert f'{summary["keys"]} keys' in lines[0]
    assert len(lines) == 1 + summary['keys']
    assert lines[1].startswith('  0: key_000.png pose [0.000, 0.000, 0.0000]')
    assert ' d 8.000 region 4 points ' in lines[1]


def test_route_check_names_the_key_and_field_of_a_corrupt_route(taught, tmp_path, capsys):
    bad = tmp_path / 'bad'
    shutil.copytree(taught[0], bad)
    doc = yaml.safe_load((bad / 'route.yaml').read_text())
    doc['keys'][1]['d'] = -1.0
    (bad / 'route.yaml').write_text(yaml.safe_dump(doc))
    assert main(['route', 'check', str(bad)]) == 1
    err = capsys.readouterr().err
    assert 'route.yaml: key 1: d must be' in err and 'got -1.0' in err


def test_teach_refuses_an_existing_out_and_leaves_it_alone(tmp_path, capsys):
    out = tmp_path / 'route'
    out.mkdir()
    (out / 'mine.txt').write_text('keep')
    assert main(['route', 'teach', str(out), *COARSE]) == 2
    assert 'exists already' in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ['mine.txt']


def test_teach_reports_a_bad_world_and_a_bad_parameter(tmp_path, capsys):
    world = tmp_path / 'w.yaml'
    world.write_text('version: 1\n'
                     'rectangles: [{name: a, position: [1, 0, 0], size: [1.0, -1.0], image: coffee}]\n')
    assert main(['route', 'teach', str(tmp_path / 'r1'), '--world', str(world)]) == 2
    err = capsys.readouterr().err
    assert str(world) in err and 'size' in err
    assert main(['route', 'teach', str(tmp_path / 'r2'), '--key-error', '0']) == 2
    assert 'key_error' in capsys.readouterr().err
    assert not (tmp_path / 'r1').exists() and not (tmp_path / 'r2').exists()


def test_each_taught_key_has_the_sim_cameras_calibration_beside_it(taught):
    from dhc_ros.behavior.goal_files import GoalCalibration
    from dhc_ros.core.scenario import paper_scenario

    out, _ = taught
    route = load_route(out)  # the sidecars' SHA-256 are checked against their images here
    cam = paper_scenario().camera
    for k in route.keys:
        assert k.calibration == k.image.replace('.png', '.yaml')
        cal = GoalCalibration.load(str(out / k.calibration))
        assert (cal.width, cal.height) == (cam.width, cam.height) and cal.intrinsics == 'camera_info'
        assert cal.K.reshape(-1).tolist() == pytest.approx(cam.K.reshape(-1).tolist())
