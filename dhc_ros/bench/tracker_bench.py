"""Per-frame time of the tracker's tracking and detection paths, and tracker_node's peak memory.

Times are medians at 640x480 on one core (cv2.setNumThreads(1)) over rendered views of the
paper's start-to-goal path: `tracking_ms` over the frames of a sequence that took the
tracking path (optical flow; the anchoring on the goal image every anchor_interval frames
included), `detection_ms` over frames processed after reset() (keypoints, matching, coarse
fit, anchoring). Wall-clock figures, with the thread's CPU time alongside (robust to other
load on the machine) and the time of ORB detection alone on the same frames (a yardstick of
the machine's speed at the moment). `peak_rss_mb` is the peak resident memory (VmHWM) of a tracker_node
child process fed the same images over DDS at the camera rate.

720p JPEG: the same path rendered at 1280x720 (camera_720p: the default calibration scaled by
2, rows cropped to 720), JPEG-encoded at quality 90 and fed to the TrackerPipeline as
sensor_msgs/CompressedImage: decoding (compressed_to_gray), the size checks, the downscaling
and the tracker are all timed. `tracking_720p_jpeg_ms` and `detection_720p_jpeg_ms` use
process_width 640 (the setting docs/tracker.md recommends for 720p), the `_native` figures
process at 1280x720. Beside them, the same frames through a per-frame detect-and-match
pipeline (bench/detect_match.py: ORB, ratio test, RANSAC on every frame, what find_object_2d
and h_vs do), decoding included: `peer_speed_ratio` is its time per frame over ours (goal >=
5), `h_error_ratio` our median ||H - H_true||_F over its own on the frames both estimated
(goal <= 1). `loadavg` is the 1-minute load average at the start and the end (this machine
is shared: a load above the core count slows every figure).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `dhc bench tracker`."""
    parser.add_argument('--photo', default=None, help='texture (default: the simulator default)')
    parser.add_argument('--camera', default='tum_freiburg1', help='camera calibration (scenario.CAMERAS)')
    parser.add_argument('--frames', type=int, default=300,
                        help='frames from start to goal in the tracking sequence (default 300)')
    parser.add_argument('--detections', type=int, default=40,
                        help='frames timed on the detection path (default 40)')
    parser.add_argument('--repeats', type=int, default=3, help='passes over the sequence (default 3)')
    parser.add_argument('--node-frames', type=int, default=150,
                        help='frames fed to the tracker_node child for its memory (0: skip; default 150)')
    parser.add_argument('--camera-rate', type=float, default=30.0,
                        help='rate of those frames, and of the paced tracking pass (Hz; default 30)')
    parser.add_argument('--hd-frames', type=int, default=150,
                        help='1280x720 JPEG frames from start to goal (0: skip; default 150)')
    parser.add_argument('--jpeg-quality', type=int, default=90, help='their JPEG quality (default 90)')


def camera_720p(base: str = 'tum_freiburg1'):
    """A 1280x720 camera: the 640x480 calibration scaled by 2 (image_scale's convention), rows cropped to 720.

    The horizontal field of view of the 640x480 camera, a 16:9 sensor: what a 720p USB camera
    or a driver's 720p mode looks like to the tracker.
    """
    from dhc_ros.core.image_scale import scale_intrinsics
    from dhc_ros.core.scenario import CAMERAS, CameraModel

    cam = CAMERAS[base]
    k = scale_intrinsics(cam.K, 2.0, 2.0)
    crop = (2 * cam.height - 720) / 2  # rows dropped at the top
    return CameraModel(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2] - crop), 1280, 720,
                       f'{base}_720p')


def _frames(photo: str | None, camera: str, n: int):
    import cv2
    import numpy as np

    from dhc_ros.core.render import DEFAULT_TEXTURE, PlaneRenderer, load_texture
    from dhc_ros.core.scenario import CAMERAS, Scenario

    if camera not in CAMERAS:
        raise ValueError(f'--camera must be one of {sorted(CAMERAS)}, got {camera!r}')
    sc = Scenario(camera=CAMERAS[camera])
    renderer = PlaneRenderer(sc, load_texture(photo or DEFAULT_TEXTURE))
    s = np.linspace(0.0, 1.0, n)[:, None]
    poses = (1 - s) * np.array(sc.start) + s * np.array(sc.goal)
    bgr = [renderer.render(p) for p in poses]
    gray = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in bgr]
    return sc, renderer.render(np.array(sc.goal)), bgr, gray


def _stats(values: list[float], name: str) -> dict:
    v = sorted(values)
    return {f'{name}_ms': round(statistics.median(v), 3),
            f'{name}_ms_p90': round(v[int(0.9 * (len(v) - 1))], 3),
            f'{name}_frames': len(v)}


def _paced_cpu_ms(tracker, frames, rate: float) -> list[float]:
    """Thread CPU time (ms) of each tracking-path frame when the frames come at `rate`, as a camera's do.

    Between two frames the thread sleeps, as tracker_node's worker does: what the previous frame
    left in the caches is then mostly gone (the development VM's figures in docs/performance.md:
    about twice the back-to-back time), and that is the cost a node pays at the camera rate. A
    frame that overruns its period is followed at once, without catching up by skipping.
    """
    tracker.reset()
    period, next_t, cpu = 1.0 / rate, time.perf_counter(), []
    for f in frames:
        next_t += period
        c0 = time.thread_time_ns()
        res = tracker.process(f)
        c1 = time.thread_time_ns()
        if res.path == 'track':
            cpu.append((c1 - c0) / 1e6)
        time.sleep(max(0.0, next_t - time.perf_counter()))
    return cpu


def _tracker_times(sc, goal_bgr, frames, detections: int, repeats: int, rate: float) -> dict:
    import cv2

    from dhc_ros.core.feature_tracker import Tracker

    cv2.setNumThreads(1)
    goal = cv2.cvtColor(goal_bgr, cv2.COLOR_BGR2GRAY)
    tracker = Tracker(goal, sc.camera.K)
    wall = {'track': [], 'detect': []}
    cpu = {'track': [], 'detect': []}
    paths, anchored, lost = [], 0, 0
    for f in frames[:20]:
        tracker.process(f)  # warm-up: caches, first-call costs
    for _ in range(repeats):
        tracker.reset()
        for f in frames:
            c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
            res = tracker.process(f)
            t1, c1 = time.perf_counter_ns(), time.thread_time_ns()
            paths.append(res.path)
            lost += res.state != 'tracking'
            if res.path == 'track':
                anchored += res.anchored
                wall['track'].append((t1 - t0) / 1e6)
                cpu['track'].append((c1 - c0) / 1e6)
    step = max(1, len(frames) // detections)
    for _ in range(repeats):
        for f in frames[::step][:detections]:
            tracker.reset()
            c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
            res = tracker.process(f)
            t1, c1 = time.perf_counter_ns(), time.thread_time_ns()
            if res.path == 'detect':
                wall['detect'].append((t1 - t0) / 1e6)
                cpu['detect'].append((c1 - c0) / 1e6)
    paced = _paced_cpu_ms(tracker, frames, rate)
    # The keypoint detector alone, as a yardstick of this machine's speed at the moment.
    orb = cv2.ORB_create(nfeatures=tracker.params.n_features)
    orb_ms = []
    for f in frames[::step][:detections]:
        t0 = time.perf_counter_ns()
        orb.detectAndCompute(f, None)
        orb_ms.append((time.perf_counter_ns() - t0) / 1e6)
    if not wall['track'] or not wall['detect'] or not paced:
        raise RuntimeError('the tracker took no tracking or no detection path: nothing to time')
    out = _stats(wall['track'], 'tracking')
    out.update(_stats(wall['detect'], 'detection'))
    out['tracking_cpu_ms'] = round(statistics.median(cpu['track']), 3)
    out['detection_cpu_ms'] = round(statistics.median(cpu['detect']), 3)
    out['ratio'] = round(out['detection_ms'] / out['tracking_ms'], 2)
    out['tracking_paced_cpu_ms'] = round(statistics.median(paced), 3)
    out['tracking_paced_cpu_percent'] = round(statistics.fmean(paced) * rate / 10.0, 2)
    out['paced_over_back_to_back'] = round(out['tracking_paced_cpu_ms'] / out['tracking_cpu_ms'], 2)
    out['track_path_fraction'] = round(paths.count('track') / len(paths), 3)
    out['anchored_fraction_of_track'] = round(anchored / max(1, paths.count('track')), 3)
    out['lost_frames'] = lost
    out['orb_detect_compute_ms'] = round(statistics.median(orb_ms), 3)
    return out


def _node_memory(sc, goal_bgr, frames, rate: float) -> dict:
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import CameraInfo, Image

    from dhc_ros.bench.peer import node_with_peer
    from dhc_ros.msgs.images import image_to_msg
    from dhc_ros.nodes.qos import LATCHED

    info = CameraInfo(width=sc.camera.width, height=sc.camera.height, distortion_model='plumb_bob')
    info.k = sc.camera.K.reshape(-1).tolist()
    msgs = [image_to_msg(f, 'bgr8', frame_id='camera_optical_frame') for f in frames]
    peak_kb = 0
    status = []
    with node_with_peer('dhc_ros.nodes.tracker_node', [], 'bench_tracker_peer') as (child, node, executor):
        node.create_subscription(DiagnosticArray, 'tracker/status', status.append, 10)
        img_pub = node.create_publisher(Image, 'camera/image_raw', qos_profile_sensor_data)
        info_pub = node.create_publisher(CameraInfo, 'camera/camera_info', qos_profile_sensor_data)
        goal_pub = node.create_publisher(Image, 'camera/goal_image', LATCHED)

        def hwm() -> int:
            with open(f'/proc/{child.pid}/status') as f:
                for line in f:
                    if line.startswith('VmHWM:'):
                        return int(line.split()[1])
            return 0

        goal_pub.publish(image_to_msg(goal_bgr, 'bgr8', frame_id='camera_optical_frame'))
        deadline = time.monotonic() + 30.0
        while img_pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            if child.poll() is not None:
                raise RuntimeError(f'tracker_node exited: {child.stderr.read().decode().strip()}')
            executor.spin_once(timeout_sec=0.05)
        if img_pub.get_subscription_count() == 0:
            raise RuntimeError('tracker_node did not subscribe within 30 s')
        executor.spin_once(timeout_sec=0.5)
        period = 1.0 / rate
        next_t = time.monotonic()
        for k, msg in enumerate(msgs):
            msg.header.stamp.sec, msg.header.stamp.nanosec = k // 1000, (k % 1000) * 1000
            info.header = msg.header
            info_pub.publish(info)
            img_pub.publish(msg)
            next_t += period
            while time.monotonic() < next_t:
                executor.spin_once(timeout_sec=max(0.0, next_t - time.monotonic()))
            peak_kb = max(peak_kb, hwm())
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        peak_kb = max(peak_kb, hwm())
    values = [{kv.key: kv.value for kv in s.status[0].values} for s in status if s.status]
    processed = [v for v in values if v.get('state') in ('tracking', 'lost')]
    # The node's own counters: frames it processed (a best-effort image the node was too busy
    # for, or that the transport lost, never reaches it) and frames it dropped.
    last = values[-1] if values else {}
    out = {'peak_rss_mb': round(peak_kb / 1024.0, 1), 'node_frames_sent': len(msgs),
           'node_frames_processed': int(last.get('frames', 0)),
           'node_frames_tracking': int(last.get('frames_tracking', 0)),
           'node_frames_dropped': int(last.get('dropped', 0)),
           'node_status_received': len(processed)}
    if processed:
        out['node_processing_ms'] = round(statistics.median(float(v['processing_ms']) for v in processed), 3)
    return out


def _jpeg_message(img, quality: int):
    """The image as the CompressedImage the pipeline takes (the fields it reads), JPEG at quality."""
    from types import SimpleNamespace

    import cv2

    ok, buf = cv2.imencode('.jpg', img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError('JPEG encoding failed')
    return SimpleNamespace(header=None, format='bgr8; jpeg compressed bgr8', data=buf.tobytes())


def _hd_sequence(photo: str | None, n: int, quality: int):
    """The 720p camera, the JPEG goal image (decoded), n JPEG frames start to goal and their true H."""
    import dataclasses

    import numpy as np

    from dhc_ros.core.homography import euclidean_homography
    from dhc_ros.core.render import DEFAULT_TEXTURE, PlaneRenderer, load_texture
    from dhc_ros.core.scenario import Scenario
    from dhc_ros.msgs.images import compressed_to_gray

    cam = camera_720p()
    sc = dataclasses.replace(Scenario(), camera=cam)
    renderer = PlaneRenderer(sc, load_texture(photo or DEFAULT_TEXTURE))
    s = np.linspace(0.0, 1.0, n)[:, None]
    poses = (1 - s) * np.array(sc.start) + s * np.array(sc.goal)
    truth = [euclidean_homography(sc.goal, p, sc.plane) for p in poses]
    msgs = [_jpeg_message(renderer.render(p), quality) for p in poses]
    goal = compressed_to_gray(_jpeg_message(renderer.render(np.array(sc.goal)), quality))
    return cam, goal, msgs, truth


def _decode_ms(msgs: list) -> float:
    """Median time of compressed_to_gray alone, over about 40 of the frames."""
    from dhc_ros.msgs.images import compressed_to_gray

    decode_ms = []
    for m in msgs[::max(1, len(msgs) // 40)]:
        t0 = time.perf_counter_ns()
        compressed_to_gray(m)
        decode_ms.append((time.perf_counter_ns() - t0) / 1e6)
    return round(statistics.median(decode_ms), 3)


def _pipeline_720p(cam, goal, process_width: int, msgs: list):
    """A TrackerPipeline at process_width (0: native) with the goal image, warmed up."""
    from dhc_ros.behavior.tracker_pipeline import CameraIntrinsics, TrackerPipeline
    from dhc_ros.params.tracker_params import TABLE, TrackerSettings

    params = TABLE.resolve({'process_width': process_width})
    pipe = TrackerPipeline(TrackerSettings.from_parameters(params))
    pipe.set_camera(CameraIntrinsics.from_matrix(cam.K, cam.width, cam.height))
    if pipe.set_goal(goal, 'bench'):
        raise RuntimeError('the 720p goal image was refused')
    for m in msgs[:10]:
        pipe.on_image(m)  # warm-up
    return pipe


def _pipeline_sequence(pipe, msgs: list, truth: list, repeats: int):
    """Repeated passes over the sequence after a reset: per-frame times, and ||H - H_true||_F of the first.

    Returns (every frame's ms, tracking-path ms, their CPU ms, {frame: H error}, frames not tracking).
    """
    import numpy as np

    track, track_cpu, seq, errors, lost = [], [], [], {}, 0
    for r in range(repeats):
        pipe.tracker.reset()
        for i, m in enumerate(msgs):
            c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
            res = pipe.on_image(m).result
            t1, c1 = time.perf_counter_ns(), time.thread_time_ns()
            dt = (t1 - t0) / 1e6
            seq.append(dt)
            lost += res is None or res.state != 'tracking'
            if res is not None and res.path == 'track':
                track.append(dt)
                track_cpu.append((c1 - c0) / 1e6)
            if r == 0 and res is not None and res.H is not None:
                errors[i] = float(np.linalg.norm(res.H - truth[i]))
    return seq, track, track_cpu, errors, lost


def _pipeline_detections(pipe, msgs: list, detections: int, repeats: int) -> list:
    """Times (ms) of the frames that took the detection path, each processed right after reset()."""
    detect = []
    step = max(1, len(msgs) // detections)
    for _ in range(repeats):
        for m in msgs[::step][:detections]:
            pipe.tracker.reset()
            t0 = time.perf_counter_ns()
            res = pipe.on_image(m).result
            dt = (time.perf_counter_ns() - t0) / 1e6
            if res is not None and res.path == 'detect':
                detect.append(dt)
    return detect


def _ours_720p(cam, goal, msgs: list, truth: list, process_width: int, tag: str, detections: int,
               repeats: int, out: dict) -> dict:
    """Our pipeline's 720p figures into out (keys tagged with tag); returns {frame: H error}."""
    pipe = _pipeline_720p(cam, goal, process_width, msgs)
    seq, track, track_cpu, errors, lost = _pipeline_sequence(pipe, msgs, truth, repeats)
    detect = _pipeline_detections(pipe, msgs, detections, repeats)
    if not track or not detect:
        raise RuntimeError(f'720p ({tag}): no tracking or no detection path to time')
    out.update(_stats(track, f'tracking_720p_jpeg{tag}'))
    out[f'tracking_720p_jpeg{tag}_cpu_ms'] = round(statistics.median(track_cpu), 3)
    out.update(_stats(detect, f'detection_720p_jpeg{tag}'))
    out[f'lost_720p{tag}'] = lost
    # Every frame of the sequence, whichever path it took: what the peer is compared with.
    out.update(_stats(seq, f'per_frame_720p_jpeg{tag}'))
    out[f'per_frame_720p_jpeg{tag}_ms_mean'] = round(statistics.mean(seq), 3)
    return errors


def _peer_720p(cam, goal, msgs: list, truth: list, repeats: int):
    """The detect-and-match peer over the sequence, decoding included.

    Returns (ms per frame, CPU ms per frame, {frame: ||H - H_true||_F} of the first pass).
    """
    import numpy as np

    from dhc_ros.bench.detect_match import DetectMatchPeer
    from dhc_ros.msgs.images import compressed_to_gray

    peer = DetectMatchPeer(goal, cam.K)
    peer_ms, peer_cpu, peer_by_frame = [], [], {}
    for r in range(repeats):
        for i, m in enumerate(msgs):
            c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
            h = peer.process(compressed_to_gray(m))
            t1, c1 = time.perf_counter_ns(), time.thread_time_ns()
            peer_ms.append((t1 - t0) / 1e6)
            peer_cpu.append((c1 - c0) / 1e6)
            if r == 0 and h is not None:
                peer_by_frame[i] = float(np.linalg.norm(h - truth[i]))
    return peer_ms, peer_cpu, peer_by_frame


def _compare_with_peer(out: dict, peer_ms: list, peer_cpu: list, peer_by_frame: dict,
                       ours_by_frame: dict) -> None:
    """The peer's figures and the ratios ours / peer, into out."""
    both = sorted(set(peer_by_frame) & set(ours_by_frame))
    out.update(_stats(peer_ms, 'peer_720p_jpeg'))
    out['peer_720p_jpeg_ms_mean'] = round(statistics.mean(peer_ms), 3)
    out['peer_720p_jpeg_cpu_ms'] = round(statistics.median(peer_cpu), 3)
    out['peer_frames_with_h'] = len(peer_by_frame)
    out['ours_frames_with_h'] = len(ours_by_frame)
    if both:
        e_ours = statistics.median(ours_by_frame[i] for i in both)
        e_peer = statistics.median(peer_by_frame[i] for i in both)
        out['h_error_720p_median'] = round(e_ours, 5)
        out['peer_h_error_720p_median'] = round(e_peer, 5)
        out['h_error_ratio'] = round(e_ours / e_peer, 3) if e_peer > 0 else None
    # Medians per frame over the same sequence (ours: mostly the tracking path, with its
    # anchorings and the first detection); the means are beside them.
    out['peer_speed_ratio'] = round(out['peer_720p_jpeg_ms'] / out['per_frame_720p_jpeg_ms'], 2)
    out['peer_speed_ratio_of_means'] = round(out['peer_720p_jpeg_ms_mean']
                                             / out['per_frame_720p_jpeg_ms_mean'], 2)


def _hd_jpeg(photo: str | None, n: int, quality: int, detections: int, repeats: int) -> dict:
    """720p JPEG frames through our pipeline (tracking and detection paths) and through the peer."""
    import cv2
    import numpy as np

    cv2.setNumThreads(1)
    cam, goal, msgs, truth = _hd_sequence(photo, n, quality)
    out: dict = {'hd_frames': n, 'jpeg_quality': quality,
                 'jpeg_kb': round(float(np.mean([len(m.data) for m in msgs])) / 1024, 1)}
    out['decode_720p_jpeg_ms'] = _decode_ms(msgs)
    ours_errors = _ours_720p(cam, goal, msgs, truth, 640, '', detections, repeats, out)
    _ours_720p(cam, goal, msgs, truth, 0, '_native', detections, repeats, out)
    peer_ms, peer_cpu, peer_by_frame = _peer_720p(cam, goal, msgs, truth, repeats)
    _compare_with_peer(out, peer_ms, peer_cpu, peer_by_frame, ours_errors)
    return out


def run(args: argparse.Namespace) -> dict:
    """Time both paths in this process, then measure tracker_node as a child process."""
    if args.frames < 2 or args.detections < 1 or args.repeats < 1 or args.node_frames < 0 \
            or args.camera_rate <= 0 or not (args.hd_frames == 0 or args.hd_frames >= 2) \
            or not 1 <= args.jpeg_quality <= 100:
        raise ValueError('--frames >= 2, --detections, --repeats >= 1, --node-frames >= 0, '
                         '--camera-rate > 0, --hd-frames 0 or >= 2 and --jpeg-quality 1..100 are required')
    load_start = os.getloadavg()[0]
    sc, goal_bgr, bgr, gray = _frames(args.photo, args.camera, args.frames)
    figures = _tracker_times(sc, goal_bgr, gray, args.detections, args.repeats, args.camera_rate)
    if args.node_frames:
        step = max(1, len(bgr) // args.node_frames)
        figures.update(_node_memory(sc, goal_bgr, bgr[::step][:args.node_frames], args.camera_rate))
    if args.hd_frames:
        figures.update(_hd_jpeg(args.photo, args.hd_frames, args.jpeg_quality, args.detections,
                                args.repeats))
    figures['loadavg'] = [round(load_start, 2), round(os.getloadavg()[0], 2)]
    figures['image_size'] = f'{sc.camera.width}x{sc.camera.height}'
    figures['what'] = ' '.join(__doc__.split('\n\n', 1)[1].split())
    figures['targets'] = {'tracking_ms': 5.0, 'detection_ms': 15.0, 'peak_rss_mb': 300.0,
                          'tracking_720p_jpeg_ms': 6.0, 'detection_720p_jpeg_ms': 30.0,
                          'peer_speed_ratio_min': 5.0, 'h_error_ratio_max': 1.0}
    return figures
