"""core.route_follower: keys take over without a stop, and an H drives the law only with its own key."""

import dataclasses
import math

import numpy as np
import pytest

from dhc_ros.core.control import ControllerConfig, direct_command
from dhc_ros.core.homography import Plane, camera_rotation, euclidean_homography, plane_in_camera, wrap_angle
from dhc_ros.core.route_follower import FollowConfig, RouteFollower
from dhc_ros.core.vehicle import integrate_twist

# An L-shaped route of 11 keys: 5 m along x, a quarter turn at the corner, 5 m along y. Each
# key sees its own wall 2 m ahead of its camera.
KEYS = ([(x, 0.0, 0.0) for x in range(6)] + [(5.0, 0.0, math.pi / 4)]
        + [(5.0, y, math.pi / 2) for y in range(1, 6)])
KEYS = [np.array(k, dtype=float) for k in KEYS]


def wall_ahead(pose, distance=2.0) -> Plane:
    axis = camera_rotation(pose[2]) @ np.array([0.0, 0.0, 1.0])  # the optical axis in the world
    centre = np.array([pose[0], pose[1], 0.0])
    return Plane(tuple(axis), float(axis @ centre + distance))


PLANES = [wall_ahead(k) for k in KEYS]
LAW = ControllerConfig()


def repeat(start, reverse=False, cfg=None, t_max=120.0, dt=1 / 30):
    """The law-only loop (analytic H) through the route: (final pose, follower, speeds, the keys used)."""
    follower = RouteFollower(len(KEYS), cfg or FollowConfig(), reverse=reverse)
    follower.start(t=0.0)
    pose, t, at_goal, speeds, used = np.array(start, dtype=float), 0.0, 0, [], []
    while t < t_max and follower.state != 'arrived':
        k = follower.key
        h = euclidean_homography(KEYS[k], pose, PLANES[k])
        step = follower.on_homography(k, h, t)
        assert step.use and step.key == k
        n, d = plane_in_camera(PLANES[k], KEYS[k])
        cmd = direct_command(h, dataclasses.replace(LAW, n=tuple(n), d=d)).as_array()
        used.append(k)
        if step.final:
            at_goal = at_goal + 1 if np.linalg.norm(h - np.eye(3)) < 0.005 else 0
            if at_goal >= 5:
                follower.arrived()
        pose = integrate_twist(pose, cmd, dt)
        # How much the base moves, as a fraction of its limits (a turn on the spot counts too).
        speeds.append(max(np.hypot(cmd[0], cmd[1]) / LAW.limits.vx_max, abs(cmd[2]) / LAW.limits.wz_max))
        t += dt
    return pose, follower, np.array(speeds), used


@pytest.mark.parametrize('reverse', [False, True], ids=['forwards', 'homing'])
def test_the_route_is_repeated_to_the_last_key_without_stopping_at_the_others(reverse):
    first, last = (KEYS[-1], KEYS[0]) if reverse else (KEYS[0], KEYS[-1])
    pose, follower, speeds, used = repeat(first + [0.1, -0.08, 0.05], reverse)
    assert follower.state == 'arrived'
    assert np.hypot(*(pose[:2] - last[:2])) < 0.02 and abs(wrap_angle(pose[2] - last[2])) < np.radians(0.5)
    order = list(range(len(KEYS)))[::-1] if reverse else list(range(len(KEYS)))
    assert [s[2] for s in follower.switches] == order[1:]  # every key in turn, none skipped
    # No stop between the first switch and the last one: the next key takes over at speed.
    i0, i1 = used.index(order[1]), used.index(order[-1])
    assert speeds[i0:i1].min() > 0.1, speeds[i0:i1].min()


def test_a_homography_against_another_key_never_drives_the_law():
    f = RouteFollower(3)
    f.start(t=0.0)
    far = np.eye(3) + 0.5
    assert f.on_homography(0, far, 0.0).use
    step = f.on_homography(1, np.eye(3), 0.1)  # the tracker is already on the next key: not yet ours
    assert not step.use and 'current key is 0' in step.reason and f.key == 0
    step = f.on_homography(0, np.eye(3) + 0.01, 0.2)  # passed: key 1 takes over
    assert step.use and step.key == 0 and step.switched_to == 1 and f.key == 1
    late = f.on_homography(0, far, 0.3)  # a late H of key 0, after the switch
    assert not late.use and f.key == 1
    f.on_homography(1, np.eye(3), 0.4)
    final = f.on_homography(2, np.eye(3), 0.5)
    assert final.use and final.final and final.switched_to is None  # the last key never switches
    f.arrived()
    assert f.state == 'arrived' and not f.on_homography(2, np.eye(3), 0.6).use


def test_lost_after_the_timeout_and_resumed_by_a_valid_homography_of_the_current_key():
    f = RouteFollower(2, FollowConfig(lost_timeout=0.5))
    f.start(t=0.0)
    f.on_homography(0, np.eye(3) + 0.5, 1.0)
    assert f.on_tick(1.4) == 'following' and f.on_tick(1.6) == 'lost'
    assert not f.on_homography(1, np.eye(3) + 0.5, 1.7).use and f.state == 'lost'  # another key: still lost
    assert f.on_homography(0, np.eye(3) + 0.5, 1.8).use and f.state == 'following'


def test_pause_resume_stop_and_the_nearest_key_to_start_from():
    f = RouteFollower(3, reverse=True)
    assert f.order == [2, 1, 0] and f.state == 'idle'
    assert not f.on_homography(2, np.eye(3), 0.0).use  # not started
    f.start(RouteFollower.nearest({0: 0.9, 1: 0.2, 2: math.inf}), t=0.0)
    assert f.key == 1 and f.position == 1
    f.pause()
    assert not f.on_homography(1, np.eye(3) + 0.5, 0.1).use and f.on_tick(5.0) == 'paused'
    f.resume(t=5.0)
    assert f.on_homography(1, np.eye(3) + 0.5, 5.1).use
    f.stop()
    assert f.state == 'idle' and RouteFollower.nearest({0: math.nan}) is None


@pytest.mark.parametrize('kwargs, words', [({'switch_tolerance': 0.0}, 'switch_tolerance'),
                                           ({'lost_timeout': -1.0}, 'lost_timeout'),
                                           ({'switch_tolerance': math.nan}, 'switch_tolerance')])
def test_bad_follow_settings_are_refused_naming_them(kwargs, words):
    with pytest.raises(ValueError, match=words):
        FollowConfig(**kwargs)
    with pytest.raises(ValueError, match='at least one key'):
        RouteFollower(0)
