"""controller_params: the settings a first real run gets, and what the node warns of at start."""

from pathlib import Path

import pytest

from dhc_ros.params.controller_params import EFFECTIVELY_UNLIMITED, TABLE, ControllerSettings
from dhc_ros.params.files import load_parameter_files, overrides_for

CONFIG = Path(__file__).resolve().parents[2] / 'config'


def shipped(name: str) -> ControllerSettings:
    sections = load_parameter_files([CONFIG / name])
    return ControllerSettings.from_parameters(TABLE.resolve(overrides_for('/controller_node', sections)))


def test_the_real_robot_set_fails_safe():
    s = shipped('robot/controller.yaml')
    assert not s.start_enabled  # nothing moves before `enable`
    assert s.use_stamped_cmd_vel  # Jazzy's ros2_controllers and nav2
    assert all(v < EFFECTIVELY_UNLIMITED for v in s.accel.accel + s.accel.decel)
    assert s.start_warnings() == []


@pytest.mark.parametrize('name', ['controller.yaml', 'robot/controller.yaml'])
def test_limits_that_bound_nothing_are_warned_of_naming_each_axis(name):
    s = shipped(name)
    warnings = s.start_warnings()
    if name == 'controller.yaml':  # the simulator's ideal base: 1e6
        assert len(warnings) == 1 and 'max_accel[x]' in warnings[0] and 'max_decel[yaw]' in warnings[0]
    else:
        assert warnings == []


def test_one_axis_left_unlimited_is_named():
    p = TABLE.resolve({'max_accel': [2.5, 2.5, 3.2], 'max_decel': [2.5, 2.5, 1e6]})
    (warning,) = ControllerSettings.from_parameters(p).start_warnings()
    assert 'max_decel[yaw]' in warning and 'max_accel' not in warning
