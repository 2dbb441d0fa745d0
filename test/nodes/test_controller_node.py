import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter
from rclpy_harness import Harness
from std_msgs.msg import Bool, Float64MultiArray
from std_srvs.srv import SetBool

from dhc_ros.core.control import ControllerConfig, direct_command
from dhc_ros.core.homography import euclidean_homography
from dhc_ros.core.ramp import min_transition_time
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.msgs.homography_msg import homography_to_msg
from dhc_ros.nodes.controller_node import ControllerNode
from dhc_ros.nodes.qos import LATCHED

SC = paper_scenario()
H_START = euclidean_homography(SC.goal, (0.0, 1.0, 0.2), SC.plane)


@pytest.fixture
def rig(request):
    overrides = getattr(request, 'param', [])
    h = Harness()
    ctrl = h.add(ControllerNode(context=h.context, parameter_overrides=overrides))
    peer = h.node('peer')
    stamped = ctrl.get_parameter('use_stamped_cmd_vel').value
    got = {'cmd': [], 'goal': []}
    peer.create_subscription(TwistStamped if stamped else Twist, 'cmd_vel',
                             lambda m: got['cmd'].append((time.monotonic(), m)), 10)
    peer.create_subscription(Bool, 'goal_reached', lambda m: got['goal'].append(m.data), 10)
    pub = peer.create_publisher(Float64MultiArray, 'homography', 10)
    # Wait for discovery both ways before the test starts talking.
    assert h.spin_until(lambda: pub.get_subscription_count() > 0 and ctrl.count_subscribers('cmd_vel') > 0,
                        5.0)
    yield h, ctrl, pub, got
    h.close()


def twist_of(m):
    t = m.twist if isinstance(m, TwistStamped) else m
    return np.array([t.linear.x, t.linear.y, t.angular.z])


def test_published_h_gives_the_expected_twist(rig):
    h, ctrl, pub, got = rig
    pub.publish(homography_to_msg(H_START))
    expected = direct_command(H_START, ControllerConfig()).as_array()
    assert h.spin_until(lambda: any(np.linalg.norm(twist_of(m)) > 0 for _, m in got['cmd']), 3.0)
    moving = [twist_of(m) for _, m in got['cmd'] if np.linalg.norm(twist_of(m)) > 0]
    np.testing.assert_allclose(moving[0], expected, atol=1e-12)
    assert h.spin_until(lambda: got['goal'], 2.0)
    assert got['goal'][-1] is False


def test_identity_reports_goal_reached_and_stops(rig):
    h, ctrl, pub, got = rig
    for _ in range(6):
        pub.publish(homography_to_msg(np.eye(3)))
        h.spin_for(0.02)
    assert h.spin_until(lambda: got['goal'] and got['goal'][-1], 2.0)
    assert np.all(twist_of(got['cmd'][-1][1]) == 0.0)


def test_watchdog_zero_within_timeout_plus_one_period_and_recovers(rig):
    h, ctrl, pub, got = rig
    timeout, period = 0.5, 1.0 / 20.0
    end = time.monotonic() + 0.6
    while time.monotonic() < end:  # a stream of valid input at ~30 Hz
        pub.publish(homography_to_msg(H_START))
        h.spin_for(0.033)
    assert np.linalg.norm(twist_of(got['cmd'][-1][1])) > 0
    stopped_input = time.monotonic()
    assert h.spin_until(lambda: np.all(twist_of(got['cmd'][-1][1]) == 0), timeout + 1.0)
    first_zero = next(t for t, m in got['cmd'] if t > stopped_input and np.all(twist_of(m) == 0))
    # The zero came within timeout + one watchdog period (plus scheduling slack of this test).
    assert first_zero - stopped_input <= timeout + period + 0.1
    # It stays at zero while nothing valid arrives ...
    n_before = len(got['cmd'])
    h.spin_for(0.3)
    assert len(got['cmd']) > n_before
    assert all(np.all(twist_of(m) == 0) for _, m in got['cmd'][n_before:])
    assert ctrl.counts['timeouts'] == 1
    # ... and control resumes with valid input.
    pub.publish(homography_to_msg(H_START))
    assert h.spin_until(lambda: np.linalg.norm(twist_of(got['cmd'][-1][1])) > 0, 2.0)


def bad_messages():
    nan = np.eye(3)
    nan[0, 1] = math.nan
    inf = np.eye(3)
    inf[2, 2] = math.inf
    short = Float64MultiArray(data=[1.0] * 8)
    singular = np.zeros((3, 3))
    skew = np.eye(3)
    skew[1] = [0.6, 1.0, 0.4]  # far from planar motion
    return [homography_to_msg(nan), homography_to_msg(inf), short, homography_to_msg(singular),
            homography_to_msg(skew), homography_to_msg(np.diag([1.0, 1.0, 1e-9]))]


def test_bad_input_never_reaches_the_wheels(rig):
    h, ctrl, pub, got = rig
    for msg in bad_messages() * 3:
        pub.publish(msg)
        h.spin_for(0.01)  # keep within the depth-10 queue
    assert h.spin_until(lambda: ctrl.counts['received'] == 18, 3.0)
    h.spin_for(0.6)  # let the watchdog fire too
    assert ctrl.counts['dropped'] == 18 and ctrl.counts['accepted'] == 0
    assert got['cmd'], 'the watchdog publishes zero while input is bad'
    assert all(np.all(twist_of(m) == 0) and np.all(np.isfinite(twist_of(m))) for _, m in got['cmd'])
    # Still serving afterwards.
    pub.publish(homography_to_msg(H_START))
    assert h.spin_until(lambda: np.linalg.norm(twist_of(got['cmd'][-1][1])) > 0, 2.0)


@pytest.mark.parametrize('rig', [[Parameter('use_stamped_cmd_vel', value=True),
                                  Parameter('cmd_frame_id', value='base_footprint')]], indirect=True)
def test_twist_stamped_mode(rig):
    h, ctrl, pub, got = rig
    pub.publish(homography_to_msg(H_START))
    assert h.spin_until(lambda: any(np.linalg.norm(twist_of(m)) > 0 for _, m in got['cmd']), 3.0)
    msg = next(m for _, m in got['cmd'] if np.linalg.norm(twist_of(m)) > 0)
    assert isinstance(msg, TwistStamped)
    assert msg.header.frame_id == 'base_footprint'
    assert msg.header.stamp.sec > 0


@pytest.mark.parametrize('name, value, word', [
    ('c1', 0.3, 'c1'),
    ('c2', 0.0, 'c2'),
    ('d', 0.0, 'Parameter d out of range'),
    ('n', [0.0, 0.0, 0.0], 'zero vector'),
    ('n', [0.5, 0.0, -0.5], r'n\[2\]'),
    ('n', [0.0, 1.0], '3 elements'),
    ('policy', 'V', 'policy'),
    ('timeout', 0.0, 'timeout'),
])
def test_bad_parameter_update_is_refused_with_its_reason(rig, name, value, word):
    h, ctrl, pub, got = rig
    before = ctrl.get_parameter(name).value
    result = ctrl.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful
    assert word.replace('\\', '') in result.reason or __import__('re').search(word, result.reason)
    assert list(ctrl.get_parameter(name).value) == list(before) if name == 'n' else \
        ctrl.get_parameter(name).value == before


def test_good_parameter_update_takes_effect(rig):
    h, ctrl, pub, got = rig
    assert ctrl.set_parameters([Parameter('c1', value=-0.25)])[0].successful
    pub.publish(homography_to_msg(H_START))
    expected = direct_command(H_START, ControllerConfig(c1=-0.25)).as_array()
    assert h.spin_until(lambda: any(np.linalg.norm(twist_of(m)) > 0 for _, m in got['cmd']), 3.0)
    moving = [twist_of(m) for _, m in got['cmd'] if np.linalg.norm(twist_of(m)) > 0]
    np.testing.assert_allclose(moving[-1], expected, atol=1e-12)


def test_bad_parameter_at_start_is_refused():
    h = Harness()
    try:
        with pytest.raises((ValueError, ParameterException), match='c2'):
            ControllerNode(context=h.context, parameter_overrides=[Parameter('c2', value=-0.0)])
    finally:
        h.close()


def test_any_non_finite_h_makes_the_node_publish_only_zero():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    h = Harness()
    try:
        ctrl = h.add(ControllerNode(context=h.context))
        peer = h.node('peer')
        cmds = []
        peer.create_subscription(Twist, 'cmd_vel', lambda m: cmds.append(twist_of(m)), 10)
        pub = peer.create_publisher(Float64MultiArray, 'homography', 10)
        assert h.spin_until(lambda: pub.get_subscription_count() > 0, 5.0)
        finite = st.floats(-1e6, 1e6)
        bad = st.sampled_from([math.nan, math.inf, -math.inf])

        @settings(max_examples=40, deadline=None, derandomize=True)
        @given(vals=st.lists(finite, min_size=9, max_size=9), where=st.sets(st.integers(0, 8), min_size=1),
               fill=bad)
        def publish_one(vals, where, fill):
            for i in where:
                vals[i] = fill
            before = ctrl.counts['received']
            pub.publish(homography_to_msg(np.array(vals).reshape(3, 3)))
            assert h.spin_until(lambda: ctrl.counts['received'] > before, 2.0)

        publish_one()
        h.spin_for(0.6)
        assert ctrl.counts['accepted'] == 0 and ctrl.counts['dropped'] == ctrl.counts['received'] >= 40
        assert cmds and all(np.all(c == 0.0) for c in cmds)
    finally:
        h.close()


def test_parameters_set_through_the_service_from_another_node(rig):
    # The path `ros2 param set` takes: a SetParameters request over DDS, arrays as ParameterValue.
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    h, ctrl, pub, got = rig
    client = h.node('param_client').create_client(SetParameters, '/controller_node/set_parameters')
    assert client.wait_for_service(timeout_sec=5.0)

    def call(name, value: ParameterValue):
        fut = client.call_async(SetParameters.Request(parameters=[ParameterMsg(name=name, value=value)]))
        assert h.spin_until(fut.done, 5.0)
        return fut.result().results[0]

    good = call('n', ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                    double_array_value=[-0.6, 0.0, 0.8]))
    assert good.successful, good.reason
    assert list(ctrl.get_parameter('n').value) == [-0.6, 0.0, 0.8]
    bad = call('n', ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[0.0, 1.0]))
    assert not bad.successful and '3 elements' in bad.reason
    out = call('vx_max', ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.0))
    assert not out.successful and 'vx_max' in out.reason
# -- acceleration limits, enable, e-stop, zero hold (through DDS) -------------------------------

H_FAR = euclidean_homography(SC.goal, (4.0, 0.0, 0.8), SC.plane)  # the law saturates every axis
ACCEL, DECEL = [1.0, 1.0, 2.0], [2.0, 2.0, 4.0]
LIMITS = [Parameter('max_accel', value=ACCEL), Parameter('max_decel', value=DECEL)]


def stream(h, pub, msg, seconds, period=0.033):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pub.publish(homography_to_msg(msg))
        h.spin_for(period)


def call_enable(h, peer, value: bool):
    client = peer.create_client(SetBool, 'enable')
    try:
        assert h.spin_until(client.service_is_ready, 5.0)
        future = client.call_async(SetBool.Request(data=value))
        assert h.spin_until(future.done, 5.0)
        return future.result()
    finally:
        peer.destroy_client(client)


def stamp_ns(m):
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


@pytest.mark.parametrize('rig', [LIMITS + [Parameter('use_stamped_cmd_vel', value=True)]], indirect=True)
def test_published_commands_respect_the_limits_up_and_down(rig):
    h, ctrl, pub, got = rig
    stream(h, pub, H_FAR, 1.2)  # long enough to reach the saturated command (0.5 / 1 m/s^2)
    assert h.spin_until(lambda: ctrl.supervisor.state == 'timed_out' and ctrl.supervisor.silent, 3.0)
    msgs = [m for _, m in got['cmd']]
    v = np.array([twist_of(m) for m in msgs])
    t = [stamp_ns(m) for m in msgs]  # integer ns: seconds since 1970 in a float lose 0.2 us
    law = direct_command(H_FAR, ControllerConfig()).as_array()
    assert np.abs(v).max(axis=0) == pytest.approx(np.abs(law))  # it got there ...
    for i in range(1, len(v)):  # ... and no two consecutive commands broke a limit, by their stamps
        for axis in range(3):
            need = min_transition_time(v[i - 1, axis], v[i, axis], ACCEL[axis], DECEL[axis])
            assert need <= (t[i] - t[i - 1]) * 1e-9 * (1 + 1e-9) + 1e-12, (i, axis, v[i - 1], v[i])
    # The ramp down after the timeout: 0.5 m/s at 2 m/s^2 and 20 Hz, at most 0.1 m/s a tick (less
    # when the timer fires early), so at least four commands between 0.5 and 0: no jump to zero.
    last_full = len(v) - 1 - int(np.argmax(np.abs(v[::-1, 0]) == 0.5))
    ramp = [x for x in np.abs(v[last_full:, 0]) if 0.0 < x < 0.5]
    assert len(ramp) >= 4 and ramp[0] >= 0.4 - 1e-12


@pytest.mark.parametrize('rig', [LIMITS + [Parameter('zero_hold', value=0.3)]], indirect=True)
def test_enable_service_pauses_with_a_ramp_and_resumes(rig):
    h, ctrl, pub, got = rig
    stream(h, pub, H_FAR, 0.8)
    assert np.linalg.norm(twist_of(got['cmd'][-1][1])) > 0.5
    res = call_enable(h, h.node('caller'), False)
    assert res.success and 'disabled' in res.message
    n0 = len(got['cmd'])
    stream(h, pub, H_FAR, 1.2)  # valid input keeps coming: disabled is what stops it
    after = [twist_of(m) for _, m in got['cmd'][n0:]]
    vx = [abs(x[0]) for x in after]
    assert vx[0] < 0.5 and vx[0] >= 0.4 - 1e-12  # one tick's worth of decel, not a jump to zero
    assert all(b <= a for a, b in zip(vx, vx[1:], strict=False))  # only slowing down
    assert any(0.0 < x < 0.4 for x in vx) and vx[-1] == 0.0
    assert ctrl.supervisor.state == 'disabled' and ctrl.supervisor.silent
    n1 = len(got['cmd'])
    stream(h, pub, H_FAR, 0.3)
    assert len(got['cmd']) == n1  # silent while disabled
    assert got['goal'][-1] is False  # goal_reached still comes with each homography
    res = call_enable(h, h.node('caller2'), True)
    assert res.success
    stream(h, pub, H_FAR, 0.3)
    moving = [twist_of(m) for _, m in got['cmd'][n1:]]
    assert moving and 0.0 < abs(moving[0][0]) <= 1.0 * 0.05 + 1e-12  # ramps up again from zero


@pytest.mark.parametrize('rig', [[Parameter('start_enabled', value=False)]], indirect=True)
def test_start_disabled_waits_for_the_service(rig):
    h, ctrl, pub, got = rig
    stream(h, pub, H_FAR, 0.5)
    assert all(np.all(twist_of(m) == 0) for _, m in got['cmd'])
    assert call_enable(h, h.node('caller'), True).success
    stream(h, pub, H_FAR, 0.3)
    assert np.linalg.norm(twist_of(got['cmd'][-1][1])) > 0


def test_latched_estop_before_start_holds_until_cleared_and_enabled():
    h = Harness()
    try:
        panel = h.node('estop_panel')
        estop = panel.create_publisher(Bool, 'estop', LATCHED)
        estop.publish(Bool(data=True))  # latched, before the controller exists
        h.spin_for(0.2)
        ctrl = h.add(ControllerNode(context=h.context, parameter_overrides=LIMITS))
        peer = h.node('peer')
        cmds, status = [], []
        peer.create_subscription(Twist, 'cmd_vel', lambda m: cmds.append(twist_of(m)), 10)
        peer.create_subscription(DiagnosticArray, 'controller/status',
                                 lambda m: status.append({kv.key: kv.value for kv in m.status[0].values}), 10)
        pub = peer.create_publisher(Float64MultiArray, 'homography', 10)
        assert h.spin_until(lambda: ctrl.supervisor.estop and pub.get_subscription_count() > 0, 5.0)
        stream(h, pub, H_FAR, 0.5)
        assert all(np.all(c == 0) for c in cmds)
        assert h.spin_until(lambda: status and status[-1]['state'] == 'estop', 2.5)
        res = call_enable(h, peer, True)
        assert not res.success and 'e-stop is active' in res.message
        estop.publish(Bool(data=False))
        assert h.spin_until(lambda: not ctrl.supervisor.estop, 2.0)
        stream(h, pub, H_FAR, 0.3)
        assert all(np.all(c == 0) for c in cmds)  # clearing alone does not restart servoing
        assert ctrl.supervisor.state == 'disabled'
        assert call_enable(h, peer, True).success
        stream(h, pub, H_FAR, 0.3)
        assert np.linalg.norm(cmds[-1]) > 0
    finally:
        h.close()


@pytest.mark.parametrize('rig', [LIMITS], indirect=True)
def test_a_volatile_estop_publisher_stops_at_once_without_a_ramp(rig):
    h, ctrl, pub, got = rig
    button = h.node('button').create_publisher(Bool, 'estop', 10)  # `ros2 topic pub` QoS
    assert h.spin_until(lambda: button.get_subscription_count() > 0, 5.0)
    stream(h, pub, H_FAR, 1.0)
    assert abs(twist_of(got['cmd'][-1][1])[0]) == 0.5
    n0 = len(got['cmd'])
    button.publish(Bool(data=True))
    assert h.spin_until(lambda: len(got['cmd']) > n0, 2.0)
    h.spin_for(0.05)
    first = twist_of(got['cmd'][n0][1])
    later = [twist_of(m) for _, m in got['cmd'][n0:]]
    # The first command after the e-stop is zero (maybe after one homography already in flight).
    assert np.all(first == 0) or np.all(twist_of(got['cmd'][n0 + 1][1]) == 0)
    assert all(np.all(c == 0) for c in later[1:])


@pytest.mark.parametrize('rig', [[Parameter('zero_hold', value=0.3)]], indirect=True)
def test_after_zero_hold_only_the_teleop_drives_cmd_vel(rig):
    h, ctrl, pub, got = rig
    teleop = h.node('teleop').create_publisher(Twist, 'cmd_vel', 10)
    stream(h, pub, H_FAR, 0.5)
    t_stop = time.monotonic()
    joystick = Twist()
    joystick.linear.x = 0.123
    end = t_stop + 2.5
    while time.monotonic() < end:  # the tracker stopped; the operator drives at 20 Hz
        teleop.publish(joystick)
        h.spin_for(0.05)
    # timeout 0.5 s + one period, then 0.3 s of zeros: after ~0.85 s the controller is silent
    # (0.45 s of margin for a loaded machine).
    late = [twist_of(m) for t, m in got['cmd'] if t > t_stop + 1.3]
    assert len(late) >= 15
    assert all(np.all(c == [0.123, 0.0, 0.0]) for c in late), 'the controller still published'
    early = [twist_of(m) for t, m in got['cmd'] if t_stop + 0.4 < t < t_stop + 1.0]
    assert any(np.all(c == 0) for c in early)  # it did hold zero first
    assert ctrl.supervisor.output == 'silent'
def test_plane_normal_and_status_with_n_source_estimate():
    """With n_source estimate the node publishes the estimated normal on plane_normal (DDS)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from nav_msgs.msg import Odometry

    h = Harness()
    try:
        h.add(ControllerNode(context=h.context, parameter_overrides=[
            Parameter('n_source', value='estimate'), Parameter('use_odom', value=True),
            Parameter('n', value=[-1.0, 0.0, 0.3])]))
        peer = h.node('peer')
        normals, status = [], []
        peer.create_subscription(Vector3Stamped, 'plane_normal', normals.append, 10)
        peer.create_subscription(DiagnosticArray, 'controller/status', status.append, 10)
        pub = peer.create_publisher(Float64MultiArray, 'homography', 10)
        odom_pub = peer.create_publisher(Odometry, 'odom', 10)
        assert h.spin_until(lambda: pub.get_subscription_count() > 0
                            and odom_pub.get_subscription_count() > 0, 5.0)
        n_true, _ = SC.goal_normal()
        # A curved approach from the side: parallax in two directions.
        for s in np.linspace(0.0, 0.8, 40):
            pose = (-4.0 + 6.0 * s, -4.0 + 6.0 * s - 2.0 * math.sin(math.pi * s), 0.6)
            odom = Odometry()
            odom.pose.pose.position.x, odom.pose.pose.position.y = pose[0], pose[1]
            odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = math.sin(0.3), math.cos(0.3)
            odom_pub.publish(odom)
            h.spin_until(lambda: False, 0.01)
            pub.publish(homography_to_msg(euclidean_homography(SC.goal, pose, SC.plane)))
            h.spin_until(lambda: False, 0.02)
        assert h.spin_until(lambda: len(normals) >= 30, 3.0), len(normals)
        last = normals[-1]
        assert last.header.frame_id == 'goal_camera_optical_frame'
        v = np.array([last.vector.x, last.vector.y, last.vector.z])
        np.testing.assert_allclose(v, n_true, atol=1e-6)
        assert h.spin_until(lambda: status and any(
            kv.key == 'trustworthy' and kv.value == 'True' for kv in status[-1].status[0].values), 3.0)
        fields = {kv.key: kv.value for kv in status[-1].status[0].values}
        assert fields['n_source'] == 'estimate'
        assert float(fields['d_estimate']) == pytest.approx(math.sqrt(18.0), rel=1e-3)
        assert float(fields['n_std_deg']) < 2.0
    finally:
        h.close()


def test_diagnostics_once_a_second_and_at_once_when_the_level_changes(rig):
    h, ctrl, pub, got = rig
    diag = []
    h.nodes[-1].create_subscription(DiagnosticArray, '/diagnostics', diag.append, 50)

    def mine():
        return [a.status[0] for a in diag if a.status[0].name == '/controller_node']

    assert h.spin_until(lambda: len(mine()) >= 1, 3.0)
    level0 = mine()[-1].level  # waiting for a homography: WARN
    t_first_h = time.monotonic()
    for _ in range(10):  # valid input: the level turns OK, reported before the next second
        pub.publish(homography_to_msg(H_START))
        h.spin_for(0.03)
    assert h.spin_until(lambda: mine()[-1].level != level0, 0.5), [s.level for s in mine()]
    assert time.monotonic() - t_first_h < 1.0
    n = len(mine())
    h.spin_for(2.1)
    assert 1 <= len(mine()) - n <= 3  # about once a second, not per homography or tick
    assert mine()[-1].hardware_id == 'base_link'


@pytest.mark.slow
def test_goal_pose_estimate_matches_the_truth_at_the_start_and_half_way():
    """sim, tracker and controller in the paper's scenario (known n, d): the estimate against the truth."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    from visualization_msgs.msg import Marker

    from dhc_ros.core.homography import wrap_angle
    from dhc_ros.msgs.odometry import odometry_pose, quaternion_yaw
    from dhc_ros.nodes.sim_node import SimNode
    from dhc_ros.nodes.tracker_node import TrackerNode

    h = Harness()
    try:
        h.add(TrackerNode(context=h.context))
        h.add(ControllerNode(context=h.context))
        peer = h.node('viewer')
        estimates, odom, goal, markers = [], [], [], []
        peer.create_subscription(PoseStamped, 'goal_pose_estimate',
                                 lambda m: estimates.append((time.monotonic(), m)), 50)
        peer.create_subscription(Marker, 'plane_marker', markers.append, 50)
        peer.create_subscription(Odometry, 'odom',
                                 lambda m: odom.append((time.monotonic(), odometry_pose(m))), 50)
        peer.create_subscription(PoseStamped, 'goal_pose', goal.append, LATCHED)
        h.add(SimNode(context=h.context))
        assert h.spin_until(lambda: goal and estimates, 20.0)
        g = goal[0].pose
        gpose = (g.position.x, g.position.y, quaternion_yaw(g.orientation))

        def error_at(t_est, msg):
            # The truth at the estimate's arrival (the image is a frame older: < 2 cm at 0.5 m/s).
            _, pose = min(odom, key=lambda o: abs(o[0] - t_est))
            dx, dy = gpose[0] - pose[0], gpose[1] - pose[1]
            c, s = np.cos(pose[2]), np.sin(pose[2])
            want = np.array([c * dx + s * dy, -s * dx + c * dy])
            got = np.array([msg.pose.position.x, msg.pose.position.y])
            yaw_err = wrap_angle(quaternion_yaw(msg.pose.orientation) - (gpose[2] - pose[2]))
            return float(np.linalg.norm(got - want)), abs(float(yaw_err)), float(np.linalg.norm(want))

        start = error_at(*estimates[0])
        assert start[0] < 0.05 and start[1] < np.radians(1.0), start
        assert h.spin_until(lambda: error_at(*estimates[-1])[2] < 0.5 * start[2], 40.0)
        half = error_at(*estimates[-1])
        assert half[0] < 0.05 and half[1] < np.radians(1.0), half
        assert markers and markers[-1].header.frame_id == 'base_link'
    finally:
        h.close()


@pytest.mark.parametrize('rig, shown', [([], True), ([Parameter('d', value=1.0)], False)], indirect=['rig'])
def test_the_goal_estimate_is_shown_only_when_d_is_a_distance(rig, shown):
    from geometry_msgs.msg import PoseStamped

    h, ctrl, pub, got = rig
    estimates = []
    h.nodes[-1].create_subscription(PoseStamped, 'goal_pose_estimate', estimates.append, 10)
    assert h.spin_until(lambda: ctrl.count_subscribers('goal_pose_estimate') > 0, 5.0)
    for _ in range(5):
        pub.publish(homography_to_msg(H_START))
        h.spin_for(0.05)
    h.spin_for(0.2)
    assert bool(estimates) is shown  # d = 1.0: "up to scale", the goal's distance is unknown
    if shown:
        p = estimates[-1].pose.position
        # H_START: the base at (0, 1, 0.2) for the goal (2, 2, 0): the goal ahead and to the left.
        assert p.x > 1.0 and p.y > 0.0 and estimates[-1].header.frame_id == 'base_link'
