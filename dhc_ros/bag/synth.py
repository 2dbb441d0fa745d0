"""Bags made from the simulator core without DDS: the camera along the paper's closed-loop path.

The poses are those of the analytic closed loop (core/law_sim.run_analytic: the direct law on the
true homographies, Section IV's scenario), sampled at the camera rate; each frame is the
simulator's rendering of the wall at that pose. The bag holds what sim_node publishes for the
camera: camera/image_raw and camera/camera_info (same stamp, sensor-data QoS) and the latched
camera/goal_image, with the QoS records sim_node's publishers offer. With compressed=True the
camera images are JPEG on camera/image_raw/compressed (sensor_msgs/CompressedImage, format
'bgr8; jpeg compressed bgr8' as compressed_image_transport writes it) instead; the goal image
stays raw.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dhc_ros.bag.storage import BagWriter, canonical_cdr
from dhc_ros.msgs.stamps import set_stamp

__all__ = ['paper_path_poses', 'write_sim_bag']


def paper_path_poses(seconds: float, rate: float = 30.0, scenario=None) -> np.ndarray:
    """Poses (N, 3) of the analytic closed loop from the scenario's start, at `rate` Hz.

    The loop runs for `seconds` (or until it arrives; then the last pose is held).
    """
    from dhc_ros.core.control import ControllerConfig
    from dhc_ros.core.law_sim import run_analytic
    from dhc_ros.core.scenario import paper_scenario

    sc = scenario or paper_scenario()
    n, d = sc.goal_normal()
    cfg = ControllerConfig(n=tuple(float(v) for v in n), d=float(d))
    res = run_analytic(sc.goal, sc.start, sc.plane, cfg, dt=1.0 / rate, t_max=seconds)
    count = int(round(seconds * rate))
    poses = res.poses[:count]
    if len(poses) < count:
        poses = np.vstack([poses, np.repeat(poses[-1:], count - len(poses), axis=0)])
    return poses


def _qos(reliable: bool, latched: bool):
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    inf = QosTime(9223372036, 854775807)
    # What the graph reports for sim_node's publishers (history and depth are not reported).
    return Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
               inf, inf, QosLiveliness.AUTOMATIC, inf, False)


def write_sim_bag(path, seconds: float = 10.0, rate: float = 30.0, *, storage: str = 'mcap',
                  encoding: str = 'bgr8', start_ns: int = 1_700_000_000 * 10**9,
                  frame_id: str = 'camera_optical_frame', texture: str | None = None,
                  compressed: bool = False, jpeg_quality: int = 90) -> dict:
    """Write a camera bag of `seconds` at `rate` Hz along the paper's path; returns its facts.

    Args:
        path: bag folder to create.
        seconds: length of the recording.
        rate: camera rate (Hz).
        storage: 'mcap' or 'sqlite3'.
        encoding: 'bgr8' (sim_node's default) or 'mono8'.
        start_ns: receive time of the first message (ns since the epoch).
        frame_id: frame of the images.
        texture: the wall's texture (default: the simulator's).
        compressed: camera images as JPEG CompressedImage on /camera/image_raw/compressed.
        jpeg_quality: their JPEG quality (cv2.IMWRITE_JPEG_QUALITY).
    """
    import cv2
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import CameraInfo, CompressedImage

    from dhc_ros.core.render import DEFAULT_TEXTURE, load_texture
    from dhc_ros.core.scenario import paper_scenario
    from dhc_ros.core.simulator import Simulator
    from dhc_ros.msgs.images import image_to_msg

    sc = paper_scenario()
    sim = Simulator(sc, load_texture(texture or DEFAULT_TEXTURE))
    mono = encoding == 'mono8'
    poses = paper_path_poses(seconds, rate, sc)
    cam = sc.camera
    info = CameraInfo()
    info.header.frame_id = frame_id
    info.width, info.height = int(cam.width), int(cam.height)
    info.distortion_model = 'plumb_bob'
    info.d = [0.0] * 5
    info.k = cam.K.reshape(-1).tolist()
    info.r = np.eye(3).reshape(-1).tolist()
    info.p = np.hstack([cam.K, np.zeros((3, 1))]).reshape(-1).tolist()
    period = int(round(1e9 / rate))

    def ser(msg, msgtype):
        return canonical_cdr(serialize_message(msg), msgtype)

    with BagWriter(Path(path), storage) as w:
        w.add_topic('/camera/goal_image', 'sensor_msgs/msg/Image', [_qos(True, True)])
        image_topic = '/camera/image_raw/compressed' if compressed else '/camera/image_raw'
        image_type = 'sensor_msgs/msg/CompressedImage' if compressed else 'sensor_msgs/msg/Image'
        w.add_topic(image_topic, image_type, [_qos(False, False)])
        w.add_topic('/camera/camera_info', 'sensor_msgs/msg/CameraInfo', [_qos(False, False)])
        stamp = Time()
        set_stamp(stamp, start_ns)
        w.write('/camera/goal_image', start_ns,
                ser(image_to_msg(sim.goal_image(mono), encoding, stamp, frame_id), 'sensor_msgs/msg/Image'))
        for i, pose in enumerate(poses):
            t = start_ns + (i + 1) * period
            stamp = Time()
            set_stamp(stamp, t)
            img = sim.render(pose, mono=mono)
            if compressed:
                ok, buf = cv2.imencode('.jpg', img, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
                if not ok:
                    raise RuntimeError('JPEG encoding failed')
                msg = CompressedImage(format=f'{encoding}; jpeg compressed {encoding}')
                msg.header.stamp, msg.header.frame_id = stamp, frame_id
                msg.data = buf.tobytes()
            else:
                msg = image_to_msg(img, encoding, stamp, frame_id)
            info.header.stamp = stamp
            # The camera_info leaves right before its image, as from sim_node.
            w.write('/camera/camera_info', t - 1000, ser(info, 'sensor_msgs/msg/CameraInfo'))
            w.write(image_topic, t, ser(msg, image_type))
    return {'path': str(path), 'frames': len(poses), 'seconds': seconds, 'rate': rate,
            'final_pose': poses[-1].tolist()}
