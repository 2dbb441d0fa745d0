"""An independent camera at 30 Hz for tracker_node and controller_node, measured from outside.

`dhc bench loop` runs one case per stream, each in a process of its own (the Fast DDS profile
of a process is read once, at its first participant): this module's `main` renders the
paper's start-to-goal path beforehand, starts tracker_node and controller_node from their
installed executables with the shipped parameter files (config/tracker.yaml,
config/controller.yaml; for the JPEG stream `image_transport: compressed`, `process_width:
640`), publishes the frames and their camera_info as a camera driver does, and measures:

- frames sent, homographies received (one per tracked frame; the goal is a rendering at the
  goal pose, the path's frames all show the wall);
- latency: for each frame the tracker reported (tracker/status, stamped with the frame's
  publish time s, with its processing time p), the receive time of the first cmd_vel after
  s + p, minus s (an upper bound, as in the sim case);
- CPU: user + system time of the two node processes from /proc over the measured window, in %
  of one core.

bgr8 frames are published with config/fastdds_large_images.xml (the documented profile for
raw colour images over 512 KiB); the nodes get no profile (they publish small messages).

With nodes='relay' the same stream goes to bench/relay_nodes.py's two relays instead (the
messaging floor: the same messages in and out, no work): CPU and homographies are measured
alike, the latency is NaN (the relays send no tracker/status).
"""

from __future__ import annotations

import argparse
import bisect
import json
import os
import sys
import time

CASES = {
    'bgr8_640x480': {'encoding': 'bgr8', 'resolution': None, 'tracker': {}},
    'mono8_640x480': {'encoding': 'mono8', 'resolution': None, 'tracker': {}},
    'jpeg_1280x720': {'encoding': 'jpeg', 'resolution': '1280x720',
                      'tracker': {'image_transport': 'compressed', 'process_width': 640}},
}
RATE = 30.0
# Issue 23's targets for the two vision nodes at 30 Hz (percent of one core, ms, fraction).
CPU_TARGET = {'bgr8_640x480': 10.0, 'mono8_640x480': 10.0, 'jpeg_1280x720': 15.0}
LATENCY_TARGET_MS = {'latency_ms_p50': 10.0, 'latency_ms_p99': 20.0}
MIN_HOMOGRAPHY_FRACTION = 0.99
NODES = ('dhc', 'relay')  # tracker_node and controller_node, or bench/relay_nodes.py's relays


def _frames(case: dict, n: int):
    """(goal image, camera model, n frames along the path) for the case."""
    import dataclasses

    import numpy as np

    from dhc_ros.bag.synth import paper_path_poses
    from dhc_ros.bench.tracker_bench import camera_720p
    from dhc_ros.core.render import DEFAULT_TEXTURE, PlaneRenderer, load_texture
    from dhc_ros.core.scenario import paper_scenario

    sc = paper_scenario()
    if case['resolution'] == '1280x720':
        sc = dataclasses.replace(sc, camera=camera_720p())
    renderer = PlaneRenderer(sc, load_texture(DEFAULT_TEXTURE))
    poses = paper_path_poses(20.0, RATE, sc)
    idx = np.linspace(0, len(poses) - 1, n).astype(int)
    mono = case['encoding'] == 'mono8'
    return renderer.render(sc.goal, mono=mono), sc.camera, [renderer.render(poses[i], mono=mono) for i in idx]


def _messages(case: dict, frames):
    from sensor_msgs.msg import CompressedImage

    from dhc_ros.core.image_compression import compress
    from dhc_ros.msgs.images import image_to_msg

    if case['encoding'] != 'jpeg':
        return [image_to_msg(f, case['encoding'], frame_id='camera_optical_frame') for f in frames]
    out = []
    for f in frames:
        msg = CompressedImage()
        msg.header.frame_id = 'camera_optical_frame'
        msg.format, data = compress(f, 'bgr8', 'jpeg', 90, 3)
        msg.data = data
        out.append(msg)
    return out


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process, from /proc/PID/stat."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def latencies_ms(frames, cmd_ns: list[int]) -> list[float]:
    """For each tracked frame (stamp ns, processing ms, state), the first cmd_vel after stamp + processing.

    The homography cannot leave the tracker before then, so that command is the frame's own or
    a later one: an upper bound of the latency, in ms. cmd_ns: receive times, sorted.
    """
    out = []
    for stamp, proc_ms, state in frames:
        if state != 'tracking' or not proc_ms == proc_ms:  # NaN: no processing time reported
            continue
        i = bisect.bisect_right(cmd_ns, stamp + int(proc_ms * 1e6))
        if i < len(cmd_ns):
            out.append((cmd_ns[i] - stamp) / 1e6)
    return out


class _Camera:
    """This process's camera node: publishers like a driver's, and what comes back."""

    def __init__(self, node, case: dict):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Twist
        from sensor_msgs.msg import CameraInfo, CompressedImage, Image
        from std_msgs.msg import Float64MultiArray

        from dhc_ros.msgs.diagnostic_status import status_fields
        from dhc_ros.msgs.stamps import stamp_ns
        from dhc_ros.nodes.qos import LATCHED

        self.node, self.measuring = node, False
        self.frames: list[tuple[int, float, str]] = []  # tracker/status: (stamp, processing ms, state)
        self.cmd_ns: list[int] = []
        self.h_count = 0

        def on_status(msg):
            if self.measuring:
                f = status_fields(msg)
                self.frames.append((stamp_ns(msg.header.stamp), float(f.get('processing_ms', 'nan')),
                                    f.get('state', '')))

        def on_homography(msg):
            self.h_count += self.measuring

        node.create_subscription(DiagnosticArray, 'tracker/status', on_status, 100)
        node.create_subscription(Twist, 'cmd_vel', lambda m: self.cmd_ns.append(time.time_ns()), 100)
        node.create_subscription(Float64MultiArray, 'homography', on_homography, 100)
        qos = 5  # as a driver: reliable, keep last 5 (the tracker subscribes best effort)
        if case['encoding'] == 'jpeg':
            self.image_pub = node.create_publisher(CompressedImage, 'camera/image_raw/compressed', qos)
        else:
            self.image_pub = node.create_publisher(Image, 'camera/image_raw', qos)
        self.info_pub = node.create_publisher(CameraInfo, 'camera/camera_info', qos)
        self.goal_pub = node.create_publisher(Image, 'camera/goal_image', LATCHED)


def _wait_for_nodes(camera: _Camera, executor, procs) -> None:
    deadline = time.monotonic() + 60.0
    while camera.image_pub.get_subscription_count() == 0 or camera.node.count_publishers('cmd_vel') == 0:
        if time.monotonic() > deadline or any(p.poll() is not None for p in procs.procs.values()):
            raise RuntimeError('tracker_node or controller_node did not come up within 60 s')
        executor.spin_once(timeout_sec=0.05)
    executor.spin_once(timeout_sec=1.0)  # the goal image reaches the tracker


def _stream(camera: _Camera, executor, msgs, info, warmup: int, pids: dict) -> tuple[float, dict]:
    """Publish the frames at RATE; (measured seconds, CPU seconds per node) after the warm-up."""
    from dhc_ros.msgs.stamps import set_stamp

    period, next_t = 1.0 / RATE, time.monotonic()
    wall0, cpu0 = time.monotonic(), {}
    for k, msg in enumerate(msgs):
        if k == warmup:  # the first frames detect and anchor: measure the steady state
            camera.measuring = True
            wall0, cpu0 = time.monotonic(), {n: _cpu_s(pid) for n, pid in pids.items()}
        set_stamp(msg.header.stamp, time.time_ns())
        info.header = msg.header
        camera.info_pub.publish(info)
        camera.image_pub.publish(msg)
        next_t += period
        while time.monotonic() < next_t:
            executor.spin_once(timeout_sec=max(0.0, next_t - time.monotonic()))
    wall = time.monotonic() - wall0
    cpu = {n: _cpu_s(pid) - cpu0[n] for n, pid in pids.items()}
    end = time.monotonic() + 0.5  # the last homographies and commands
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    camera.measuring = False
    return wall, cpu


def _start_nodes(procs, case: dict, tracker_params: dict | None, nodes: str) -> dict:
    """Start the two node processes of the case; their PIDs by name."""
    from dhc_ros.params.package_files import config_file

    if nodes == 'relay':
        relay = [sys.executable, '-m', 'dhc_ros.bench.relay_nodes']
        transport = case['tracker'].get('image_transport', 'raw')
        tracker = procs.start('tracker_relay', overrides={'image_transport': transport},
                              command=[*relay, 'tracker'])
        controller = procs.start('controller_relay', command=[*relay, 'controller'])
    else:
        tracker = procs.start('tracker_node', [config_file('tracker.yaml')],
                              {**case['tracker'], **(tracker_params or {})})
        controller = procs.start('controller_node', [config_file('controller.yaml')])
    return {'tracker_node': tracker.pid, 'controller_node': controller.pid}


def run_case(name: str, frames: int, warmup: int, tracker_params: dict | None = None,
             nodes: str = 'dhc') -> dict:
    """One case, in this process (run_in_child runs it in a child with the case's DDS profile).

    tracker_params: overrides of the shipped tracker parameters (to measure one setting's effect).
    nodes: 'dhc' (the package's nodes) or 'relay' (the messaging floor, bench/relay_nodes.py);
    the CPU figures keep the names tracker_node and controller_node for the two roles.
    """
    if nodes not in NODES:
        raise ValueError(f'nodes must be one of {NODES}, got {nodes!r}')
    import numpy as np
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import CameraInfo

    from dhc_ros.msgs.images import image_to_msg
    from dhc_ros.system.processes import NodeProcesses
    from dhc_ros.system.ros_domain import isolate_dds

    case = CASES[name]
    goal, cam, rendered = _frames(case, warmup + frames)
    msgs = _messages(case, rendered)
    env = dict(os.environ)
    env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)  # the nodes: no profile
    isolate_dds(os.environ)
    env.update(ROS_DOMAIN_ID=os.environ['ROS_DOMAIN_ID'], ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    info = CameraInfo(width=cam.width, height=cam.height, distortion_model='plumb_bob')
    info.k = cam.K.reshape(-1).tolist()
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        with NodeProcesses(env) as procs:
            pids = _start_nodes(procs, case, tracker_params, nodes)
            node = rclpy.create_node('bench_camera', context=ctx)
            executor = SingleThreadedExecutor(context=ctx)
            executor.add_node(node)
            try:
                camera = _Camera(node, case)
                camera.goal_pub.publish(image_to_msg(goal, 'mono8' if case['encoding'] == 'mono8' else 'bgr8',
                                                     frame_id='camera_optical_frame'))
                _wait_for_nodes(camera, executor, procs)
                wall, cpu = _stream(camera, executor, msgs, info, warmup, pids)
            finally:
                executor.shutdown()
                node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    lat = np.array(latencies_ms(camera.frames, sorted(camera.cmd_ns)) or [np.nan])
    return {
        'nodes': nodes,
        'frames_sent': frames,
        'homographies_received': camera.h_count,
        'homography_fraction': round(camera.h_count / frames, 4),
        'latency_ms_p50': round(float(np.percentile(lat, 50)), 2),
        'latency_ms_p99': round(float(np.percentile(lat, 99)), 2),
        'cpu_percent': {n: round(100.0 * c / wall, 1) for n, c in cpu.items()},
        'cpu_percent_total': round(100.0 * sum(cpu.values()) / wall, 1),
        'measured_s': round(wall, 2),
    }


def met(name: str, result: dict) -> bool:
    """Whether one run of a case meets the CPU, latency and homography targets."""
    return (result['cpu_percent_total'] <= CPU_TARGET[name]
            and all(result[k] <= v for k, v in LATENCY_TARGET_MS.items())
            and result['homography_fraction'] >= MIN_HOMOGRAPHY_FRACTION)


def run_in_child(name: str, frames: int, warmup: int, tracker_params: dict | None = None,
                 executor: str | None = None, nodes: str = 'dhc') -> dict:
    """run_case in a child process, with config/fastdds_large_images.xml for bgr8.

    executor: the nodes' DHC_ROS_EXECUTOR ('events' or 'single'; None: as the environment says).
    nodes: as run_case's.
    """
    import subprocess
    import tempfile

    from dhc_ros.nodes.fastdds_large_samples import LARGE_IMAGES_PROFILE
    from dhc_ros.nodes.ros_params import EXECUTOR_ENV
    from dhc_ros.params.package_files import config_file

    env = dict(os.environ)
    if CASES[name]['encoding'] == 'bgr8':
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(config_file(LARGE_IMAGES_PROFILE))
    if executor is not None:
        env[EXECUTOR_ENV] = executor
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, 'case.json')
        extra = ['--tracker-params', json.dumps(tracker_params)] if tracker_params else []
        proc = subprocess.run([sys.executable, '-m', __name__, name, str(frames), str(warmup), out, *extra,
                               '--nodes', nodes],
                              env=env,
                              capture_output=True, text=True, timeout=frames / RATE * 4 + 180)
        if proc.returncode != 0:
            raise RuntimeError(f'camera case {name} failed: {proc.stderr.strip()[-800:]}')
        with open(out) as f:
            return json.load(f)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description='one camera-client case of dhc bench loop (internal)')
    p.add_argument('case', choices=sorted(CASES))
    p.add_argument('frames', type=int)
    p.add_argument('warmup', type=int)
    p.add_argument('out')
    p.add_argument('--tracker-params', type=json.loads, default=None, help='JSON object of overrides')
    p.add_argument('--nodes', choices=NODES, default='dhc')
    args = p.parse_args(argv)
    result = run_case(args.case, args.frames, args.warmup, args.tracker_params, args.nodes)
    with open(args.out, 'w') as f:
        json.dump(result, f)
    return 0


if __name__ == '__main__':
    sys.exit(main())
