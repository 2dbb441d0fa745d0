"""sim_node: kinematic holonomic vehicle with a rendered camera looking at a textured wall.

Subscribes `cmd_vel` (geometry_msgs/Twist, or TwistStamped with use_stamped_cmd_vel; body
frame: linear.x forward, linear.y left, angular.z yaw rate). Publishes `camera/image_raw`
(sensor_msgs/Image, sensor-data QoS), `camera/image_raw/compressed` (sensor_msgs/CompressedImage,
as image_transport's compressed publisher; encoded only while someone subscribes),
`camera/camera_info` (same stamp and QoS; the rendered distortion in distortion_model and d),
`camera/goal_image` (the view from the goal pose, transient-local), ground truth `odom`
(nav_msgs/Odometry, odom -> base_link; its twist is the base's actual velocity) and
`goal_pose` (geometry_msgs/PoseStamped, transient-local). Service `reset` (std_srvs/Trigger):
back to the `start_pose` parameter, at rest, and the goal image is published again.

The physics and the camera live in dhc_ros.core.simulator; this node only feeds it the ROS clock and
messages. The odom frame is the world frame of the scenario (x_W, y_W on the ground). With the
`world_file` parameter the camera sees a world of several textured rectangles (core/world.py)
instead of the single wall.
"""

from __future__ import annotations

import sys

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import PoseStamped, TransformStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_srvs.srv import Trigger

from dhc_ros.core.image_compression import compress
from dhc_ros.core.render import load_texture
from dhc_ros.core.simulator import Simulator
from dhc_ros.core.vehicle import BaseDynamics
from dhc_ros.msgs.images import image_to_msg
from dhc_ros.msgs.odometry import quaternion_from_matrix, set_yaw_quaternion
from dhc_ros.msgs.stamps import split_ns
from dhc_ros.nodes.fastdds_large_samples import large_sample_warning
from dhc_ros.nodes.qos import LATCHED
from dhc_ros.nodes.ros_params import NodeParameters, run_node
from dhc_ros.params.sim_params import TABLE, SimSettings, load_sim_world


def _stamp(ns: int) -> TimeMsg:
    sec, nanosec = split_ns(ns)
    return TimeMsg(sec=sec, nanosec=nanosec)


# REP-2003: a sensor publishes reliable, so that reliable subscribers (RViz's default) see it;
# a best-effort subscriber (tracker_node) still gets it best effort.
CAMERA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5, reliability=ReliabilityPolicy.RELIABLE)

try:  # a real Jazzy has tf2_msgs; the PyPI wheels do not: then no /tf
    from tf2_msgs.msg import TFMessage
except ImportError:
    TFMessage = None


class SimNode(Node):
    """The kinematic simulator with a camera, as a ROS 2 node."""

    NODE_NAME = TABLE.node

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        self._params = NodeParameters(self, TABLE, SimSettings.from_parameters,
                                      on_change=self._on_settings)
        s = self._settings = self._params.settings
        self._stamped = s.use_stamped_cmd_vel
        # world_file '' keeps the paper's single wall (PlaneRenderer); a world replaces it. A bad
        # world file stops the node here, with the file, rectangle and field in the message.
        self.world = load_sim_world(s.world_file)
        scene = None if self.world is None else self.world.textured_rects()
        self.sim = Simulator(s.scenario, load_texture(s.texture) if scene is None else None, s.sim,
                             background=s.background, mount=s.mount, lens=s.lens, scene=scene)
        # Simulator time is seconds since this epoch, so that float seconds keep ns precision.
        self._epoch_ns = self.get_clock().now().nanoseconds
        self.sim.reset(s.start, now=0.0)
        self._camera_info = self._make_camera_info()

        self._image_pub = self.create_publisher(Image, 'camera/image_raw', CAMERA_QOS)
        self._info_pub = self.create_publisher(CameraInfo, 'camera/camera_info', CAMERA_QOS)
        self._compressed_pub = self.create_publisher(
            CompressedImage, 'camera/image_raw/compressed', CAMERA_QOS) if s.publish_compressed else None
        self._goal_image_pub = self.create_publisher(Image, 'camera/goal_image', LATCHED)
        self._goal_pose_pub = self.create_publisher(PoseStamped, 'goal_pose', LATCHED)
        self._odom_pub = self.create_publisher(Odometry, 'odom', 10)
        self.create_subscription(TwistStamped if self._stamped else Twist, 'cmd_vel', self._on_cmd_vel, 10)
        self.create_service(Trigger, 'reset', self._on_reset)
        self._odom = Odometry()
        self._odom.header.frame_id, self._odom.child_frame_id = s.odom_frame, s.base_frame
        self._tf_pub = None
        if TFMessage is not None:  # odom -> base_link on /tf, base_link -> camera on /tf_static
            self._tf_pub = self.create_publisher(TFMessage, '/tf', 100)
            self._tf_static_pub = self.create_publisher(TFMessage, '/tf_static', LATCHED)
            self._tf_static_pub.publish(TFMessage(transforms=[self._camera_transform()]))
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
            f'{self._scene_text()}, start {s.start}, goal {s.scenario.goal}, '
            f'cmd_vel={"TwistStamped" if self._stamped else "Twist"}, '
            f'base {"ideal" if s.sim.base == BaseDynamics() else s.sim.base}, '
            f'camera_mount {list(s.mount.translation) + [s.mount.roll, s.mount.pitch, s.mount.yaw]}, '
            f'lens {s.lens.describe() if s.lens else "pinhole"}, '
            f'compressed {s.compressed_codec if s.publish_compressed else "off"}')

    def _scene_text(self) -> str:
        if self.world is None:
            return f'texture {self._settings.texture!r}'
        return f'world {self.world.source} ({len(self.world.surfaces())} rectangles)'

    # -- parameters ---------------------------------------------------------------------
    def _on_settings(self, old: SimSettings, new: SimSettings) -> None:
        self._settings = new
        self.sim.configure(new.sim)
        optics = (new.sim.blur_sigma, new.sim.vignetting) != (old.sim.blur_sigma, old.sim.vignetting)
        if new.encoding != old.encoding or optics:  # the goal image shows the optics too
            self._publish_goal()
            self._warn_frame_size()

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
        s = self._settings
        # The calibration first, with the frame's stamp: a tracker that waits for a camera_info
        # before it tracks (tracker_node does) can use the very first frame.
        self._camera_info.header.stamp = stamp
        self._info_pub.publish(self._camera_info)
        self._image_pub.publish(image_to_msg(frame.image, s.encoding, stamp, s.camera_frame))
        # Encoding costs ~2-4 ms a frame: only for a listener, as image_transport does.
        if self._compressed_pub is not None and self._compressed_pub.get_subscription_count() > 0:
            msg = CompressedImage()
            msg.header.stamp, msg.header.frame_id = stamp, s.camera_frame
            msg.format, data = compress(frame.image, s.encoding, s.compressed_codec, s.jpeg_quality,
                                        s.png_level)
            msg.data = data
            self._compressed_pub.publish(msg)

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
        s = self._settings
        # No distortion: plumb_bob with D = 0, as camera drivers publish an ideal camera.
        info.distortion_model = 'plumb_bob' if s.distortion_model == 'none' else s.distortion_model
        info.d = [0.0] * 5 if s.distortion_model == 'none' else [float(v) for v in s.distortion]
        # K describes the raw (distorted) image; P = [K 0] is the rectified image's projection:
        # image_proc's rectification with this P gives back the ideal pinhole render.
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
        set_yaw_quaternion(goal.pose.orientation, float(gpsi))
        self._goal_pose_pub.publish(goal)

    def _publish_odom(self) -> None:
        x, y, psi = self.sim.pose
        vx, vy, wz = self.sim.velocity  # what the base does, not what it was told
        odom = self._odom  # reused: only the moving parts change
        # Stamped with the physics time of the pose, not the (later) time of publishing.
        odom.header.stamp = _stamp(self._ns(self.sim.time))
        odom.pose.pose.position.x, odom.pose.pose.position.y = float(x), float(y)
        set_yaw_quaternion(odom.pose.pose.orientation, float(psi))
        odom.twist.twist.linear.x, odom.twist.twist.linear.y = float(vx), float(vy)
        odom.twist.twist.angular.z = float(wz)
        self._odom_pub.publish(odom)
        if self._tf_pub is not None:
            tf = TransformStamped(header=odom.header, child_frame_id=odom.child_frame_id)
            tf.transform.translation.x, tf.transform.translation.y = float(x), float(y)
            tf.transform.rotation = odom.pose.pose.orientation
            self._tf_pub.publish(TFMessage(transforms=[tf]))

    def _camera_transform(self) -> TransformStamped:
        """base_link -> the images' optical frame: camera_mount's lever arm and rotation."""
        s = self._settings
        tf = TransformStamped(child_frame_id=s.camera_frame)
        tf.header.frame_id = s.base_frame
        tf.header.stamp = _stamp(self.get_clock().now().nanoseconds)
        t = tf.transform.translation
        t.x, t.y, t.z = (float(v) for v in s.mount.translation)
        r = tf.transform.rotation
        r.x, r.y, r.z, r.w = quaternion_from_matrix(s.mount.rotation_optical())
        return tf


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
