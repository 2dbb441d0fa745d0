"""sim_node: kinematic holonomic vehicle with a rendered camera looking at a textured wall.

Subscribes `cmd_vel` (geometry_msgs/Twist, or TwistStamped with use_stamped_cmd_vel; body
frame: linear.x forward, linear.y left, angular.z yaw rate). Publishes `camera/image_raw`
(sensor_msgs/Image, sensor-data QoS), `camera/camera_info` (same stamp and QoS),
`camera/goal_image` (the view from the goal pose, transient-local), ground truth `odom`
(nav_msgs/Odometry, odom -> base_link) and `goal_pose` (geometry_msgs/PoseStamped,
transient-local). Service `reset` (std_srvs/Trigger): back to the `start_pose` parameter, at
rest, and the goal image is published again.

The physics and the camera live in dhc_ros.core.simulator; this node only feeds it the ROS clock and
messages. The odom frame is the world frame of the scenario (x_W, y_W on the ground).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image
from std_srvs.srv import Trigger

from dhc_ros.conversions import image_to_msg
from dhc_ros.core.render import DEFAULT_TEXTURE, load_texture
from dhc_ros.core.scenario import CAMERAS, CameraModel, Scenario, paper_scenario
from dhc_ros.core.simulator import SimConfig, Simulator
from dhc_ros.core.vehicle import Limits
from dhc_ros.fastdds import large_sample_warning
from dhc_ros.nodes.params import declare, proposed_values, run_node, values
from dhc_ros.qos import LATCHED

ENCODINGS = ('mono8', 'bgr8')
CAMERA_CHOICES = tuple(CAMERAS) + ('custom',)


def _floats(value, n: int, name: str) -> tuple[float, ...]:
    v = tuple(float(x) for x in value)
    if len(v) != n or not all(math.isfinite(x) for x in v):
        raise ValueError(f'{name} must be {n} finite numbers, got {list(value)}')
    return v


@dataclass(frozen=True)
class SimSettings:
    """Everything the node reads from its parameters, validated as a whole."""

    scenario: Scenario
    sim: SimConfig
    start: tuple[float, float, float]
    camera_rate: float
    odom_rate: float
    encoding: str
    texture: str
    background: int
    odom_frame: str
    base_frame: str
    camera_frame: str

    @classmethod
    def from_parameters(cls, p: dict) -> SimSettings:
        """Build from a name -> value mapping; ValueError names the offending parameter."""
        for name in ('physics_rate', 'camera_rate', 'odom_rate', 'cmd_timeout', 'vx_max', 'vy_max', 'wz_max'):
            if not (math.isfinite(p[name]) and p[name] > 0):
                raise ValueError(f'{name} must be finite and > 0, got {p[name]}')
        if p['encoding'] not in ENCODINGS:
            raise ValueError(f'encoding must be one of {ENCODINGS}, got {p["encoding"]!r}')
        if p['camera'] not in CAMERA_CHOICES:
            raise ValueError(f'camera must be one of {CAMERA_CHOICES}, got {p["camera"]!r}')
        if p['camera'] == 'custom':
            fx, fy, cx, cy = _floats(p['intrinsics'], 4, 'intrinsics')
            size = tuple(int(v) for v in p['image_size'])
            if len(size) != 2 or min(size) < 2:
                raise ValueError(f'image_size must be [width, height] >= 2, got {list(p["image_size"])}')
            camera = CameraModel(fx, fy, cx, cy, size[0], size[1], 'custom')
            camera.K  # noqa: B018 (validates fx, fy > 0)
        else:
            camera = CAMERAS[p['camera']]
        for name in ('odom_frame', 'base_frame', 'camera_frame'):
            if not p[name]:
                raise ValueError(f'{name} must not be empty')
        if not p['texture']:
            raise ValueError('texture must be a photo name or an image file path')
        scenario = Scenario(
            goal=_floats(p['goal_pose'], 3, 'goal_pose'),
            start=_floats(p['start_pose'], 3, 'start_pose'),
            plane_coefficients=_floats(p['plane'], 3, 'plane'),
            wall_center=_floats(p['wall_center'], 3, 'wall_center'),
            wall_size=_floats(p['wall_size'], 2, 'wall_size'),
            camera=camera)
        scenario.plane  # noqa: B018 (validates the coefficients)
        sim = SimConfig(physics_rate=p['physics_rate'], cmd_timeout=p['cmd_timeout'],
                        limits=Limits(p['vx_max'], p['vy_max'], p['wz_max']),
                        noise_std=p['noise_std'], drop_probability=p['drop_probability'],
                        occlude_target=p['occlude_target'], seed=p['seed'])
        return cls(scenario, sim, scenario.start, p['camera_rate'], p['odom_rate'], p['encoding'],
                   p['texture'], p['background'], p['odom_frame'], p['base_frame'], p['camera_frame'])


def _stamp(ns: int) -> TimeMsg:
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return TimeMsg(sec=sec, nanosec=nanosec)


def _yaw_quaternion(msg_orientation, psi: float) -> None:
    msg_orientation.x = msg_orientation.y = 0.0
    msg_orientation.z, msg_orientation.w = math.sin(psi / 2), math.cos(psi / 2)


class SimNode(Node):
    """The kinematic simulator with a camera, as a ROS 2 node."""

    NODE_NAME = 'sim_node'

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        self._declare_parameters()
        self._settings = SimSettings.from_parameters(values(self, self._param_names))
        s = self._settings
        self._stamped = self.get_parameter('use_stamped_cmd_vel').value
        self.sim = Simulator(s.scenario, load_texture(s.texture), s.sim, background=s.background)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        # Simulator time is seconds since this epoch, so that float seconds keep ns precision.
        self._epoch_ns = self.get_clock().now().nanoseconds
        self.sim.reset(s.start, now=0.0)
        self._camera_info = self._make_camera_info()

        self._image_pub = self.create_publisher(Image, 'camera/image_raw', qos_profile_sensor_data)
        self._info_pub = self.create_publisher(CameraInfo, 'camera/camera_info', qos_profile_sensor_data)
        self._goal_image_pub = self.create_publisher(Image, 'camera/goal_image', LATCHED)
        self._goal_pose_pub = self.create_publisher(PoseStamped, 'goal_pose', LATCHED)
        self._odom_pub = self.create_publisher(Odometry, 'odom', 10)
        self.create_subscription(TwistStamped if self._stamped else Twist, 'cmd_vel', self._on_cmd_vel, 10)
        self.create_service(Trigger, 'reset', self._on_reset)
        self._odom = Odometry()
        self._odom.header.frame_id, self._odom.child_frame_id = s.odom_frame, s.base_frame
        # Every timer wake-up costs ~0.7 ms of rclpy executor time here, so at equal rates
        # (the default) odometry rides on the camera tick instead of a timer of its own.
        self._odom_on_camera = s.odom_rate == s.camera_rate
        if not self._odom_on_camera:
            self._odom_timer = self.create_timer(1.0 / s.odom_rate, self._on_odom_timer)
        self._camera_timer = self.create_timer(1.0 / s.camera_rate, self._on_camera_timer)
        self._publish_goal()
        self._warn_frame_size()
        cam = s.scenario.camera
        self.get_logger().info(
            f'ready: camera {cam.name} {cam.width}x{cam.height} fx={cam.fx} fy={cam.fy} cx={cam.cx} '
            f'cy={cam.cy} at {s.camera_rate} Hz ({s.encoding}), physics {s.sim.physics_rate} Hz, '
            f'odom {s.odom_rate} Hz, '
            f'texture {s.texture!r}, start {s.start}, goal {s.scenario.goal}, '
            f'cmd_vel={"TwistStamped" if self._stamped else "Twist"}')

    # -- parameters ---------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        sc, cfg = paper_scenario(), SimConfig()
        cam = CAMERAS['tum_freiburg1']
        # name, default, description, low, high, read_only
        specs = [
            ('physics_rate', cfg.physics_rate, 'physics steps per second (Hz): fixed integration step',
             1.0, 10000.0, True),
            ('camera_rate', 30.0, 'camera frames per second (Hz)', 0.1, 1000.0, True),
            ('odom_rate', 30.0, 'odom messages per second (Hz); physics runs at physics_rate regardless',
             0.1, 1000.0, True),
            ('cmd_timeout', cfg.cmd_timeout, 'a command older than this stops the vehicle (s)',
             1e-3, 3600.0, False),
            ('vx_max', cfg.limits.vx_max, 'saturation of forward speed (m/s)', 0.0, 100.0, False),
            ('vy_max', cfg.limits.vy_max, 'saturation of lateral speed (m/s)', 0.0, 100.0, False),
            ('wz_max', cfg.limits.wz_max, 'saturation of yaw rate (rad/s)', 0.0, 100.0, False),
            ('start_pose', list(sc.start), 'start pose (x, y, psi) in odom; used at start and on reset',
             None, None, False),
            ('goal_pose', list(sc.goal), 'goal pose (x, y, psi) in odom: where the goal image is taken',
             None, None, True),
            ('plane', list(sc.plane_coefficients), 'target wall a x + b y + c = 0 (vertical), [a, b, c]',
             None, None, True),
            ('wall_center', list(sc.wall_center), 'centre of the textured rectangle on the wall (m)',
             None, None, True),
            ('wall_size', list(sc.wall_size), 'width and height of the textured rectangle (m)',
             None, None, True),
            ('texture', DEFAULT_TEXTURE, 'a scikit-image photo name or an image file path', None, None, True),
            ('background', 0, 'grey level of everything that is not the wall', 0, 255, True),
            ('camera', cam.name, 'camera calibration: a published camera or custom', None, None, True),
            ('intrinsics', [cam.fx, cam.fy, cam.cx, cam.cy], 'fx, fy, cx, cy (px) when camera is custom',
             None, None, True),
            ('image_size', [cam.width, cam.height], 'width, height (px) when camera is custom',
             None, None, True),
            ('encoding', 'mono8', 'encoding of camera/image_raw and camera/goal_image', None, None, False),
            ('noise_std', 0.0, 'Gaussian pixel noise, standard deviation in grey levels (0: off)',
             0.0, 255.0, False),
            ('drop_probability', 0.0, 'probability that a camera frame is not published', 0.0, 1.0, False),
            ('occlude_target', False, 'render the background only (the target is hidden)', None, None, False),
            ('seed', 0, 'seed of the noise and frame-drop generator', 0, 2**31 - 1, True),
            ('odom_frame', 'odom', 'frame of odom and goal_pose (the world frame)', None, None, True),
            ('base_frame', 'base_link', 'child frame of odom (the vehicle)', None, None, True),
            ('camera_frame', 'camera_optical_frame', 'frame_id of the images (optical: x right, y down, '
             'z forward)', None, None, True),
        ]
        self._param_names = [s[0] for s in specs]
        choices = {'encoding': ENCODINGS, 'camera': CAMERA_CHOICES}
        for name, default, text, low, high, ro in specs:
            declare(self, name, default, text, low=low, high=high, read_only=ro, choices=choices.get(name))
        declare(self, 'use_stamped_cmd_vel', False, 'subscribe TwistStamped instead of Twist', read_only=True)

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Validate the whole configuration with the new values before accepting them."""
        candidate = proposed_values(self, self._param_names, params)
        try:
            SimSettings.from_parameters(candidate)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, params) -> None:
        old = self._settings
        self._settings = SimSettings.from_parameters(values(self, self._param_names))
        self.sim.configure(self._settings.sim)
        if self._settings.encoding != old.encoding:
            self._publish_goal()
            self._warn_frame_size()
        self.get_logger().info('parameters updated: ' + ', '.join(f'{p.name}={p.value}' for p in params))

    def _warn_frame_size(self) -> None:
        cam, enc = self._settings.scenario.camera, self._settings.encoding
        size = cam.width * cam.height * (3 if enc == 'bgr8' else 1)
        # Measured: a subscriber then gets 21-22 of 30 bgr8 frames per second (docs/simulator.md).
        if (why := large_sample_warning(f'{enc} frames', size)) is not None:
            self.get_logger().warn(why + '; or use mono8')

    # -- time ---------------------------------------------------------------------------
    def _now(self) -> tuple[int, float]:
        ns = self.get_clock().now().nanoseconds
        return ns, (ns - self._epoch_ns) * 1e-9

    def _ns(self, t: float) -> int:
        return self._epoch_ns + int(round(t * 1e9))

    # -- callbacks ----------------------------------------------------------------------
    def _on_cmd_vel(self, msg) -> None:
        t = msg.twist if self._stamped else msg
        _, now = self._now()
        if not self.sim.command((t.linear.x, t.linear.y, t.angular.z), now):
            self.get_logger().warn(
                f'ignored a non-finite cmd_vel ({self.sim.rejected_commands} so far)',
                throttle_duration_sec=2.0)

    def _on_odom_timer(self) -> None:
        _, now = self._now()
        self.sim.advance(now)
        self._publish_odom()

    def _on_camera_timer(self) -> None:
        ns, now = self._now()
        frame = self.sim.capture(now, mono=self._settings.encoding == 'mono8')
        if self._odom_on_camera:
            self._publish_odom()
        if frame is None:
            return
        stamp = _stamp(ns)
        self._image_pub.publish(image_to_msg(frame.image, self._settings.encoding, stamp,
                                             self._settings.camera_frame))
        self._camera_info.header.stamp = stamp
        self._info_pub.publish(self._camera_info)

    def _on_reset(self, request, response):
        _, now = self._now()
        start = self._settings.start
        self.sim.reset(start, now=now)
        self._publish_odom()
        self._publish_goal()
        response.success = True
        response.message = f'vehicle at start pose {start}, goal image republished'
        self.get_logger().info(response.message)
        return response

    # -- messages -----------------------------------------------------------------------
    def _make_camera_info(self) -> CameraInfo:
        cam = self._settings.scenario.camera
        k = cam.K
        info = CameraInfo()
        info.header.frame_id = self._settings.camera_frame
        info.width, info.height = int(cam.width), int(cam.height)
        info.distortion_model = 'plumb_bob'
        info.d = [0.0] * 5
        info.k = k.reshape(-1).tolist()
        info.r = np.eye(3).reshape(-1).tolist()
        info.p = np.hstack([k, np.zeros((3, 1))]).reshape(-1).tolist()
        return info

    def _publish_goal(self) -> None:
        s = self._settings
        ns, _ = self._now()
        img = self.sim.goal_image(mono=s.encoding == 'mono8')
        self._goal_image_pub.publish(image_to_msg(img, s.encoding, _stamp(ns), s.camera_frame))
        goal = PoseStamped()
        goal.header.stamp = _stamp(ns)
        goal.header.frame_id = s.odom_frame
        gx, gy, gpsi = s.scenario.goal
        goal.pose.position.x, goal.pose.position.y = float(gx), float(gy)
        _yaw_quaternion(goal.pose.orientation, float(gpsi))
        self._goal_pose_pub.publish(goal)

    def _publish_odom(self) -> None:
        x, y, psi = self.sim.pose
        vx, vy, wz = self.sim.twist
        odom = self._odom  # reused: only the moving parts change
        # Stamped with the physics time of the pose, not the (later) time of publishing.
        odom.header.stamp = _stamp(self._ns(self.sim.time))
        odom.pose.pose.position.x, odom.pose.pose.position.y = float(x), float(y)
        _yaw_quaternion(odom.pose.pose.orientation, float(psi))
        odom.twist.twist.linear.x, odom.twist.twist.linear.y = float(vx), float(vy)
        odom.twist.twist.angular.z = float(wz)
        self._odom_pub.publish(odom)


def main(args=None) -> int:
    """Run sim_node (``ros2 run dhc_ros sim_node``)."""
    import cv2

    # One render thread for this process: a second one shortens a frame from ~1.3 to ~0.9 ms
    # but nearly doubles its CPU time (measured), and at 30 Hz the CPU share is what counts.
    # Set here, not in SimNode, so nodes sharing a process with it keep OpenCV's default.
    cv2.setNumThreads(1)
    return run_node(SimNode, args)


if __name__ == '__main__':
    sys.exit(main())
