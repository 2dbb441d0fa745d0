import math

import numpy as np
import pytest

from dhc_ros.core.control import ZERO
from dhc_ros.core.homography import euclidean_homography
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.core.supervisor import CommandSupervisor
from dhc_ros.params.controller_node import TABLE, ControllerSettings

SC = paper_scenario()
H = euclidean_homography(SC.goal, (0.0, 1.0, 0.2), SC.plane)
PARAMS = dict(TABLE.defaults(), c1=-0.5, c2=-0.5, n=[-math.sqrt(0.5), 0.0, math.sqrt(0.5)], d=math.sqrt(18.0),
              alpha_mode='zero', policy='auto', vx_max=0.5, vy_max=0.5, wz_max=0.5, keep_direction=False,
              min_denominator=0.05, goal_tolerance=0.005, goal_consecutive=3, stop_at_goal=True,
              timeout=0.5, rate=20.0, max_condition=1e4, max_planar_residual=0.2)
S = 1_000_000_000


def test_watchdog_on_an_explicit_clock():
    sup = CommandSupervisor(ControllerSettings.from_parameters(PARAMS))
    assert sup.on_tick(0) == (ZERO, False)  # nothing valid yet: zero from the start
    up = sup.on_homography(H, 1 * S)
    assert up.resumed and not up.goal_reached and up.command != ZERO and up.dropped is None
    assert sup.on_tick(int(1.4 * S)) is None  # fresh
    assert sup.on_tick(int(1.6 * S)) == (ZERO, True)  # stale: newly timed out
    assert sup.on_tick(int(1.7 * S)) == (ZERO, False)
    assert sup.counts == {'received': 1, 'accepted': 1, 'dropped': 0, 'timeouts': 1}


def test_drops_are_counted_by_reason_and_never_give_a_command():
    sup = CommandSupervisor(ControllerSettings.from_parameters(PARAMS))
    bad = np.eye(3)
    bad[1, 1] = math.nan
    up = sup.on_homography(bad, 0)
    assert up.command is None and 'NaN' in up.dropped
    up = sup.on_invalid('homography needs 9 values after data_offset 0, got 8')
    assert up.command is None and '9 values' in up.dropped
    assert sup.counts['dropped'] == 2 and sup.counts['accepted'] == 0
    assert sup.timed_out


def test_stop_at_goal_after_consecutive_identity():
    sup = CommandSupervisor(ControllerSettings.from_parameters(PARAMS))
    outs = [sup.on_homography(np.eye(3), k * S // 30) for k in range(3)]
    assert [o.goal_reached for o in outs] == [False, False, True]
    assert outs[-1].command == ZERO


@pytest.mark.parametrize('name, value, word', [('timeout', 0.0, 'timeout'), ('n', [1.0, 0.0], '3 elements'),
                                               ('goal_consecutive', 0, 'goal_consecutive'),
                                               ('c1', 1.0, 'c1')])
def test_settings_name_the_bad_parameter(name, value, word):
    with pytest.raises(ValueError, match=word):
        ControllerSettings.from_parameters({**PARAMS, name: value})
