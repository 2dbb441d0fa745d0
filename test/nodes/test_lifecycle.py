"""controller_node and tracker_node as managed nodes, driven over DDS with lifecycle_msgs services.

The nodes spin in the harness's executor (the test's thread); the peer that calls ChangeState /
GetState, feeds them and listens spins in its own executor on a second thread of the same rclpy
context, so it keeps receiving while a node's transition callback (the deactivation's ramp)
holds the nodes' executor.
"""

import functools
import threading
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from rclpy_harness import Harness
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Bool, Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from dhc_ros.core.homography import euclidean_homography
from dhc_ros.core.ramp import min_transition_time
from dhc_ros.core.render import PlaneRenderer, load_texture
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.msgs.homography_msg import homography_to_msg
from dhc_ros.msgs.images import image_to_msg
from dhc_ros.nodes.controller_node import ControllerNode
from dhc_ros.nodes.qos import LATCHED
from dhc_ros.nodes.tracker_node import TrackerNode

SC = paper_scenario()
H_FAR = euclidean_homography(SC.goal, (4.0, 0.0, 0.8), SC.plane)  # the law saturates every axis
NEAR = np.array(SC.goal) + [-0.4, -0.3, 0.05]  # a view the tracker tracks from the goal image
TEST_INTRINSICS = Parameter('intrinsics', value=[SC.camera.fx, SC.camera.fy, SC.camera.cx, SC.camera.cy])
MANUAL = Parameter('autostart', value=False)
ACCEL, DECEL = [1.0, 1.0, 2.0], [2.0, 2.0, 4.0]
RATE = 20.0
PERIOD = 1.0 / RATE


@functools.cache
def frame(near: bool) -> np.ndarray:
    """BGR view of the paper's wall from NEAR, or from the goal."""
    return PlaneRenderer(SC, load_texture('motorcycle_left')).render(NEAR if near else SC.goal)


def image(near: bool) -> Image:
    return image_to_msg(frame(near), 'bgr8')


def camera_info() -> CameraInfo:
    info = CameraInfo(width=640, height=480, distortion_model='plumb_bob')
    info.k = SC.camera.K.reshape(-1).tolist()
    return info


def twist_of(m):
    t = m.twist if isinstance(m, TwistStamped) else m
    return np.array([t.linear.x, t.linear.y, t.angular.z])


class Peer:
    """A node on its own executor thread: lifecycle clients, publishers, subscriptions."""

    def __init__(self, context, name='lifecycle_peer'):
        self.node = rclpy.create_node(name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = None

    def start(self):
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.01)

    def close(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        self.executor.shutdown()
        self.node.destroy_node()


class Lifecycle:
    """ChangeState and GetState of one node, called from the peer."""

    def __init__(self, h: Harness, peer: Peer, node_name: str):
        self.h = h
        self.change = peer.node.create_client(ChangeState, f'/{node_name}/change_state')
        self.get = peer.node.create_client(GetState, f'/{node_name}/get_state')

    def ready(self) -> bool:
        return self.h.spin_until(lambda: self.change.service_is_ready() and self.get.service_is_ready(), 5.0)

    def _call(self, client, request, timeout):
        fut = client.call_async(request)
        assert self.h.spin_until(fut.done, timeout), 'no answer'
        return fut.result()

    def state(self) -> str:
        return self._call(self.get, GetState.Request(), 5.0).current_state.label

    def set(self, label: str, timeout: float = 5.0) -> bool:
        """`ros2 lifecycle set <node> <label>`: the transition's success."""
        request = ChangeState.Request(transition=Transition(label=label))
        return self._call(self.change, request, timeout).success


def call(h, client, request, timeout=5.0):
    assert h.spin_until(client.service_is_ready, 5.0), f'{client.srv_name} not served'
    fut = client.call_async(request)
    assert h.spin_until(fut.done, timeout)
    return fut.result()


def stream(h, pub, msg, seconds, period=0.033):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pub.publish(msg)
        h.spin_for(period)


# -- controller_node -------------------------------------------------------------------------------

class ControllerRig:
    def __init__(self, overrides=()):
        self.h = Harness()
        self.ctrl = self.h.add(ControllerNode(context=self.h.context, parameter_overrides=list(overrides)))
        self.peer = Peer(self.h.context)
        n = self.peer.node
        self.stamped = self.ctrl.get_parameter('use_stamped_cmd_vel').value
        self.cmds, self.status = [], []  # cmd_vel as (receipt time, message)
        # Deep queue: nothing is lost while the test thread is busy.
        n.create_subscription(TwistStamped if self.stamped else Twist, 'cmd_vel',
                              lambda m: self.cmds.append((time.monotonic(), m)), 200)
        n.create_subscription(DiagnosticArray, 'controller/status', lambda m: self.status.append(
            {kv.key: kv.value for kv in m.status[0].values}), 50)
        self.h_pub = n.create_publisher(Float64MultiArray, 'homography', 10)
        self.estop = n.create_publisher(Bool, 'estop', LATCHED)
        self.enable = n.create_client(SetBool, 'enable')
        self.lc = Lifecycle(self.h, self.peer, 'controller_node')
        self.peer.start()
        assert self.lc.ready()

    def stream(self, seconds):
        stream(self.h, self.h_pub, homography_to_msg(H_FAR), seconds)

    def set_enabled(self, on: bool):
        return call(self.h, self.enable, SetBool.Request(data=on))

    def wait_for_graph(self):
        """The peer's publishers and subscriptions matched with what configure created."""
        assert self.h.spin_until(lambda: self.h_pub.get_subscription_count() > 0
                                 and self.ctrl.count_subscribers('cmd_vel') > 0, 5.0)

    def close(self):
        self.peer.close()
        self.h.close()


@pytest.fixture
def crig(request):
    r = ControllerRig(getattr(request, 'param', []))
    yield r
    r.close()


def test_autostart_default_is_active_and_serves_as_before(crig):
    assert crig.lc.state() == 'active'
    crig.wait_for_graph()
    crig.stream(0.3)
    assert crig.cmds and np.linalg.norm(twist_of(crig.cmds[-1][1])) > 0


@pytest.mark.parametrize('crig', [[MANUAL]], indirect=True)
def test_unconfigured_inactive_active_cleanup_through_the_lifecycle_services(crig):
    h, ctrl, peer = crig.h, crig.ctrl, crig.peer.node
    assert crig.lc.state() == 'unconfigured'
    h.spin_for(0.3)
    # Nothing but the node's lifecycle and parameter services exists yet.
    assert peer.count_publishers('/cmd_vel') == 0 and peer.count_subscribers('/homography') == 0
    assert not crig.enable.service_is_ready() and ctrl.supervisor is None
    assert crig.lc.set('configure')
    assert crig.lc.state() == 'inactive'
    crig.wait_for_graph()
    crig.stream(0.5)  # valid input, and the watchdog's rate: an inactive node publishes nothing
    assert crig.cmds == []
    res = crig.set_enabled(True)
    assert not res.success and 'inactive (lifecycle)' in res.message and 'activate' in res.message
    assert h.spin_until(lambda: crig.status and crig.status[-1]['state'] == 'inactive', 2.5)
    assert crig.lc.set('activate')
    assert crig.lc.state() == 'active'
    crig.stream(0.3)
    assert crig.cmds and np.linalg.norm(twist_of(crig.cmds[-1][1])) > 0
    assert crig.lc.set('deactivate') and crig.lc.set('cleanup')
    assert crig.lc.state() == 'unconfigured'
    assert h.spin_until(lambda: peer.count_publishers('/cmd_vel') == 0
                        and peer.count_subscribers('/homography') == 0
                        and not crig.enable.service_is_ready(), 5.0)
    assert ctrl.supervisor is None
    # And up again: the parameters are read again at configure.
    assert ctrl.set_parameters([Parameter('c1', value=-0.25)])[0].successful
    assert crig.lc.set('configure') and crig.lc.set('activate')
    assert ctrl.supervisor.settings.law.c1 == -0.25
    crig.wait_for_graph()
    n0 = len(crig.cmds)
    crig.stream(0.3)
    assert len(crig.cmds) > n0 and np.linalg.norm(twist_of(crig.cmds[-1][1])) > 0
    assert crig.lc.set('shutdown')
    assert crig.lc.state() == 'finalized'


@pytest.mark.parametrize('crig', [[MANUAL, Parameter('n', value=[0.0, 0.0, 0.0])]], indirect=True)
def test_configure_refuses_bad_parameters_and_stays_unconfigured(crig):
    assert not crig.lc.set('configure')
    assert crig.lc.state() == 'unconfigured'
    assert 'zero vector' in str(crig.ctrl.configure_error)
    assert crig.ctrl.set_parameters([Parameter('n', value=[-0.6, 0.0, 0.8])])[0].successful
    assert crig.lc.set('configure') and crig.lc.state() == 'inactive'


def test_autostart_with_bad_parameters_refuses_to_start():
    h = Harness()
    try:
        with pytest.raises(ValueError, match='zero vector'):
            ControllerNode(context=h.context, parameter_overrides=[Parameter('n', value=[0.0, 0.0, 0.0])])
    finally:
        h.close()


def stamp_ns(m):
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


LIMITED = [Parameter('max_accel', value=ACCEL), Parameter('max_decel', value=DECEL),
           Parameter('use_stamped_cmd_vel', value=True), Parameter('rate', value=RATE)]


@pytest.mark.parametrize('crig, hold', [(LIMITED + [Parameter('zero_hold', value=0.3)], 0.3),
                                        (LIMITED + [Parameter('zero_hold', value=-1.0)], 1.0)],
                         indirect=['crig'])
def test_deactivate_while_moving_ramps_within_max_decel_holds_zero_then_silence(crig, hold):
    h = crig.h
    crig.wait_for_graph()
    crig.stream(1.2)  # 0.5 on each axis at 1 m/s^2 (2 rad/s^2): saturated after 0.5 s
    assert np.all(np.abs(twist_of(crig.cmds[-1][1])) == 0.5)
    n0 = len(crig.cmds)
    t0 = time.monotonic()
    assert crig.lc.set('deactivate', timeout=10.0)
    took = time.monotonic() - t0
    h.spin_for(0.6)  # silence: nothing more comes, homographies or not
    crig.stream(0.3)
    assert crig.lc.state() == 'inactive'
    got = crig.cmds[n0 - 1:]  # from the last command before deactivate
    v = np.array([twist_of(m) for _, m in got])
    stamps = [stamp_ns(m) for _, m in got]
    arrived = [t for t, _ in got]
    # The ramp: every step within max_decel for its stamps, at most one period's worth.
    for i in range(1, len(v)):
        dt = (stamps[i] - stamps[i - 1]) * 1e-9
        assert 0 < dt <= PERIOD * (1 + 1e-9) + 1e-12
        for axis in range(3):
            need = min_transition_time(v[i - 1, axis], v[i, axis], ACCEL[axis], DECEL[axis])
            assert need <= dt * (1 + 1e-9) + 1e-12, (i, axis, v[i - 1], v[i])
            assert abs(v[i, axis]) <= abs(v[i - 1, axis]) + 1e-12  # only slowing down
    speeds = np.abs(v[1:, 0])
    assert len([x for x in speeds if 0 < x < 0.5]) >= 4  # a ramp, not a jump: 0.4 .. 0.1
    first_zero = next(i for i, row in enumerate(v) if np.all(row == 0))
    zeros = v[first_zero:]
    assert np.all(zeros == 0)
    # Zero for min(zero_hold, 1 s) (1 s with zero_hold < 0), at rate, then nothing.
    assert round(hold * RATE) <= len(zeros) <= round(hold * RATE) + 2
    # Published in real time, not in a burst, and all before the transition returned.
    assert arrived[-1] - arrived[1] >= 0.8 * (len(v) - 2) * PERIOD
    assert all(t <= t0 + took + 0.2 for t in arrived)
    bound = 0.5 / DECEL[0] + hold + 2 * PERIOD
    assert 0.8 * (bound - 2 * PERIOD) <= took <= bound + 0.3, took
    assert crig.ctrl.supervisor.output == 'silent'


SLOW_DECEL = [Parameter('max_accel', value=ACCEL), Parameter('max_decel', value=[0.5, 0.5, 1.0]),
              Parameter('zero_hold', value=0.2), Parameter('rate', value=RATE)]


@pytest.mark.parametrize('crig', [SLOW_DECEL], indirect=True)
def test_an_estop_during_the_deactivation_stops_at_once_and_stays_latched(crig):
    h = crig.h
    crig.wait_for_graph()
    assert h.spin_until(lambda: crig.estop.get_subscription_count() > 0, 5.0)
    crig.stream(1.5)
    assert abs(twist_of(crig.cmds[-1][1])[0]) == 0.5  # a 1 s ramp down at 0.5 m/s^2
    n0 = len(crig.cmds)
    fired = []

    def press():  # from another thread: this one waits for the transition
        fired.append(time.monotonic())
        crig.estop.publish(Bool(data=True))

    threading.Timer(0.3, press).start()
    t0 = time.monotonic()
    assert crig.lc.set('deactivate', timeout=10.0)
    took = time.monotonic() - t0
    after = [(t, twist_of(m)) for t, m in crig.cmds[n0:]]
    assert fired and after
    first_zero = next(i for i, (_, v) in enumerate(after) if np.all(v == 0))
    assert all(np.all(v == 0) for _, v in after[first_zero:])
    # It was ramping (0.025 m/s a period), and went from well above zero to zero at once.
    assert 0.2 < abs(after[first_zero - 1][1][0]) < 0.5
    assert after[first_zero][0] - fired[0] < 0.15  # zero within the e-stop's latency
    assert took < 0.3 + 0.2 + 0.4  # not the whole 1 s ramp: zero at the e-stop, 0.2 s of zeros
    assert crig.ctrl.supervisor.estop
    # Latched across the transitions: activate does not servo, enable is refused until it clears.
    assert crig.lc.set('activate')
    res = crig.set_enabled(True)
    assert not res.success and 'e-stop is active' in res.message
    crig.estop.publish(Bool(data=False))
    assert h.spin_until(lambda: not crig.ctrl.supervisor.estop, 2.0)
    n1 = len(crig.cmds)
    crig.stream(0.4)
    assert all(np.all(twist_of(m) == 0) for _, m in crig.cmds[n1:])  # clearing alone does not restart
    assert crig.ctrl.supervisor.state == 'disabled'
    assert crig.set_enabled(True).success
    crig.stream(0.4)
    assert np.linalg.norm(twist_of(crig.cmds[-1][1])) > 0


def test_estop_latched_across_deactivate_activate_and_cleanup_configure(crig):
    h = crig.h
    crig.wait_for_graph()
    assert h.spin_until(lambda: crig.estop.get_subscription_count() > 0, 5.0)
    crig.stream(0.3)
    crig.estop.publish(Bool(data=True))
    assert h.spin_until(lambda: crig.ctrl.supervisor.estop, 2.0)
    assert crig.lc.set('deactivate') and crig.lc.set('activate')
    assert crig.ctrl.supervisor.state == 'estop'
    assert crig.lc.set('deactivate') and crig.lc.set('cleanup') and crig.lc.set('configure')
    assert crig.lc.set('activate')
    assert crig.ctrl.supervisor.estop and crig.ctrl.supervisor.state == 'estop'
    res = crig.set_enabled(True)
    assert not res.success and 'e-stop is active' in res.message


# -- tracker_node ----------------------------------------------------------------------------------

class TrackerRig:
    def __init__(self, overrides=()):
        self.h = Harness()
        self.node = self.h.add(TrackerNode(context=self.h.context,
                                           parameter_overrides=[TEST_INTRINSICS, *overrides]))
        self.peer = Peer(self.h.context, 'tracker_peer')
        n = self.peer.node
        self.homographies, self.status = [], []
        n.create_subscription(Float64MultiArray, 'homography', self.homographies.append, 50)
        n.create_subscription(DiagnosticArray, 'tracker/status', self.status.append, 50)
        self.image_pub = n.create_publisher(Image, 'camera/image_raw', qos_profile_sensor_data)
        self.info_pub = n.create_publisher(CameraInfo, 'camera/camera_info', qos_profile_sensor_data)
        self.goal_pub = n.create_publisher(Image, 'camera/goal_image', LATCHED)
        self.capture = n.create_client(Trigger, 'capture_goal')
        self.lc = Lifecycle(self.h, self.peer, 'tracker_node')
        self.peer.start()
        assert self.lc.ready()

    def feed(self, seconds):
        """Camera frames from NEAR with their camera_info at ~10 Hz."""
        msg = image(True)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.info_pub.publish(camera_info())
            self.image_pub.publish(msg)
            self.h.spin_for(0.1)

    def capture_goal(self):
        return call(self.h, self.capture, Trigger.Request(), timeout=5.0)

    def close(self):
        self.peer.close()
        self.h.close()


@pytest.fixture
def trig(request):
    r = TrackerRig(getattr(request, 'param', []))
    yield r
    r.close()


@pytest.mark.parametrize('trig', [[MANUAL]], indirect=True)
def test_tracker_inactive_publishes_no_homography_and_refuses_capture(trig):
    h, peer = trig.h, trig.peer.node
    assert trig.lc.state() == 'unconfigured'
    h.spin_for(0.3)
    assert peer.count_publishers('/homography') == 0 and peer.count_subscribers('/camera/image_raw') == 0
    assert not trig.capture.service_is_ready() and trig.node.pipeline is None
    assert trig.lc.set('configure') and trig.lc.state() == 'inactive'
    assert h.spin_until(lambda: trig.image_pub.get_subscription_count() > 0
                        and trig.goal_pub.get_subscription_count() > 0, 5.0)
    trig.goal_pub.publish(image(False))  # the goal is taken while inactive
    assert h.spin_until(lambda: trig.node.pipeline.tracker.has_goal, 5.0)
    trig.feed(1.0)
    assert trig.homographies == [] and trig.node.pipeline.frames == 0  # no image processed
    res = trig.capture_goal()
    assert not res.success and 'inactive (lifecycle)' in res.message
    assert h.spin_until(lambda: trig.status and 'inactive' in trig.status[-1].status[0].message, 2.5)
    assert trig.lc.set('activate') and trig.lc.state() == 'active'
    trig.feed(1.0)
    assert h.spin_until(lambda: trig.homographies, 3.0)
    # Active, capture_goal takes the next image (sent from another thread while this one waits).
    threading.Timer(0.2, lambda: trig.image_pub.publish(image(True))).start()
    res = trig.capture_goal()
    assert res.success, res.message
    # Without an image the capture fails after capture_timeout, saying so. (It is synchronous:
    # a transition requested meanwhile is served after it.)
    res = trig.capture_goal()
    assert not res.success and 'no camera image arrived within' in res.message
    assert trig.lc.set('deactivate')
    h.spin_for(0.3)
    n = len(trig.homographies)
    trig.feed(1.0)
    assert len(trig.homographies) == n  # inactive again: no homography
    res = trig.capture_goal()
    assert not res.success and 'inactive' in res.message
    assert trig.lc.set('cleanup') and trig.lc.state() == 'unconfigured'
    assert h.spin_until(lambda: peer.count_publishers('/homography') == 0
                        and peer.count_subscribers('/camera/image_raw') == 0
                        and not trig.capture.service_is_ready(), 5.0)
    assert trig.node.pipeline is None
    # Configured again: a new pipeline (the latched goal comes again), tracking again once active.
    assert trig.lc.set('configure') and trig.lc.set('activate')
    assert h.spin_until(lambda: trig.node.pipeline.tracker.has_goal, 5.0)
    n = len(trig.homographies)
    trig.feed(1.0)
    assert h.spin_until(lambda: len(trig.homographies) > n, 3.0)
    assert trig.lc.set('shutdown') and trig.lc.state() == 'finalized'


def test_tracker_autostart_default_is_active(trig):
    assert trig.lc.state() == 'active'
    assert trig.h.spin_until(lambda: trig.goal_pub.get_subscription_count() > 0, 5.0)
    trig.goal_pub.publish(image(False))
    assert trig.h.spin_until(lambda: trig.node.pipeline.tracker.has_goal, 5.0)
    trig.feed(0.8)
    assert trig.h.spin_until(lambda: trig.homographies, 3.0)
