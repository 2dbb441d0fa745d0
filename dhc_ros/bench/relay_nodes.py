"""The messaging floor of the two vision nodes: relays that receive and send what they do, and no more.

`dhc bench loop --floor` runs each camera-client case (camera_client.py) a second time with
these two processes in place of tracker_node and controller_node, so that the CPU the nodes
take can be read against what rclpy and Fast DDS alone take on the same machine for the same
traffic:

- `tracker` receives the camera images (raw or compressed, as serialized bytes: no decoding,
  no copy into a message, as tracker_node reads raw images) and camera_info (serialized bytes
  too: tracker_node deserializes it), and for each image publishes one homography, a
  Float64MultiArray built once (the identity).
- `controller` receives the homographies (deserialized, as controller_node must read them) and
  for each publishes one Twist, built once (zero).

Both spin the executor the nodes spin (nodes/ros_params.make_executor) with the nodes' QoS. No
tracking, no law, no status, no diagnostics, no lifecycle: what is left is the price of the
messages, a lower bound for any rclpy node that does these jobs. Run as
`python -m dhc_ros.bench.relay_nodes tracker|controller [--ros-args -p image_transport:=compressed]`.
"""

from __future__ import annotations

import sys

import numpy as np
from geometry_msgs.msg import Twist
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import Float64MultiArray

from dhc_ros.msgs.homography_msg import homography_to_msg
from dhc_ros.nodes.ros_params import run_node
from dhc_ros.nodes.tracker_node import IMAGE_QOS

__all__ = ['ControllerRelay', 'TrackerRelay', 'main']


class TrackerRelay(Node):
    """Images and camera_info in (serialized bytes), one prebuilt homography out per image.

    Parameter `image_transport`: raw (sensor_msgs/Image on camera/image_raw) or compressed
    (CompressedImage on camera/image_raw/compressed), as tracker_node's.
    """

    NODE_NAME = 'tracker_relay'

    def __init__(self):
        super().__init__(self.NODE_NAME)
        transport = self.declare_parameter('image_transport', 'raw').value
        if transport not in ('raw', 'compressed'):
            raise ValueError(f'image_transport must be raw or compressed, got {transport!r}')
        pub = self.create_publisher(Float64MultiArray, 'homography', 10)
        h = homography_to_msg(np.eye(3))
        self.create_subscription(CameraInfo, 'camera/camera_info', lambda _raw: None, qos_profile_sensor_data,
                                 raw=True)
        kind, topic = (CompressedImage, 'camera/image_raw/compressed') if transport == 'compressed' \
            else (Image, 'camera/image_raw')
        self.create_subscription(kind, topic, lambda _raw: pub.publish(h), IMAGE_QOS, raw=True)


class ControllerRelay(Node):
    """Homographies in (deserialized), one prebuilt zero Twist out per homography."""

    NODE_NAME = 'controller_relay'

    def __init__(self):
        super().__init__(self.NODE_NAME)
        pub = self.create_publisher(Twist, 'cmd_vel', 10)
        zero = Twist()
        self.create_subscription(Float64MultiArray, 'homography', lambda _msg: pub.publish(zero), 10)


RELAYS = {'tracker': TrackerRelay, 'controller': ControllerRelay}


def main(argv=None) -> int:
    """`python -m dhc_ros.bench.relay_nodes ROLE [--ros-args ...]`: spin one relay as a node executable."""
    argv = list(sys.argv if argv is None else argv)
    if len(argv) < 2 or argv[1] not in RELAYS:
        print(f'usage: python -m dhc_ros.bench.relay_nodes {{{"|".join(RELAYS)}}} [--ros-args ...]',
              file=sys.stderr)
        return 2
    return run_node(RELAYS[argv[1]], args=[argv[0], *argv[2:]])


if __name__ == '__main__':
    sys.exit(main())
