"""Latency image capture -> command, and CPU of each node, of the closed loop at 30 Hz.

The three node processes run as in `dhc demo` (paper scenario, 640x480 at 30 Hz). For every
frame whose homography was published (tracker/status, stamped with the image's capture time
s and carrying the tracker's processing time p), the latency is the receive time of the first
cmd_vel that arrives after s + p, minus s. The homography cannot leave the tracker before
s + p, so that command is the frame's own or a later one: the figure is an upper bound, and it
includes this process's own DDS receive delay. The clock is the system clock that stamps the
images (all processes are on this machine). CPU is user + system time of each process over
the measured window, in percent of one core.

`cases` (bench/camera_client.py): tracker_node and controller_node alone, fed by an
independent camera at 30 Hz in another process (640x480 bgr8 with the large-images profile,
640x480 mono8, 1280x720 JPEG with process_width 640), with the shipped parameter files; CPU of
the two node processes from /proc, frames and homographies counted at the camera. Each case
runs --case-runs times (fresh processes each time); the JSON has every run, the range of each
figure, the targets (camera_client.CPU_TARGET, LATENCY_TARGET_MS, MIN_HOMOGRAPHY_FRACTION) and
whether every run met them. --executor and --tracker-param measure one setting against the
shipped ones; the latency needs tracker/status for every frame (status_every_frame: true, the
default), otherwise it is NaN and the case does not count as met. With --floor each case also
runs against bench/relay_nodes.py's two relays (`floor`: the same messages received and sent,
no tracking, no law): what rclpy and DDS alone cost for that traffic on this machine.
"""

from __future__ import annotations

import argparse
import os
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `dhc bench loop`."""
    parser.add_argument('--frames', type=int, default=450,
                        help='camera frames to measure (default 450 = 15 s at 30 Hz; at least 300)')
    parser.add_argument('--warmup', type=float, default=3.0, help='seconds before measuring (default 3)')
    parser.add_argument('--cases', nargs='*', default=None, metavar='CASE',
                        help='camera-client cases to run after the closed loop (default: all of '
                             'bgr8_640x480 mono8_640x480 jpeg_1280x720; none: --cases with no name)')
    parser.add_argument('--case-frames', type=int, default=450,
                        help='frames measured per case (default 450 = 15 s at 30 Hz)')
    parser.add_argument('--case-runs', type=int, default=3,
                        help='runs of each case, each in fresh node processes (default 3); the JSON '
                             'gives every run and the range')
    parser.add_argument('--executor', choices=('events', 'single'), default=None,
                        help="the nodes' rclpy executor in the cases (DHC_ROS_EXECUTOR; default: events)")
    parser.add_argument('--floor', action='store_true',
                        help='also run each case --case-runs times against two relays that only receive '
                             'and send the same messages (bench/relay_nodes.py): the messaging floor')
    parser.add_argument('--tracker-param', action='append', default=[], metavar='NAME:=VALUE',
                        help='a tracker parameter for the cases instead of the shipped one (YAML value), '
                             'e.g. status_every_frame:=false; repeatable')


def _tracker_params(items: list[str]) -> dict:
    """--tracker-param NAME:=VALUE items as overrides, checked against tracker_node's table."""
    import yaml

    from dhc_ros.params.tracker_params import TABLE

    out = {}
    for item in items:
        name, sep, text = item.partition(':=')
        if not sep or not name:
            raise ValueError(f'--tracker-param {item!r}: expected NAME:=VALUE')
        if name not in TABLE.names:
            raise ValueError(f'--tracker-param {item!r}: tracker_node has no parameter {name!r}')
        out[name] = yaml.safe_load(text)
    TABLE.validate(TABLE.resolve(out))  # a bad value is refused here, naming it
    return out


_RANGED = ('cpu_percent_total', 'latency_ms_p50', 'latency_ms_p99', 'homography_fraction')


def _case_runs(name: str, args, tracker_params: dict) -> dict:
    """args.case_runs runs of one camera-client case: every run, the ranges and the targets."""
    from dhc_ros.bench import camera_client

    runs = [camera_client.run_in_child(name, args.case_frames, 60, tracker_params, args.executor)
            for _ in range(args.case_runs)]
    return {
        'runs': runs,
        'range': _ranges(runs, _RANGED),
        'targets': {'cpu_percent_total': camera_client.CPU_TARGET[name], **camera_client.LATENCY_TARGET_MS,
                    'homography_fraction': camera_client.MIN_HOMOGRAPHY_FRACTION},
        'met': all(camera_client.met(name, r) for r in runs),
        **({'floor': _floor_runs(name, args)} if args.floor else {}),
    }


def _floor_runs(name: str, args) -> dict:
    """The case against the relays: the CPU of receiving and sending the same messages, no work."""
    from dhc_ros.bench import camera_client

    runs = [camera_client.run_in_child(name, args.case_frames, 60, None, args.executor, nodes='relay')
            for _ in range(args.case_runs)]
    return {'runs': runs, 'range': _ranges(runs, ('cpu_percent_total', 'homography_fraction'))}


def _ranges(runs: list[dict], keys) -> dict:
    """[min, max] over the runs of each figure named in keys."""
    return {k: [min(r[k] for r in runs), max(r[k] for r in runs)] for k in keys}


def run(args: argparse.Namespace) -> dict:
    """Run the loop, measure, return the figures."""
    import numpy as np
    import psutil
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Twist

    from dhc_ros.bench import camera_client
    from dhc_ros.msgs.diagnostic_status import status_fields
    from dhc_ros.system.closed_loop import ClosedLoop, LoopOptions

    if args.frames < 300:
        raise ValueError(f'--frames must be >= 300, got {args.frames}')
    cases = list(camera_client.CASES) if args.cases is None else args.cases
    unknown = sorted(set(cases) - set(camera_client.CASES))
    if unknown:
        raise ValueError(f'--cases: unknown {unknown}; known: {sorted(camera_client.CASES)}')
    if args.case_frames < 30:
        raise ValueError(f'--case-frames must be >= 30, got {args.case_frames}')
    if args.case_runs < 1:
        raise ValueError(f'--case-runs must be >= 1, got {args.case_runs}')
    tracker_params = _tracker_params(args.tracker_param)
    load_start = os.getloadavg()[0]
    frames: list[tuple[int, float, str]] = []  # (stamp ns, processing ms, state)
    cmd_ns: list[int] = []
    measuring = False

    def on_status(msg: DiagnosticArray) -> None:
        if measuring:
            f = status_fields(msg)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            frames.append((stamp, float(f.get('processing_ms', 'nan')), f.get('state', '')))

    def on_cmd(msg: Twist) -> None:
        cmd_ns.append(time.time_ns())

    opts = LoopOptions(t_max=args.warmup + args.frames / 30.0 + 30.0)
    with ClosedLoop(opts) as loop:
        loop.monitor.create_subscription(DiagnosticArray, 'tracker/status', on_status, 100)
        loop.monitor.create_subscription(Twist, 'cmd_vel', on_cmd, 100)
        if not loop.spin_until(lambda: loop.monitor.rec.tracker.get('state') == 'tracking', 30.0):
            raise RuntimeError(f'the tracker did not start tracking: {loop.monitor.rec.tracker}')
        loop.spin(args.warmup)
        procs = {name: psutil.Process(p.pid) for name, p in loop.procs.procs.items()}
        cpu0 = {n: p.cpu_times() for n, p in procs.items()}
        wall0 = time.monotonic()
        measuring = True
        if not loop.spin_until(lambda: len(frames) >= args.frames, args.frames / 30.0 * 3 + 10.0):
            raise RuntimeError(f'only {len(frames)} frames in the time allowed')
        measuring = False
        wall = time.monotonic() - wall0
        cpu = {n: round(100.0 * ((p.cpu_times().user - cpu0[n].user)
                                 + (p.cpu_times().system - cpu0[n].system)) / wall, 1)
               for n, p in procs.items()}
        loop.spin(0.2)  # the last commands
        dead = loop.dead()
    if dead:
        raise RuntimeError(f'processes died during the benchmark: {dead}')
    lat = camera_client.latencies_ms(frames, sorted(cmd_ns))
    if len(lat) < 0.9 * len(frames):
        raise RuntimeError(f'only {len(lat)} of {len(frames)} frames gave a command')
    lat = np.array(lat)
    # One process each: a Fast DDS profile is read at a process's first participant.
    measured = {name: _case_runs(name, args, tracker_params) for name in cases}
    return {
        'latency_ms_p50': round(float(np.percentile(lat, 50)), 2),
        'latency_ms_p99': round(float(np.percentile(lat, 99)), 2),
        'latency_ms_max': round(float(lat.max()), 2),
        'cpu_percent': cpu,
        'cpu_percent_total': round(sum(cpu.values()), 1),
        'frames': len(frames),
        'frames_with_command': int(len(lat)),
        'measured_s': round(wall, 2),
        'frame_rate_hz': round(len(frames) / wall, 2),
        'cases': measured,
        'loadavg': [round(load_start, 2), round(os.getloadavg()[0], 2)],
        'case_settings': {'executor': args.executor or 'events', 'tracker_params': tracker_params,
                          'frames': args.case_frames, 'runs': args.case_runs, 'floor': args.floor},
    }
