"""The presets of `dhc demo --realistic`: valid for each node, geometry consistent, combined whole."""

import numpy as np
import pytest

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.homography import plane_in_camera
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.params import controller_params, presets, sim_params, tracker_params
from dhc_ros.system.closed_loop import LoopOptions

TABLES = {'sim': sim_params.TABLE, 'tracker': tracker_params.TABLE, 'controller': controller_params.TABLE}


@pytest.mark.parametrize('node', list(TABLES))
def test_every_override_is_a_valid_parameter_of_its_node(node):
    table = TABLES[node]
    overrides = presets.REALISTIC[node]
    assert set(overrides) <= set(table.names), 'every override names a parameter the node declares'
    declared = dict(overrides)
    values = {p.name: p.default for p in (table[n] for n in table.names)}
    values.update({k: tuple(v) if isinstance(v, list) else v for k, v in declared.items()})
    table.validate(values)  # raises, naming the parameter, if a value is refused
    if node == 'sim':
        sim_params.SimSettings.from_parameters(values)


def test_the_three_nodes_get_one_mount_and_the_controller_the_level_goal_plane():
    mounts = {node: presets.REALISTIC[node]['camera_mount'] for node in TABLES}
    assert all(m == presets.REALISTIC_MOUNT for m in mounts.values())
    m = CameraMount.from_sequence(presets.REALISTIC_MOUNT)
    assert 0.08 < m.pitch < 0.18  # 5 to 10 degrees down
    sc = paper_scenario()
    gx, gy, gpsi = sc.goal
    c, s = np.cos(gpsi), np.sin(gpsi)
    # The level goal camera: the optical centre of the mounted camera at the goal, yawed by the mount.
    centre = (gx + c * m.x - s * m.y, gy + s * m.x + c * m.y, gpsi + m.yaw)
    n, d = plane_in_camera(sc.plane, centre)
    np.testing.assert_allclose(presets.REALISTIC['controller']['n'], n, atol=1e-12)
    assert presets.REALISTIC['controller']['d'] == pytest.approx(d, abs=1e-12)


def test_presets_combine_and_apply_to_loop_options():
    base = {'sim': {'noise_std': 5.0, 'vx_max': 0.3}}
    both = presets.combine_presets(presets.REALISTIC_CAMERA, base)
    assert both['sim']['noise_std'] == 5.0 and both['sim']['vx_max'] == 0.3
    assert both['sim']['distortion_model'] == 'plumb_bob'
    with pytest.raises(ValueError, match='robot'):
        presets.combine_presets({'robot': {}})
    opts = LoopOptions()
    presets.apply_preset(opts, presets.REALISTIC)
    assert opts.sim['resolution'] == '1280x720' and opts.tracker['camera_mount'] == presets.REALISTIC_MOUNT
    assert presets.REALISTIC_CAMERA['sim']['noise_std'] == 2.0  # the preset itself is not changed
