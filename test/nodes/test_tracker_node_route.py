"""tracker_node with a route: teach (a joystick drives sim_node, the keys become a route folder)
and the repeat's services over DDS."""

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from rclpy.parameter import Parameter
from rclpy_harness import Harness
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from dhc_ros.behavior.route import load_route
from dhc_ros.msgs.diagnostic_status import status_fields
from dhc_ros.nodes.sim_node import SimNode
from dhc_ros.nodes.tracker_node import TrackerNode

START = (-1.0, -1.0, 0.4)
N = (-math.sqrt(0.5), 0.0, math.sqrt(0.5))  # the paper's wall from the start's heading, roughly


def teach_params(folder, **extra):
    values = {'goal_source': 'teach', 'route_folder': str(folder), 'teach_n': list(N), 'teach_d': 5.0,
              **extra}
    return [Parameter(k, value=v) for k, v in values.items()]


def test_a_drive_with_the_joystick_is_taught_and_written_by_route_finish(tmp_path):
    h = Harness()
    try:
        sim = h.add(SimNode(context=h.context, parameter_overrides=[
            Parameter('start_pose', value=list(START))]))
        tracker = h.add(TrackerNode(context=h.context, parameter_overrides=teach_params(tmp_path / 'taught')))
        assert tracker.configure_error is None
        peer = h.node('joystick')
        cmd = peer.create_publisher(Twist, 'cmd_vel', 10)
        events, homographies = [], []
        peer.create_subscription(DiagnosticArray, 'route/status',
                                 lambda m: events.append(status_fields(m).get('event', '')), 10)
        peer.create_subscription(Float64MultiArray, 'homography', homographies.append, 10)
        finish = peer.create_client(Trigger, 'route/finish')
        drive = Twist()
        drive.linear.x, drive.angular.z = 0.5, 0.05
        peer.create_timer(0.05, lambda: cmd.publish(drive))  # the operator holds the stick for 6 s
        h.spin_for(6.0)
        assert any('key 1 taught' in e for e in events), events
        assert not homographies  # a teach publishes no homography: a running controller stays still
        assert h.spin_until(finish.service_is_ready, 5.0)
        future = finish.call_async(Trigger.Request())
        assert h.spin_until(future.done, 10.0)
        assert future.result().success, future.result().message
        end = np.asarray(sim.sim.pose, dtype=float)
    finally:
        h.close()
    route = load_route(tmp_path / 'taught')
    assert len(route.keys) >= 3
    np.testing.assert_allclose(route.keys[0].pose, START, atol=0.05)
    # The keys' poses are the odometry's: along the drive, each farther from the start.
    dist = [math.hypot(k.pose[0] - START[0], k.pose[1] - START[1]) for k in route.keys]
    assert all(b > a for a, b in zip(dist, dist[1:], strict=False)) and dist[-1] > 2.0
    np.testing.assert_allclose(route.keys[1].n, N, atol=1e-9)
    assert all(k.calibration for k in route.keys)  # each key with the camera_info it was taken with
    assert route.keys[1].d == 5.0
    # The last key is the last frame, where the drive ended (finish makes it a key).
    assert np.hypot(*(np.asarray(route.keys[-1].pose[:2]) - end[:2])) < 0.2


def test_a_teach_into_an_existing_folder_is_refused_at_configure(tmp_path):
    (tmp_path / 'taught').mkdir()
    h = Harness()
    try:
        with pytest.raises(ValueError, match='taught: exists already'):
            TrackerNode(context=h.context, parameter_overrides=teach_params(tmp_path / 'taught'))
    finally:
        h.close()


def test_a_teach_without_the_plane_distance_is_refused_naming_it(tmp_path):
    h = Harness()
    try:
        with pytest.raises(ValueError, match='teach_d is 0'):
            TrackerNode(context=h.context, parameter_overrides=teach_params(tmp_path / 'taught', teach_d=0.0))
    finally:
        h.close()
    assert not (tmp_path / 'taught').exists()


# -- repeating: the route services over DDS ---------------------------------------------------------
def test_the_route_services_pause_resume_and_stop_a_repeat(tmp_path):
    import cv2

    from dhc_ros.behavior.route import RouteKey, write_route
    from dhc_ros.core.homography import plane_in_camera
    from dhc_ros.core.render import DEFAULT_TEXTURE, PlaneRenderer, load_texture
    from dhc_ros.core.scenario import paper_scenario

    sc = paper_scenario()
    renderer = PlaneRenderer(sc, load_texture(DEFAULT_TEXTURE))
    poses = [(0.0, 0.0, 0.27), (1.0, 1.0, 0.14), tuple(sc.goal)]
    keys, images = [], {}
    for i, pose in enumerate(poses):
        n, d = plane_in_camera(sc.plane, pose)
        keys.append(RouteKey(f'k{i}.png', pose, tuple(float(v) for v in n), float(d)))
        images[keys[-1].image] = cv2.cvtColor(renderer.render(pose), cv2.COLOR_BGR2GRAY)
    write_route(tmp_path / 'r', keys, images)
    h = Harness()
    try:
        # The base stands still before key 0 (no controller): the tracker follows key 0.
        before = Parameter('start_pose', value=[-0.8, -0.8, 0.35])
        h.add(SimNode(context=h.context, parameter_overrides=[before]))
        h.add(TrackerNode(context=h.context, parameter_overrides=[
            Parameter('goal_source', value='route'), Parameter('route_folder', value=str(tmp_path / 'r'))]))
        peer = h.node('operator')
        got, events = [], []
        peer.create_subscription(Float64MultiArray, 'homography', got.append, 10)
        peer.create_subscription(DiagnosticArray, 'route/status',
                                 lambda m: events.append(status_fields(m).get('event', '')), 10)
        clients = {n: peer.create_client(Trigger, f'route/{n}') for n in ('start', 'pause', 'stop')}

        def call(name):
            assert h.spin_until(clients[name].service_is_ready, 5.0)
            future = clients[name].call_async(Trigger.Request())
            assert h.spin_until(future.done, 5.0)
            return future.result()

        assert h.spin_until(lambda: len(got) >= 3, 10.0)
        assert int(got[-1].data[0]) == 0 and got[-1].layout.data_offset == 6  # tagged with key 0
        assert call('pause').success
        h.spin_for(0.3)
        paused = len(got)
        h.spin_for(1.0)
        assert len(got) == paused  # no homography while paused: a controller would ramp down
        answer = call('start')
        assert answer.success and 'resumed at key 0' in answer.message
        assert h.spin_until(lambda: len(got) > paused + 3, 5.0)
        assert call('stop').success
        again = call('stop')
        assert not again.success and 'already stopped' in again.message
        assert any('route/pause' in e for e in events) and any('route/stop' in e for e in events)
    finally:
        h.close()
