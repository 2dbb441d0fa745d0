"""`dhc bag process`: tracker and controller run offline on the images of a bag (no DDS).

The offline path calls the code the nodes call, in the order the nodes would: the bag's
messages are read in receive order; camera_info and goal images update the state as in
tracker_node's callbacks, and each image goes through conversions.msg_to_gray, the same
size checks and the same core.tracking.Tracker instance, frame after frame, so that its
state (tracks from the previous frame, re-anchoring, re-detection) evolves as it did live.
Each homography then goes through controller_node's data path: msg_to_homography,
check_homography, GoalDetector, direct_command; between messages the node's watchdog is
replayed on the recorded clock (zero velocity at `rate` Hz while no valid homography is
younger than `timeout`).

Parameters are the nodes' own: their declared defaults, overridden by ROS parameter files
(`node_name: ros__parameters: ...`, the format of config/*.yaml; '/**' applies to both), with
the type and range checks rclpy applies, then the nodes' own validation (from_parameters).

Outputs (in DIR, which appears only when complete):
- results/: a rosbag2 bag with `homography`, `tracker/status`, `cmd_vel` and `goal_reached`,
  stamped with the receive time of the image (or of the watchdog tick) they answer;
- results.csv: one row per frame and per watchdog tick with the tracker's figures, H, and
  the command;
- plots.png: ||H - I||_F, the commands and the inlier count over time (matplotlib, Agg);
- summary.json: counts and the parameters used.
Everything is a function of the bag and the parameters: no wall-clock time goes into the
outputs, and the robust fit is seeded per frame.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dhc_ros.bag.cdr import image_from_cdr
from dhc_ros.bag.storage import (
    BagError,
    BagReader,
    BagWriter,
    atomic_output_dir,
    normalize_topic,
    typestore,
)

__all__ = ['ControllerReplay', 'ProcessOptions', 'load_parameter_files', 'node_parameters',
           'process_bag']

IMAGE_TYPE = 'sensor_msgs/msg/Image'
CAMERA_INFO_TYPE = 'sensor_msgs/msg/CameraInfo'
TRACKER_NODE = 'tracker_node'
CONTROLLER_NODE = 'controller_node'
PLOT_FILE = 'plots.png'


@dataclass(frozen=True)
class ProcessOptions:
    """What to process and how.

    Attributes:
        image_topic: camera images (sensor_msgs/Image).
        camera_info_topic: calibration (sensor_msgs/CameraInfo); optional in the bag.
        goal_topic: goal image (sensor_msgs/Image), used when the tracker's goal_source is
            'topic' and no goal_image_file is given.
        params_files: ROS parameter YAML files, applied in order.
        goal_image_file: goal image file; replaces the recorded goal image.
        camera_info_file: camera calibration YAML (camera_calibration format); replaces the
            recorded camera_info.
        storage: results bag storage, 'mcap' or 'sqlite3'.
        plots: write the PNG plots.
    """

    image_topic: str = '/camera/image_raw'
    camera_info_topic: str = '/camera/camera_info'
    goal_topic: str = '/camera/goal_image'
    params_files: tuple[str, ...] = ()
    goal_image_file: str | None = None
    camera_info_file: str | None = None
    storage: str = 'mcap'
    plots: bool = True


# --- parameters -------------------------------------------------------------------------------

class _DeclarationRecorder:
    """Stands in for a Node while a node class declares its parameters; keeps the declarations.

    The nodes declare their parameters (defaults, ranges) in `_declare_parameters`; running it
    against this object gives exactly the node's defaults and descriptors without creating a
    node (which would need DDS).
    """

    def __init__(self):
        self.declared: dict[str, tuple[object, object]] = {}

    def declare_parameter(self, name, value=None, descriptor=None, ignore_override=False):
        self.declared[name] = (value, descriptor)


def node_declarations(node_class) -> dict[str, tuple[object, object]]:
    """Parameter name -> (default, ParameterDescriptor) as node_class declares them."""
    rec = _DeclarationRecorder()
    node_class._declare_parameters(rec)
    return rec.declared


def load_parameter_files(paths) -> dict[str, dict]:
    """Node name -> {parameter: value} from ROS parameter files, later files overriding.

    Nested mappings under ros__parameters become dotted names, as rclpy reads them. Node names
    are taken without a leading '/'; '/**' is kept as '**'.

    Raises:
        BagError: naming the file, if it is missing, not YAML, or not in the ROS format.
    """
    import yaml

    out: dict[str, dict] = {}
    for path in paths:
        p = Path(path)
        if not p.is_file():
            raise BagError(f'parameter file {p} does not exist')
        try:
            doc = yaml.safe_load(p.read_text())
        except (yaml.YAMLError, UnicodeDecodeError) as exc:
            raise BagError(f'parameter file {p} is not valid YAML: {exc}') from exc
        if not isinstance(doc, dict) or not doc:
            raise BagError(f'parameter file {p} is not a ROS parameter file '
                           '(expected node_name: ros__parameters: ...)')
        for node, body in doc.items():
            if not isinstance(body, dict) or not isinstance(body.get('ros__parameters'), dict):
                raise BagError(f'parameter file {p}: {node!r} has no ros__parameters mapping')
            flat: dict = {}
            _flatten(body['ros__parameters'], '', flat)
            out.setdefault(str(node).lstrip('/'), {}).update(flat)
    return out


def _flatten(d: dict, prefix: str, out: dict) -> None:
    for k, v in d.items():
        if isinstance(v, dict):
            _flatten(v, f'{prefix}{k}.', out)
        else:
            out[f'{prefix}{k}'] = v


def _type_name(v) -> str:
    if isinstance(v, bool):
        return 'bool'
    if isinstance(v, int):
        return 'integer'
    if isinstance(v, float):
        return 'double'
    if isinstance(v, str):
        return 'string'
    if isinstance(v, (list, tuple)):
        kinds = {_type_name(x) for x in v}
        return f'{kinds.pop()} array' if len(kinds) == 1 else ('empty array' if not v else 'mixed array')
    return type(v).__name__


def _check_value(node: str, name: str, value, default, descriptor) -> None:
    """The type and range checks rclpy applies to a parameter override, as BagError."""
    want, got = _type_name(default), _type_name(value)
    if want != got and not (got == 'empty array' and want.endswith('array')):
        hint = ' (YAML doubles need a decimal point, e.g. 1.0)' if want.startswith('double') else ''
        raise BagError(f'{node}: parameter {name} must be {want}, got {got} {value!r}{hint}')
    if descriptor is None:
        return
    for rng in list(descriptor.floating_point_range) + list(descriptor.integer_range):
        if not rng.from_value <= value <= rng.to_value:
            raise BagError(f'{node}: parameter {name} = {value!r} is outside '
                           f'[{rng.from_value}, {rng.to_value}]')


def node_parameters(node_class, node_name: str, files: dict[str, dict]) -> tuple[dict, list[str]]:
    """The node's parameter values: declared defaults overridden by the files' values.

    Returns:
        (name -> value, warnings about parameters the node does not declare).

    Raises:
        BagError: a value of the wrong type or out of its declared range.
    """
    declared = node_declarations(node_class)
    values = {k: v for k, (v, _d) in declared.items()}
    warnings = []
    for section in ('**', node_name):
        for name, value in files.get(section, {}).items():
            if name not in declared:
                if section == node_name:
                    warnings.append(f'{node_name}: unknown parameter {name} (ignored, as the node would)')
                continue
            default, desc = declared[name]
            _check_value(node_name, name, value, default, desc)
            values[name] = value
    return values, warnings


# --- the controller node's data path on the recorded clock ----------------------------------

class ControllerReplay:
    """controller_node's data path (core.supervisor.CommandSupervisor) on the recorded clock.

    The node calls the same supervisor from its homography callback and its watchdog timer;
    here the watchdog ticks every 1/rate s of recorded time from t0_ns. Outputs are
    (t_ns, Command, goal_reached, source) with source 'homography' or 'watchdog'.
    """

    def __init__(self, settings, t0_ns: int):
        from dhc_ros.core.supervisor import CommandSupervisor

        self.s = settings
        self._sup = CommandSupervisor(settings)
        self.counts = self._sup.counts
        self.drop_reasons = self._sup.drop_reasons
        self._period_ns = int(1e9 / settings.rate)
        self._next_tick = int(t0_ns)

    def advance(self, t_ns: int) -> list[tuple]:
        """Watchdog ticks up to and including t_ns."""
        out = []
        while self._next_tick <= t_ns:
            now = self._next_tick
            self._next_tick += self._period_ns
            tick = self._sup.on_tick(now)
            if tick is not None:
                out.append((now, tick[0], False, 'watchdog'))
        return out

    def on_homography(self, msg, t_ns: int) -> tuple[tuple | None, str | None]:
        """One homography message: (output or None, drop reason or None)."""
        from dhc_ros.conversions import msg_to_homography

        try:
            h = msg_to_homography(msg)
        except ValueError as exc:
            return None, self._sup.on_invalid(str(exc)).dropped
        up = self._sup.on_homography(h, t_ns)
        if up.command is None:
            return None, up.dropped
        return (t_ns, up.command, up.goal_reached, 'homography'), None


def _read_goal_file(path: str) -> np.ndarray:
    """The goal image file as tracker_node reads it (OpenCV, grayscale)."""
    import cv2

    p = Path(path)
    if not p.is_file():
        raise BagError(f'goal image file {p} does not exist')
    img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise BagError(f'goal image file {p} cannot be read as an image')
    return img


def read_camera_info_file(path: str):
    """Intrinsics K (3, 3) and size (width, height) from a camera_calibration YAML file.

    Raises:
        BagError: naming the file and the field, if the file is missing or malformed.
    """
    import yaml

    p = Path(path)
    if not p.is_file():
        raise BagError(f'camera info file {p} does not exist')
    try:
        doc = yaml.safe_load(p.read_text())
        k = np.asarray(doc['camera_matrix']['data'], dtype=float)
        width, height = int(doc['image_width']), int(doc['image_height'])
    except (yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise BagError(f'camera info file {p} is not a camera calibration file (needs image_width, '
                       f'image_height and camera_matrix.data): {exc}') from exc
    if k.size != 9 or not np.all(np.isfinite(k)):
        raise BagError(f'camera info file {p}: camera_matrix.data must hold 9 finite numbers')
    k = k.reshape(3, 3)
    if k[0, 0] <= 0 or k[1, 1] <= 0 or not np.allclose(k[2], [0, 0, 1]):
        raise BagError(f'camera info file {p}: camera_matrix is not a pinhole matrix with fx, fy > 0')
    return k, width, height


def _pick_image_topic(bag: BagReader, opts: ProcessOptions) -> str:
    want = normalize_topic(opts.image_topic)
    images = [t for t in bag.topics_of_type(IMAGE_TYPE) if t != normalize_topic(opts.goal_topic)]
    if want in bag.topics:
        if bag.topics[want].msgtype != IMAGE_TYPE:
            raise BagError(f'{bag.path}: {want} has type {bag.topics[want].msgtype}, not {IMAGE_TYPE}')
        return want
    if not images:
        raise BagError(f'{bag.path} has no image topic ({IMAGE_TYPE}) to process'
                       f'{"" if not bag.topics else " (topics: " + ", ".join(sorted(bag.topics)) + ")"}')
    if len(images) == 1 and opts.image_topic == ProcessOptions.image_topic:
        return images[0]
    raise BagError(f'{bag.path}: no image topic {want}; image topics in the bag: {", ".join(images)} '
                   '(choose one with --image-topic)')


# --- outputs ------------------------------------------------------------------------------------

CSV_FIELDS = [
    'event', 'time_s', 'stamp', 'frame', 'state', 'gate', 'reason', 'path', 'inliers',
    'correspondences', 'inlier_ratio', 'rms_px', 'condition', 'planar_residual', 'h_error',
    'h00', 'h01', 'h02', 'h10', 'h11', 'h12', 'h20', 'h21', 'h22', 'controller', 'vx', 'vy',
    'wz', 'solution', 'saturated', 'goal_reached',
]


def _g(x) -> str:
    """Exact text of a float (shortest repr that round-trips)."""
    return '' if x is None else repr(float(x))


def _qos(reliable: bool = True, latched: bool = False, depth: int = 10):
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    inf = QosTime(9223372036, 854775807)
    return Qos(QosHistory.KEEP_LAST, depth,
               QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
               inf, inf, QosLiveliness.AUTOMATIC, inf, False)


class _Encoder:
    """The results' messages as CDR, built as rosbags messages.

    Serialized by rosbags (zeroed alignment padding: the same content always gives the same
    bytes; rclpy's serializer leaves padding bytes uninitialized) and without a round trip
    through rclpy's C structures, which cost more than the messages themselves.
    """

    def __init__(self):
        self.ts = typestore()
        self.T = self.ts.types

    def _time(self, sec: int, nanosec: int):
        return self.T['builtin_interfaces/msg/Time'](sec=int(sec), nanosec=int(nanosec))

    def homography(self, msg) -> bytes:
        """CDR of the Float64MultiArray that conversions.homography_to_msg built."""
        t = self.T
        dims = [t['std_msgs/msg/MultiArrayDimension'](label=d.label, size=int(d.size), stride=int(d.stride))
                for d in msg.layout.dim]
        out = t['std_msgs/msg/Float64MultiArray'](
            layout=t['std_msgs/msg/MultiArrayLayout'](dim=dims, data_offset=int(msg.layout.data_offset)),
            data=np.asarray(msg.data, dtype=np.float64))
        return bytes(self.ts.serialize_cdr(out, 'std_msgs/msg/Float64MultiArray'))

    def status(self, header, result, frames: int, frames_tracking: int, dropped: dict) -> bytes:
        """tracker/status as tracker_node fills it, without its wall-clock timing fields."""
        t = self.T
        status_cls = t['diagnostic_msgs/msg/DiagnosticStatus']
        level = status_cls.OK if result.state == 'tracking' else status_cls.WARN
        message = {'tracking': 'tracking', 'no_goal': 'no goal image'}.get(
            result.state, f'lost: {result.gate}: {result.reason}')
        kv = {
            'state': result.state, 'gate': result.gate or '', 'reason': result.reason,
            'path': result.path, 'anchored': str(bool(getattr(result, 'anchored', False))).lower(),
            'inliers': result.n_inliers, 'correspondences': result.n_points,
            'inlier_ratio': f'{result.inlier_ratio:.4f}', 'rms_px': f'{result.rms:.4f}',
            'condition': f'{result.condition:.4g}', 'planar_residual': f'{result.planar_residual:.5f}',
            'frames': frames, 'frames_tracking': frames_tracking, 'dropped': sum(dropped.values()),
        }
        kv.update({f'dropped_{k}': v for k, v in dropped.items()})
        keyvalue = t['diagnostic_msgs/msg/KeyValue']
        st = status_cls(level=level, name='tracker_node', message=message,
                        hardware_id=str(header.frame_id) or 'camera',
                        values=[keyvalue(key=k, value=str(v)) for k, v in kv.items()])
        arr = t['diagnostic_msgs/msg/DiagnosticArray'](
            header=t['std_msgs/msg/Header'](stamp=self._time(header.stamp.sec, header.stamp.nanosec),
                                            frame_id=str(header.frame_id)),
            status=[st])
        return bytes(self.ts.serialize_cdr(arr, 'diagnostic_msgs/msg/DiagnosticArray'))

    def twist(self, cmd, stamped: bool, t_ns: int, frame_id: str) -> bytes:
        """cmd_vel as controller_node publishes it (TwistStamped stamped with the event time)."""
        t = self.T
        vec = t['geometry_msgs/msg/Vector3']
        twist = t['geometry_msgs/msg/Twist'](linear=vec(x=float(cmd.vx), y=float(cmd.vy), z=0.0),
                                             angular=vec(x=0.0, y=0.0, z=float(cmd.wz)))
        if not stamped:
            return bytes(self.ts.serialize_cdr(twist, 'geometry_msgs/msg/Twist'))
        out = t['geometry_msgs/msg/TwistStamped'](
            header=t['std_msgs/msg/Header'](stamp=self._time(*divmod(int(t_ns), 10**9)), frame_id=frame_id),
            twist=twist)
        return bytes(self.ts.serialize_cdr(out, 'geometry_msgs/msg/TwistStamped'))

    def boolean(self, value: bool) -> bytes:
        """std_msgs/Bool."""
        msg = self.T['std_msgs/msg/Bool'](data=bool(value))
        return bytes(self.ts.serialize_cdr(msg, 'std_msgs/msg/Bool'))


def _plots(rows: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    frames = [r for r in rows if r['event'] == 'frame']
    with_h = [r for r in frames if r['h_error'] != '']
    cmds = [r for r in rows if r['vx'] != '']
    meta = {'Software': None}  # no version string: the same input gives the same bytes
    # zlib level 1: the default level spends about 10 ms more to save a few kB.
    png = {'compress_level': 1}

    # One figure, its five panels on one time axis: a drop in inliers lines up with the error
    # and the commands it caused. Fixed margins and a title at a fixed height (y=1: where
    # matplotlib puts it when nothing is drawn above the axes), because tight_layout and the
    # automatic title position measure every tick label first, most of the plotting time.
    fig, axes = plt.subplots(5, 1, figsize=(8, 10), sharex=True)
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.05, top=0.96, hspace=0.12)
    axes[0].plot([float(r['time_s']) for r in with_h], [float(r['h_error']) for r in with_h], '.-', ms=3)
    axes[0].set_ylabel('||H - I||_F')
    axes[0].set_title('homography error (tracked frames), commands (cmd_vel), inliers per frame', y=1.0)
    t = [float(r['time_s']) for r in cmds]
    for ax, key, label in zip(axes[1:4], ('vx', 'vy', 'wz'), ('vx (m/s)', 'vy (m/s)', 'wz (rad/s)'),
                              strict=True):
        ax.step(t, [float(r[key]) for r in cmds], where='post')
        ax.set_ylabel(label)
    axes[4].plot([float(r['time_s']) for r in frames], [int(r['inliers'] or 0) for r in frames], '.-', ms=3)
    axes[4].set_ylabel('inliers')
    axes[4].set_xlabel('time (s)')
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.savefig(out / PLOT_FILE, dpi=100, metadata=meta, pil_kwargs=png)
    plt.close(fig)


# --- the pipeline ---------------------------------------------------------------------------------

def process_bag(bag_path, out, opts: ProcessOptions | None = None) -> dict:
    """Run the tracker and the controller on the images of a bag; write DIR `out`.

    Returns:
        A summary: frames, tracked, dropped, commands, seconds (wall time), fps.

    Raises:
        BagError: bad input (missing path, not a bag, corrupt, no image topic, unknown type,
            bad parameter or calibration files), with nothing left in `out`.
    """
    enc = _Encoder()

    from dhc_ros.conversions import ImageError, homography_to_msg, msg_to_gray
    from dhc_ros.core.control import homography_error
    from dhc_ros.core.homography import intrinsics_matrix
    from dhc_ros.core.tracking import Tracker
    from dhc_ros.nodes.controller_node import ControllerNode, NodeSettings
    from dhc_ros.nodes.tracker_node import TrackerNode, TrackerSettings, _camera_info

    opts = opts or ProcessOptions()
    files = load_parameter_files(opts.params_files)
    tparams, warnings = node_parameters(TrackerNode, TRACKER_NODE, files)
    cparams, cwarn = node_parameters(ControllerNode, CONTROLLER_NODE, files)
    warnings += cwarn
    try:
        tset = TrackerSettings.from_parameters(tparams)
        cset = NodeSettings.from_parameters(cparams)
    except (ValueError, TypeError) as exc:
        raise BagError(f'invalid parameters: {exc}') from exc
    goal_file = opts.goal_image_file or (tset.goal_image_file if tset.goal_source == 'file' else None)
    goal_gray = _read_goal_file(goal_file) if goal_file else None
    fixed_info = read_camera_info_file(opts.camera_info_file) if opts.camera_info_file else None
    if goal_gray is None and tset.goal_source == 'capture':
        raise BagError('tracker goal_source is capture, which needs the capture_goal service: '
                       'give the goal with --goal-image')
    stamped = bool(cparams['use_stamped_cmd_vel'])
    cmd_frame = str(cparams['cmd_frame_id'])

    t_start = time.perf_counter()
    # The node's OpenCV thread count too (one by default, the fastest here), for this call only.
    with _opencv_threads(tset.opencv_threads), BagReader(bag_path) as bag:
        image_topic = _pick_image_topic(bag, opts)
        info_topic = normalize_topic(opts.camera_info_topic)
        goal_topic = normalize_topic(opts.goal_topic)
        topics = [image_topic]
        if fixed_info is None and info_topic in bag.topics:
            if bag.topics[info_topic].msgtype != CAMERA_INFO_TYPE:
                raise BagError(f'{bag.path}: {info_topic} has type {bag.topics[info_topic].msgtype}, '
                               f'not {CAMERA_INFO_TYPE}')
            topics.append(info_topic)
        elif fixed_info is None:
            warnings.append(f'no {info_topic} in the bag: K comes from the tracker parameter intrinsics '
                            f'{list(tset.intrinsics)}, as tracker_node does until a camera_info arrives')
        if goal_gray is None:
            if goal_topic not in bag.topics:
                raise BagError(f'{bag.path} has no goal image topic {goal_topic}: give the goal with '
                               '--goal-image FILE or choose the topic with --goal-topic')
            if bag.topics[goal_topic].msgtype != IMAGE_TYPE:
                raise BagError(f'{bag.path}: {goal_topic} has type {bag.topics[goal_topic].msgtype}, '
                               f'not {IMAGE_TYPE}')
            topics.append(goal_topic)
        ts = typestore()
        t0 = bag.start_ns or 0

        k0 = intrinsics_matrix(*tset.intrinsics)
        info = None
        if fixed_info is not None:
            k0, w, h = fixed_info
            info = _FixedInfo(k0, w, h)
        tracker = Tracker(None, k0, tset.tracker)
        goal_error = ''
        if goal_gray is not None:
            try:
                tracker.set_goal(goal_gray)
            except ValueError as exc:
                raise BagError(f'goal image {goal_file} is refused: {exc}') from exc
        ctrl = ControllerReplay(cset, t0)
        dropped = dict.fromkeys(_drop_kinds(), 0)
        frames = frames_tracking = n_images = 0
        rows: list[dict] = []

        with atomic_output_dir(out) as tmp:
            with BagWriter(tmp / 'results', opts.storage) as writer:
                writer.add_topic('/homography', 'std_msgs/msg/Float64MultiArray', [_qos()])
                writer.add_topic('/tracker/status', 'diagnostic_msgs/msg/DiagnosticArray', [_qos()])
                cmd_type = 'geometry_msgs/msg/TwistStamped' if stamped else 'geometry_msgs/msg/Twist'
                writer.add_topic('/cmd_vel', cmd_type, [_qos()])
                writer.add_topic('/goal_reached', 'std_msgs/msg/Bool', [_qos()])

                def emit_cmd(t_ns, cmd, reached, base: dict):
                    writer.write('/cmd_vel', t_ns, enc.twist(cmd, stamped, t_ns, cmd_frame))
                    writer.write('/goal_reached', t_ns, enc.boolean(reached))
                    base.update(vx=_g(cmd.vx), vy=_g(cmd.vy), wz=_g(cmd.wz), solution=cmd.solution,
                                saturated=str(bool(cmd.saturated)).lower(),
                                goal_reached=str(bool(reached)).lower())

                def watchdog_until(t_ns):
                    for tw, cmd, reached, _src in ctrl.advance(t_ns):
                        row = dict.fromkeys(CSV_FIELDS, '')
                        row.update(event='watchdog', time_s=_g((tw - t0) * 1e-9), controller='timeout')
                        emit_cmd(tw, cmd, reached, row)
                        rows.append(row)

                # Views of the bag's bytes: an image is read once, by msg_to_gray, in place.
                for topic, msgtype, t_ns, data in bag.messages(topics, views=True):
                    watchdog_until(t_ns)
                    try:
                        msg = (image_from_cdr(data) if msgtype == IMAGE_TYPE
                               else ts.deserialize_cdr(bytes(data), msgtype))
                    except Exception as exc:  # a message that does not decode is corrupt data
                        raise BagError(f'{bag.path}: a {msgtype} message on {topic} at '
                                       f'{(t_ns - t0) * 1e-9:.3f} s does not decode: {exc}') from exc
                    if topic == info_topic:
                        try:
                            new = _camera_info(msg)
                        except ValueError:
                            continue  # the node ignores it (with a warning)
                        if info is None or not np.array_equal(new.K, info.K):
                            tracker.set_intrinsics(new.K)
                        info = new
                        continue
                    if topic == goal_topic:
                        try:
                            g = msg_to_gray(msg)
                            if info is not None and info.width and g.shape != (info.height, info.width):
                                raise ValueError(f'goal image is {g.shape[1]}x{g.shape[0]} but '
                                                 f'camera_info says {info.width}x{info.height}')
                            tracker.set_goal(g)
                            goal_error = ''
                        except ValueError as exc:
                            goal_error = str(exc)
                        continue
                    n_images += 1
                    row = dict.fromkeys(CSV_FIELDS, '')
                    row.update(event='frame', time_s=_g((t_ns - t0) * 1e-9), frame=str(n_images - 1),
                               stamp=f'{msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}')
                    try:
                        gray = msg_to_gray(msg)
                    except ImageError as exc:
                        dropped[exc.kind] += 1
                        row.update(state='dropped', gate=exc.kind, reason=str(exc))
                        rows.append(row)
                        continue
                    size_problem = None
                    if info is not None and info.width and gray.shape != (info.height, info.width):
                        size_problem = (f'image is {gray.shape[1]}x{gray.shape[0]} but camera_info says '
                                        f'{info.width}x{info.height}')
                    goal = tracker.goal_image
                    if size_problem is None and goal is not None and gray.shape != goal.shape:
                        size_problem = (f'image is {gray.shape[1]}x{gray.shape[0]} but the goal image '
                                        f'is {goal.shape[1]}x{goal.shape[0]}')
                    if size_problem:
                        dropped['size'] += 1
                        row.update(state='dropped', gate='size', reason=size_problem)
                        rows.append(row)
                        continue
                    try:
                        result = tracker.process(gray)
                    except Exception as exc:  # noqa: BLE001 (as in the node: no image stops the run)
                        dropped['processing'] += 1
                        row.update(state='dropped', gate='processing', reason=f'{type(exc).__name__}: {exc}')
                        rows.append(row)
                        continue
                    frames += 1
                    row.update(state=result.state, gate=result.gate or '',
                               reason=result.reason or (goal_error if result.state == 'no_goal' else ''),
                               path=result.path, inliers=str(result.n_inliers),
                               correspondences=str(result.n_points), inlier_ratio=_g(result.inlier_ratio),
                               rms_px=_g(result.rms), condition=_g(result.condition),
                               planar_residual=_g(result.planar_residual))
                    if result.H is not None:
                        frames_tracking += 1
                        hmsg = homography_to_msg(result.H)
                        writer.write('/homography', t_ns, enc.homography(hmsg))
                        row['h_error'] = _g(homography_error(result.H))
                        row.update({f'h{i}{j}': _g(result.H[i, j]) for i in range(3) for j in range(3)})
                    writer.write('/tracker/status', t_ns,
                                 enc.status(msg.header, result, frames, frames_tracking, dropped))
                    if result.H is not None:
                        out_cmd, reason = ctrl.on_homography(hmsg, t_ns)
                        if out_cmd is None:
                            row['controller'] = f'dropped: {reason}'
                        else:
                            row['controller'] = 'accepted'
                            emit_cmd(out_cmd[0], out_cmd[1], out_cmd[2], row)
                    rows.append(row)
                if bag.end_ns is not None:
                    watchdog_until(bag.end_ns)
            with open(tmp / 'results.csv', 'w', newline='') as f:
                w = csv.DictWriter(f, fieldnames=CSV_FIELDS, lineterminator='\n')
                w.writeheader()
                w.writerows(rows)
            summary = {
                'bag': str(Path(bag_path)),
                'image_topic': image_topic,
                'images': n_images,
                'frames': frames,
                'tracked': frames_tracking,
                'dropped': dropped,
                'controller': {**ctrl.counts, 'drop_reasons': ctrl.drop_reasons},
                'commands': sum(1 for r in rows if r['vx'] != ''),
                'warnings': warnings,
                'tracker_parameters': {k: _jsonable(v) for k, v in sorted(tparams.items())},
                'controller_parameters': {k: _jsonable(v) for k, v in sorted(cparams.items())},
            }
            (tmp / 'summary.json').write_text(json.dumps(summary, indent=2, sort_keys=True) + '\n')
            if opts.plots:
                _plots(rows, tmp)
    seconds = time.perf_counter() - t_start
    return {**summary, 'seconds': seconds, 'fps': frames / seconds if seconds > 0 else math.inf}


@contextlib.contextmanager
def _opencv_threads(n: int):
    from dhc_ros.core.tracking import set_opencv_threads

    previous = set_opencv_threads(n)
    try:
        yield
    finally:
        set_opencv_threads(previous)


@dataclass(frozen=True)
class _FixedInfo:
    K: np.ndarray  # noqa: N815 (the usual symbol)
    width: int
    height: int


def _drop_kinds() -> tuple[str, ...]:
    from dhc_ros.nodes.tracker_node import DROP_KINDS

    return DROP_KINDS


def _jsonable(v):
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return v
