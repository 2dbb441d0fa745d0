"""The fleet layout: every robot's task is valid for the paper's wall, and bad layouts are refused."""

import numpy as np
import pytest

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.fleet_layout import MIN_GOAL_COVERAGE, MIN_SHARED_VIEW, fleet_layout, shared_view
from dhc_ros.core.homography import plane_in_camera
from dhc_ros.core.render import PlaneRenderer
from dhc_ros.core.scenario import paper_scenario

SC = paper_scenario()


def renderer(mount=None):
    return PlaneRenderer(SC, np.zeros((2, 2, 3), np.uint8), mount=mount)


def test_robot_one_is_the_papers_task_and_the_others_move_along_the_wall():
    layout = fleet_layout(3, spacing=1.5)
    assert layout[0].goal == SC.goal and layout[0].start == SC.start
    plane = SC.plane
    for k, sc in enumerate(layout):
        for pose, ref in ((sc.goal, SC.goal), (sc.start, SC.start)):
            assert pose[2] == ref[2]  # same heading
            # Same distance to the wall, k * 1.5 m along it.
            assert plane.signed_distance([*pose[:2], 0.0]) == pytest.approx(
                plane.signed_distance([*ref[:2], 0.0]), abs=1e-12)
            assert np.hypot(pose[0] - ref[0], pose[1] - ref[1]) == pytest.approx(1.5 * k, abs=1e-12)
    goals = {sc.goal for sc in layout}
    assert len(goals) == 3


def test_each_goal_has_its_own_n_and_d_and_they_are_the_walls_in_its_camera():
    for sc in fleet_layout(3):
        n, d = sc.goal_normal()
        # d is the distance from the goal to the wall x + y = 10; n points to the wall.
        gx, gy, _ = sc.goal
        assert d == pytest.approx((10.0 - gx - gy) / np.sqrt(2.0), abs=1e-9)
        np.testing.assert_allclose(n, [-np.sqrt(0.5), 0.0, np.sqrt(0.5)], atol=1e-12)


def test_goal_normal_with_a_mount_is_the_level_camera_ahead_of_the_goal():
    mount = CameraMount.from_sequence([0.3, 0.1, 0.2, 0.0, 0.1, 0.2])
    sc = fleet_layout(2)[1]
    n, d = sc.goal_normal(mount)
    gx, gy, gpsi = sc.goal
    c, s = np.cos(gpsi), np.sin(gpsi)
    centre = (gx + c * 0.3 - s * 0.1, gy + s * 0.3 + c * 0.1, gpsi + 0.2)
    n_ref, d_ref = plane_in_camera(sc.plane, centre)
    np.testing.assert_allclose(n, n_ref, atol=1e-12)
    assert d == pytest.approx(d_ref, abs=1e-12)
    assert not np.allclose(n, sc.goal_normal()[0])  # the mount's yaw turns n


def test_every_robot_of_the_layout_sees_the_wall_from_its_goal_and_start():
    r = renderer()
    for sc in fleet_layout(8):
        assert r.coverage(sc.goal) >= MIN_GOAL_COVERAGE
        assert shared_view(r, sc.goal, sc.start) >= MIN_SHARED_VIEW


def test_shared_view_is_all_from_the_goal_itself_and_none_looking_away():
    r = renderer()
    assert shared_view(r, SC.goal, SC.goal) == 1.0
    assert shared_view(r, SC.goal, (SC.start[0], SC.start[1], SC.start[2] + np.pi)) == 0.0
    assert 0.5 < shared_view(r, SC.goal, SC.start) < 1.0  # the start sees most, not all, of it


def test_too_many_robots_are_refused_naming_the_robot():
    with pytest.raises(ValueError, match=r'robot 9 of 9 .*goal camera sees'):
        fleet_layout(9, spacing=1.5)
    assert len(fleet_layout(9, spacing=1.0)) == 9  # closer together they fit


@pytest.mark.parametrize('n, spacing, match', [
    (0, 1.0, 'at least one robot'), (-1, 1.0, 'at least one robot'), (2.0, 1.0, 'at least one robot'),
    (True, 1.0, 'at least one robot'), (2, 0.0, 'spacing'), (2, -1.0, 'spacing'),
    (2, float('nan'), 'spacing'), (2, float('inf'), 'spacing')])
def test_bad_arguments_are_refused(n, spacing, match):
    with pytest.raises(ValueError, match=match):
        fleet_layout(n, spacing)
