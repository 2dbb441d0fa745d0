"""`dhc demo --realistic`: the preset is valid for each node and its geometry is consistent."""

import argparse

import numpy as np
import pytest

from dhc_ros import demo
from dhc_ros.closed_loop import LoopOptions
from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.homography import plane_in_camera
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.params import controller_node, sim_node, tracker_node

TABLES = {'sim': sim_node.TABLE, 'tracker': tracker_node.TABLE, 'controller': controller_node.TABLE}
# Parameters other branches add (cam-geo: camera_mount on tracker and controller; cam-img:
# image_transport): until merged, the nodes ignore these overrides.
PENDING = {'tracker': {'camera_mount', 'image_transport'}, 'controller': {'camera_mount'}}


@pytest.mark.parametrize('node', list(TABLES))
def test_every_override_is_a_valid_parameter_of_its_node(node):
    table = TABLES[node]
    overrides = demo.REALISTIC[node]
    declared = {k: v for k, v in overrides.items() if k in table.names}
    assert set(overrides) - set(declared) <= PENDING.get(node, set())
    values = {p.name: p.default for p in (table[n] for n in table.names)}
    values.update({k: tuple(v) if isinstance(v, list) else v for k, v in declared.items()})
    table.validate(values)  # raises, naming the parameter, if a value is refused
    if node == 'sim':
        sim_node.SimNodeSettings.from_parameters(values)


def test_the_three_nodes_get_one_mount_and_the_controller_the_level_goal_plane():
    mounts = {node: demo.REALISTIC[node]['camera_mount'] for node in TABLES}
    assert all(m == demo.REALISTIC_MOUNT for m in mounts.values())
    m = CameraMount.from_sequence(demo.REALISTIC_MOUNT)
    assert 0.08 < m.pitch < 0.18  # 5 to 10 degrees down
    sc = paper_scenario()
    gx, gy, gpsi = sc.goal
    c, s = np.cos(gpsi), np.sin(gpsi)
    # The level goal camera: the optical centre of the mounted camera at the goal, yawed by the mount.
    centre = (gx + c * m.x - s * m.y, gy + s * m.x + c * m.y, gpsi + m.yaw)
    n, d = plane_in_camera(sc.plane, centre)
    np.testing.assert_allclose(demo.REALISTIC['controller']['n'], n, atol=1e-12)
    assert demo.REALISTIC['controller']['d'] == pytest.approx(d, abs=1e-12)


def test_presets_combine_and_apply_to_loop_options():
    base = {'sim': {'noise_std': 5.0, 'vx_max': 0.3}}
    both = demo.combine_presets(demo.REALISTIC_CAMERA, base)
    assert both['sim']['noise_std'] == 5.0 and both['sim']['vx_max'] == 0.3
    assert both['sim']['distortion_model'] == 'plumb_bob'
    with pytest.raises(ValueError, match='robot'):
        demo.combine_presets({'robot': {}})
    opts = LoopOptions()
    demo.apply_preset(opts, demo.REALISTIC)
    assert opts.sim['resolution'] == '1280x720' and opts.tracker['camera_mount'] == demo.REALISTIC_MOUNT
    assert demo.REALISTIC_CAMERA['sim']['noise_std'] == 2.0  # the preset itself is not changed


def test_realistic_is_a_demo_switch():
    parser = argparse.ArgumentParser()
    demo.add_arguments(parser)
    assert parser.parse_args(['--realistic']).realistic
    assert not parser.parse_args([]).realistic and parser.parse_args([]).noise is None
