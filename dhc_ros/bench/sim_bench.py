"""Render time of one frame and CPU share of sim_node publishing at 30 Hz.

By default the default camera (640x480, ideal pinhole); --resolution renders and publishes a
larger image, --realistic turns on the camera realism of `dhc demo --realistic` (mount,
distortion, blur, vignetting, exposure drift, noise; 1280x720 unless --resolution says
otherwise) and subscribes camera/image_raw/compressed as well, so its encoding is counted.
--world renders and publishes a world file (sim_node's world_file, e.g. l_route) instead of the
paper's wall, along the world's route (its `route` poses, 200 frames spread over its length).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `dhc bench sim`."""
    parser.add_argument('--frames', type=int, default=200,
                        help='poses along the start-to-goal path rendered per pass (default 200)')
    parser.add_argument('--repeats', type=int, default=5, help='timed passes (default 5)')
    parser.add_argument('--seconds', type=float, default=10.0,
                        help='how long the CPU of sim_node is measured (default 10 s)')
    parser.add_argument('--camera-rate', type=float, default=30.0, help='camera rate of sim_node (Hz)')
    parser.add_argument('--resolution', default=None, choices=('native', '1280x720', '1920x1080'),
                        help="sim_node's resolution parameter (default: native, or the preset's)")
    parser.add_argument('--realistic', action='store_true',
                        help="the camera realism of `dhc demo --realistic`, compressed images subscribed")
    parser.add_argument('--world', default='',
                        help="sim_node's world_file: a world file or a shipped world's name (l_route); "
                             "rendered along its route (default: the paper's single wall)")
    parser.add_argument('--render-only', action='store_true',
                        help='time the renderer only; do not start sim_node')


def _overrides(args: argparse.Namespace) -> dict:
    """sim_node parameter overrides of this run."""
    from dhc_ros.params.presets import REALISTIC

    out = dict(REALISTIC['sim']) if getattr(args, 'realistic', False) else {}
    if getattr(args, 'resolution', None) is not None:
        out['resolution'] = args.resolution
    if getattr(args, 'world', ''):
        from dhc_ros.params.sim_params import load_sim_world

        out['world_file'] = args.world
        route = load_sim_world(args.world).route
        if route:
            out['start_pose'] = list(route[0])  # in the world, not the paper's start
    return out


def _route_poses(route, frames: int):
    """`frames` poses spread evenly over a route's length (metres, plus 1 m per radian turned)."""
    import numpy as np

    pts = np.asarray(route, dtype=float)
    steps = np.hypot(*np.diff(pts[:, :2], axis=0).T) + np.abs(np.diff(pts[:, 2]))
    at = np.concatenate([[0.0], np.cumsum(steps)])
    s = np.linspace(0.0, at[-1], frames)
    return np.column_stack([np.interp(s, at, pts[:, k]) for k in range(3)])


def _render_ms(frames: int, repeats: int, overrides: dict | None = None) -> dict:
    import numpy as np

    from dhc_ros.core.render import DEFAULT_TEXTURE, PlaneRenderer, WorldRenderer, load_texture
    from dhc_ros.core.simulator import Simulator
    from dhc_ros.params.sim_params import TABLE, SimSettings, load_sim_world

    values = {n: TABLE[n].default for n in TABLE.names}
    values.update({k: tuple(v) if isinstance(v, list) else v for k, v in (overrides or {}).items()})
    s = SimSettings.from_parameters(values)
    sc = s.scenario
    world = load_sim_world(s.world_file)
    scene = None if world is None else world.textured_rects()
    if set(overrides or {}) - {'world_file', 'start_pose'}:
        # The optics as sim_node renders them (mount, distortion remap, blur, vignetting).
        renderer = Simulator(sc, load_texture(DEFAULT_TEXTURE) if scene is None else None, s.sim,
                             mount=s.mount, lens=s.lens, scene=scene)
    elif scene is not None:
        renderer = WorldRenderer(scene, sc.camera)
    else:
        renderer = PlaneRenderer(sc, load_texture(DEFAULT_TEXTURE))
    if world is not None and len(world.route) >= 2:
        poses = _route_poses(world.route, frames)
    else:
        # Straight from start to goal in (x, y, psi), plus the goal itself, whose view has a wall
        # corner behind the camera (the slower, clipped path).
        s = np.linspace(0.0, 1.0, frames)[:, None]
        poses = (1 - s) * np.array(sc.start) + s * np.array(sc.goal)
    out = {}
    for mono, key in ((False, 'render_ms'), (True, 'render_ms_mono8')):
        for p in poses[:20]:
            renderer.render(p, mono)  # warm-up (OpenCV thread pool, caches)
        wall, cpu = [], []
        for _ in range(repeats):
            for p in poses:
                t0, c0 = time.perf_counter_ns(), time.process_time_ns()
                renderer.render(p, mono)
                wall.append((time.perf_counter_ns() - t0) / 1e6)
                cpu.append((time.process_time_ns() - c0) / 1e6)
        wall.sort()
        out[key] = round(statistics.median(wall), 3)
        out[key + '_p95'] = round(wall[int(0.95 * (len(wall) - 1))], 3)
        # CPU time of all threads: less sensitive than wall time to other load on the machine.
        out[key.replace('_ms', '_cpu_ms')] = round(statistics.median(cpu), 3)
    out['render_frames'] = len(poses) * repeats
    out['render_size'] = f'{sc.camera.width}x{sc.camera.height}'
    out['render_world'] = "the paper's wall" if world is None else world.source
    return out


def _node_cpu(seconds: float, camera_rate: float, encoding: str, child_env: dict | None = None,
              overrides: dict | None = None, compressed: bool = False) -> dict:
    import psutil
    from geometry_msgs.msg import Twist
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import CompressedImage, Image

    from dhc_ros.bench.peer import node_with_peer
    from dhc_ros.system.processes import _ros_value

    args = ['-p', f'camera_rate:={camera_rate}', '-p', f'encoding:={encoding}']
    for key, value in (overrides or {}).items():
        args += ['-p', f'{key}:={_ros_value(value)}']
    peer = node_with_peer('dhc_ros.nodes.sim_node', args, 'bench_sim_peer', child_env)
    with peer as (child, node, executor):
        stamps = []
        # A subscriber, as the tracker would be: the node then really serialises and sends frames.
        node.create_subscription(Image, 'camera/image_raw', lambda m: stamps.append(time.monotonic()),
                                 qos_profile_sensor_data)
        packed = []
        if compressed:
            node.create_subscription(CompressedImage, 'camera/image_raw/compressed',
                                     lambda m: packed.append(len(m.data)), qos_profile_sensor_data)
        cmd_pub = node.create_publisher(Twist, 'cmd_vel', 10)
        twist = Twist()
        twist.linear.x, twist.angular.z = 0.05, 0.01

        def spin(duration: float) -> None:
            end = time.monotonic() + duration
            next_cmd = time.monotonic()
            while time.monotonic() < end:
                if time.monotonic() >= next_cmd:
                    cmd_pub.publish(twist)  # a controller's stream at 20 Hz keeps the vehicle moving
                    next_cmd += 0.05
                executor.spin_once(timeout_sec=0.01)

        deadline = time.monotonic() + 30.0
        while not stamps and time.monotonic() < deadline and child.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        if not stamps:
            err = child.stderr.read().decode() if child.poll() is not None else ''
            raise RuntimeError(f'sim_node sent no image within 30 s {err}'.strip())
        spin(2.0)  # warm-up: discovery settled, caches filled
        proc = psutil.Process(child.pid)
        c0, w0, n0, p0 = proc.cpu_times(), time.monotonic(), len(stamps), len(packed)
        spin(seconds)
        c1, w1, n1, p1 = proc.cpu_times(), time.monotonic(), len(stamps), len(packed)
    cpu = (c1.user + c1.system) - (c0.user + c0.system)
    wall = w1 - w0
    out = {'cpu_percent': round(100.0 * cpu / wall, 2), 'seconds': round(wall, 2),
           'frames_received_hz': round((n1 - n0) / wall, 2)}
    if compressed:
        out['compressed_received_hz'] = round((p1 - p0) / wall, 2)
        out['compressed_kib_mean'] = round(sum(packed[p0:p1]) / max(1, p1 - p0) / 1024, 1)
    return out


def run(args: argparse.Namespace) -> dict:
    """Time the renderer in this process, then measure sim_node as a child process."""
    from dhc_ros.nodes.fastdds_large_samples import LARGE_IMAGES_PROFILE
    from dhc_ros.params.package_files import config_file

    if args.frames < 1 or args.repeats < 1 or args.seconds <= 0 or args.camera_rate <= 0:
        raise ValueError('--frames, --repeats, --seconds and --camera-rate must be positive')
    overrides = _overrides(args)
    compressed = bool(getattr(args, 'realistic', False))
    figures = _render_ms(args.frames, args.repeats, overrides)
    figures['camera_rate_hz'] = args.camera_rate
    figures['sim_overrides'] = overrides
    if getattr(args, 'render_only', False):
        figures['load_average_1min'] = round(os.getloadavg()[0], 2)
        figures['targets'] = {'render_ms': 3.0}
        return figures
    for encoding in ('mono8', 'bgr8'):
        node = _node_cpu(args.seconds, args.camera_rate, encoding, overrides=overrides, compressed=compressed)
        figures['node_' + encoding] = node
    profile = {'FASTRTPS_DEFAULT_PROFILES_FILE': str(config_file(LARGE_IMAGES_PROFILE))}
    figures['node_bgr8_large_images_profile'] = _node_cpu(args.seconds, args.camera_rate, 'bgr8', profile,
                                                          overrides=overrides, compressed=compressed)
    # The default encoding (mono8) is the headline figure.
    figures['cpu_percent_30hz'] = figures['node_mono8']['cpu_percent']
    figures['load_average_1min'] = round(os.getloadavg()[0], 2)
    figures['what'] = ('render_ms: median wall time of PlaneRenderer.render (BGR) over poses from '
                       "the paper's start to its goal (with --world: WorldRenderer.render along the "
                       "world's route; _mono8: grey); cpu_percent_30hz: user+system "
                       'CPU of the sim_node process (default parameters, mono8) over the measured '
                       'seconds, in % of one core, with one image subscriber and a 20 Hz cmd_vel '
                       'stream; node_bgr8: the same with bgr8 images; node_bgr8_large_images_profile: '
                       'bgr8 with config/fastdds_large_images.xml given to sim_node; sim_overrides: '
                       'the sim_node parameters of --resolution/--realistic (with --realistic the '
                       'compressed images are subscribed too)')
    figures['targets'] = {'render_ms': 3.0, 'cpu_percent_30hz': 20.0}
    return figures
