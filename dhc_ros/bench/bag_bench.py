"""Throughput of `dhc bag process` on a 30 Hz 640x480 bag, in frames/s and as a multiple of real time.

The bag is made without DDS from the simulator core (bag.synth: bgr8 frames along the paper's
analytic closed-loop path, with camera_info and the latched goal image, as sim_node publishes
them). The run is pinned to one core with OpenCV on one thread, after a warm-up run on a short
bag (imports, first-call costs), and times process_bag as `dhc bag process` calls it: reading,
decoding, tracker and controller, results bag, CSV and plots. Wall-clock figures, with the
process CPU time alongside (robust to other load on the machine); `tracker_ms`
(`tracker_cpu_ms`) is the time inside Tracker.process per frame, `other_ms` (`other_cpu_ms`)
everything else per frame, of which `plots_s`, `open_s` and `close_s` are one-off times: the
PNG plot, opening the bag and closing the results bag.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import os
import tempfile
import time
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `dhc bench bag`."""
    parser.add_argument('--seconds', type=float, default=10.0, help='length of the bag (default 10 s)')
    parser.add_argument('--rate', type=float, default=30.0, help='camera rate of the bag (default 30 Hz)')
    parser.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap', help='bag storage')
    parser.add_argument('--keep', metavar='DIR', help='keep the bag and the results in DIR')


@contextlib.contextmanager
def _timed(owner, name: str, store: dict, key: str):
    """owner.name replaced, for the block, by a wrapper adding its wall time to store[key]."""
    original = getattr(owner, name)

    @functools.wraps(original)
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            store[key] += time.perf_counter() - t0

    setattr(owner, name, wrapper)
    try:
        yield
    finally:
        setattr(owner, name, original)


def _pin_one_core() -> int | None:
    try:
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return cpu
    except (AttributeError, OSError):
        return None


def run(args: argparse.Namespace) -> dict:
    """Make the bag, process it on one core, return the figures."""
    import cv2

    from dhc_ros.bag import offline as bag_process
    from dhc_ros.bag import storage
    from dhc_ros.bag.offline import ProcessOptions, process_bag
    from dhc_ros.bag.synth import write_sim_bag
    from dhc_ros.core import feature_tracker

    if not (args.seconds > 0 and args.rate > 0):
        raise ValueError('--seconds and --rate must be > 0')
    cpu = _pin_one_core()
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory(prefix='dhc-bench-bag-') as tmp:
        work = Path(args.keep) if args.keep else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        t = time.perf_counter()
        bag = write_sim_bag(work / 'bench_bag', args.seconds, args.rate, storage=args.storage)
        make_s = time.perf_counter() - t
        warm = write_sim_bag(work / 'warmup_bag', 0.5, args.rate, storage=args.storage)
        process_bag(warm['path'], work / 'warmup_out')

        spent = {'wall': 0.0, 'cpu': 0.0, 'calls': 0}
        original = feature_tracker.Tracker.process

        def timed(self, gray):
            c0, t0 = time.thread_time(), time.perf_counter()
            try:
                return original(self, gray)
            finally:
                spent['wall'] += time.perf_counter() - t0
                spent['cpu'] += time.thread_time() - c0
                spent['calls'] += 1

        # The one-off costs: the plot, opening the bag (rosbags parses metadata.yaml), closing
        # the results bag (rosbags writes its metadata).
        once = {'plots': 0.0, 'open': 0.0, 'close': 0.0}
        with contextlib.ExitStack() as stack:
            feature_tracker.Tracker.process = timed
            stack.callback(setattr, feature_tracker.Tracker, 'process', original)
            stack.enter_context(_timed(bag_process, '_plots', once, 'plots'))
            stack.enter_context(_timed(storage.BagReader, '__init__', once, 'open'))
            stack.enter_context(_timed(storage.BagWriter, 'close', once, 'close'))
            c0, t0 = time.process_time(), time.perf_counter()
            result = process_bag(bag['path'], work / 'bench_out', ProcessOptions(storage=args.storage))
            wall, cpu_s = time.perf_counter() - t0, time.process_time() - c0
        size = sum(f.stat().st_size for f in Path(bag['path']).iterdir())
    frames = result['frames']
    duration = frames / args.rate
    return {
        'process_fps': round(frames / wall, 2),
        'realtime_factor': round(duration / wall, 3),
        'process_fps_cpu': round(frames / cpu_s, 2),
        'realtime_factor_cpu': round(duration / cpu_s, 3),
        'tracker_ms': round(spent['wall'] / max(spent['calls'], 1) * 1e3, 3),
        'other_ms': round((wall - spent['wall']) / frames * 1e3, 3),
        'plots_s': round(once['plots'], 3),
        'open_s': round(once['open'], 3),
        'close_s': round(once['close'], 3),
        'tracker_cpu_ms': round(spent['cpu'] / max(spent['calls'], 1) * 1e3, 3),
        'other_cpu_ms': round((cpu_s - spent['cpu']) / frames * 1e3, 3),
        'frames': frames,
        'tracked': result['tracked'],
        'bag_seconds': round(duration, 3),
        'bag_mb': round(size / 2**20, 1),
        'wall_s': round(wall, 3),
        'cpu_s': round(cpu_s, 3),
        'make_bag_s': round(make_s, 2),
        'image': '640x480 bgr8',
        'camera_rate_hz': args.rate,
        'storage': args.storage,
        'pinned_cpu': cpu,
        'opencv_threads': cv2.getNumThreads(),
        'target_realtime_factor': 10.0,
    }
