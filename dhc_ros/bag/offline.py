"""`dhc bag process`: tracker and controller run offline on the images of a bag (no DDS).

The offline path drives the objects the nodes drive, in the order the nodes would: the bag's
messages are read in receive order; camera_info, goal images and camera images go to a
behavior.tracker_pipeline.TrackerPipeline, as tracker_node's callbacks send them, frame after
frame, so that its state (tracks from the previous frame, re-anchoring, re-detection) evolves
as it did live. Each homography then goes to controller_node's behavior.supervisor.
CommandSupervisor; between messages the node's watchdog is replayed on the recorded clock
(ramps, then zero velocity at `rate` Hz for `zero_hold` while no valid homography is younger
than `timeout`). A bag has no enable service or e-stop: the replay runs with `start_enabled`
and the e-stop clear.

Parameters are the nodes' own tables (dhc_ros/params): their defaults, overridden by ROS
parameter files matched to `/tracker_node` and `/controller_node` as rcl matches them (`/**`
sections apply to both), with the checks the nodes apply.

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

from dhc_ros.bag.storage import (
    BagError,
    BagReader,
    BagWriter,
    atomic_output_dir,
    normalize_topic,
    typestore,
)
from dhc_ros.behavior.supervisor import CommandSupervisor
from dhc_ros.behavior.tracker_pipeline import CameraIntrinsics, Status, TrackerPipeline
from dhc_ros.core.control import homography_error
from dhc_ros.core.lens import Lens, calibration_fields
from dhc_ros.core.tracker_config import set_opencv_threads
from dhc_ros.msgs.cdr import image_from_cdr
from dhc_ros.msgs.homography_msg import HOMOGRAPHY_LAYOUT
from dhc_ros.msgs.odometry import odometry_pose
from dhc_ros.msgs.stamps import split_ns, stamp_text
from dhc_ros.params.controller_params import TABLE as CONTROLLER_TABLE
from dhc_ros.params.controller_params import ControllerSettings
from dhc_ros.params.files import load_parameter_files, overrides_for
from dhc_ros.params.table import ParamTable
from dhc_ros.params.tracker_params import TABLE as TRACKER_TABLE
from dhc_ros.params.tracker_params import TrackerSettings
from dhc_ros.params.unknown import unknown_parameter_warnings

__all__ = ['ControllerReplay', 'ProcessOptions', 'node_parameters', 'process_bag',
           'read_camera_info_file']

IMAGE_TYPE = 'sensor_msgs/msg/Image'
COMPRESSED_TYPE = 'sensor_msgs/msg/CompressedImage'
CAMERA_IMAGE_TYPES = (IMAGE_TYPE, COMPRESSED_TYPE)
CAMERA_INFO_TYPE = 'sensor_msgs/msg/CameraInfo'
ODOMETRY_TYPE = 'nav_msgs/msg/Odometry'
PLOT_FILE = 'plots.png'


@dataclass(frozen=True)
class ProcessOptions:
    """What to process and how.

    Attributes:
        image_topic: camera images (sensor_msgs/Image or CompressedImage). With the tracker's
            image_transport compressed, image_transport's compressed stream of it
            (image_topic + '/compressed'), as tracker_node subscribes.
        camera_info_topic: calibration (sensor_msgs/CameraInfo); optional in the bag.
        odom_topic: the base's odometry (nav_msgs/Odometry), read when the controller has
            n_source estimate and use_odom (the estimate of d), as controller_node subscribes it.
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
    odom_topic: str = '/odom'
    params_files: tuple[str, ...] = ()
    goal_image_file: str | None = None
    camera_info_file: str | None = None
    storage: str = 'mcap'
    plots: bool = True


# --- parameters -------------------------------------------------------------------------------

def node_parameters(table: ParamTable, sections: list[tuple[str, dict]]) -> dict:
    """The node's values: its table's defaults overridden by the parameter files' sections.

    The files apply to the node `/<table.node>` as rcl applies them (params/files.py): `/**`
    sections and the node's own, later ones winning; names the node does not declare are
    ignored, as the node ignores them.

    Raises:
        BagError: a value the node would refuse (type, range, choices), naming it.
    """
    overrides = overrides_for('/' + table.node, sections)
    try:
        return table.resolve(overrides)
    except ValueError as exc:
        raise BagError(f'{table.node}: {exc}') from exc


def unknown_parameters(tables, sections: list[tuple[str, dict]]) -> list[str]:
    """Warnings for names that the files give the nodes but that no dhc_ros node declares."""
    return [w for table in tables
            for w in unknown_parameter_warnings(table.node, overrides_for('/' + table.node, sections))]


# --- the controller node's data path on the recorded clock ----------------------------------

class ControllerReplay:
    """controller_node's data path (behavior.supervisor.CommandSupervisor) on the recorded clock.

    The node calls the same supervisor from its homography callback and its watchdog timer;
    here the watchdog ticks every 1/rate s of recorded time from t0_ns. A bag has no enable
    service and no e-stop: the replay runs with `start_enabled` and the e-stop clear.
    Outputs are (t_ns, Command or None, goal_reached or None, source) with source
    'homography' or the supervisor's state for a tick ('timed_out', 'ramping', ...): what the
    node would publish on cmd_vel and goal_reached at t_ns (None: nothing).
    """

    def __init__(self, settings, t0_ns: int):
        self.s = settings
        self._sup = CommandSupervisor(settings)
        self.counts = self._sup.counts
        self.drop_reasons = self._sup.drop_reasons
        self.odometry = 0  # odometry messages given to the supervisor
        self._period_ns = int(1e9 / settings.rate)
        self._next_tick = int(t0_ns)

    def advance(self, t_ns: int) -> list[tuple]:
        """Watchdog ticks up to and including t_ns that publish a command."""
        out = []
        while self._next_tick <= t_ns:
            now = self._next_tick
            self._next_tick += self._period_ns
            up = self._sup.on_tick(now)
            if up.command is not None:
                out.append((now, up.command, up.goal_reached, up.state))
        return out

    def on_odometry(self, pose, t_ns: int) -> None:
        """The base's odometry pose (x, y, yaw) received at t_ns (for the normal estimate's d)."""
        self.odometry += 1
        self._sup.on_odometry(pose, t_ns)

    def on_homography(self, h: np.ndarray, t_ns: int) -> tuple[tuple | None, str | None]:
        """One homography (3, 3) at t_ns: (output or None, drop reason or None).

        An accepted H always gives an output (goal_reached is published with every valid H);
        its command is None while cmd_vel is silent (after zero_hold at the goal).
        """
        up = self._sup.on_homography(h, t_ns)
        if up.dropped is not None:
            return None, up.dropped
        return (t_ns, up.command, up.goal_reached, 'homography'), None


def read_camera_info_file(path: str, rectified: bool = False) -> CameraIntrinsics:
    """The lens (intrinsics, distortion) and image size from a camera_calibration YAML file.

    distortion_model and distortion_coefficients.data are read when present (absent: no
    distortion); with `rectified` (tracker parameter) projection_matrix.data's left 3x3 is
    the intrinsics and D is ignored, as for a CameraInfo.

    Raises:
        BagError: naming the file and the field, if the file is missing or malformed.
    """
    import yaml

    p = Path(path)
    if not p.is_file():
        raise BagError(f'camera info file {p} does not exist')
    try:
        width, height, model, d, k, proj = calibration_fields(yaml.safe_load(p.read_text()))
    except (yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise BagError(f'camera info file {p} is not a camera calibration file (needs image_width, '
                       f'image_height and camera_matrix.data): {exc}') from exc
    if k.size != 9:
        raise BagError(f'camera info file {p}: camera_matrix.data must hold 9 numbers, got {k.size}')
    try:
        return CameraIntrinsics(Lens.from_fields(width, height, model, d, k, proj, rectified))
    except ValueError as exc:
        raise BagError(f'camera info file {p}: {exc}') from exc


def _pick_image_topic(bag: BagReader, opts: ProcessOptions, transport: str = 'raw') -> str:
    want = normalize_topic(opts.image_topic)
    if transport == 'compressed' and not want.endswith('/compressed'):
        want += '/compressed'  # image_transport's name of the compressed stream
    goal = normalize_topic(opts.goal_topic)
    images = sorted(t for ty in CAMERA_IMAGE_TYPES for t in bag.topics_of_type(ty) if t != goal)
    if want in bag.topics:
        if bag.topics[want].msgtype not in CAMERA_IMAGE_TYPES:
            raise BagError(f'{bag.path}: {want} has type {bag.topics[want].msgtype}, not '
                           f'{" or ".join(CAMERA_IMAGE_TYPES)}')
        return want
    if not images:
        raise BagError(f'{bag.path} has no image topic ({" or ".join(CAMERA_IMAGE_TYPES)}) to process'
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

    def homography(self, h: np.ndarray) -> bytes:
        """CDR of the Float64MultiArray that controller_node receives (msgs/homography.py's layout)."""
        t = self.T
        dims = [t['std_msgs/msg/MultiArrayDimension'](label=label, size=size, stride=stride)
                for label, size, stride in HOMOGRAPHY_LAYOUT]
        out = t['std_msgs/msg/Float64MultiArray'](
            layout=t['std_msgs/msg/MultiArrayLayout'](dim=dims, data_offset=0),
            data=np.asarray(h, dtype=np.float64).reshape(-1))
        return bytes(self.ts.serialize_cdr(out, 'std_msgs/msg/Float64MultiArray'))

    def status(self, header, status: Status) -> bytes:
        """tracker/status as tracker_node publishes it (the pipeline's fields, no wall-clock timings)."""
        t = self.T
        status_cls = t['diagnostic_msgs/msg/DiagnosticStatus']
        level = {'ok': status_cls.OK, 'warn': status_cls.WARN, 'stale': status_cls.STALE}[status.level]
        keyvalue = t['diagnostic_msgs/msg/KeyValue']
        st = status_cls(level=level, name=TRACKER_TABLE.node, message=status.message,
                        hardware_id=str(header.frame_id) or 'camera',
                        values=[keyvalue(key=k, value=v) for k, v in status.fields.items()])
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
            header=t['std_msgs/msg/Header'](stamp=self._time(*split_ns(t_ns)), frame_id=frame_id),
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
#
# process_bag in four steps: _resolve_inputs (parameter, goal and calibration files, before the
# bag is opened), _choose_topics (what to read from the bag), _replay_bag (the messages through
# a _Replay, into the results bag and the CSV rows), _write_tables (results.csv, summary.json).

@dataclass(frozen=True)
class _Inputs:
    """What a run takes from its parameter, goal and calibration files.

    Attributes:
        tparams: tracker_node's parameter values; cparams: controller_node's.
        tracker, controller: the settings the nodes build from them.
        pipe: tracker_node's pipeline, the calibration and goal files already given to it.
        goal_file: the goal image file in use (None: the goal comes from the bag).
        warnings: names that the files give the nodes but that none of them declares.
    """

    tparams: dict
    cparams: dict
    tracker: TrackerSettings
    controller: ControllerSettings
    pipe: TrackerPipeline
    goal_file: str | None
    warnings: tuple[str, ...]


def _resolve_inputs(opts: ProcessOptions) -> _Inputs:
    """The nodes' parameters and settings, and the pipeline with the files of `opts`.

    Raises:
        BagError: a parameter file or value the nodes would refuse, goal_source capture
            without a goal file, or a goal or calibration file that does not load.
    """
    try:
        sections = load_parameter_files(opts.params_files)
    except ValueError as exc:
        raise BagError(str(exc)) from exc
    tparams = node_parameters(TRACKER_TABLE, sections)
    cparams = node_parameters(CONTROLLER_TABLE, sections)
    warnings = unknown_parameters((TRACKER_TABLE, CONTROLLER_TABLE), sections)
    try:
        tset = TrackerSettings.from_parameters(tparams)
        cset = ControllerSettings.from_parameters(cparams)
    except (ValueError, TypeError) as exc:
        raise BagError(f'invalid parameters: {exc}') from exc
    if tset.goal_source == 'capture' and not opts.goal_image_file:
        raise BagError('tracker goal_source is capture, which needs the capture_goal service: '
                       'give the goal with --goal-image')
    pipe = TrackerPipeline(tset)
    goal_file = opts.goal_image_file or (tset.goal_image_file if tset.goal_source == 'file' else None)
    if opts.camera_info_file:
        pipe.set_camera(read_camera_info_file(opts.camera_info_file, tset.rectified))
    if goal_file:
        try:
            pipe.load_goal_file(goal_file)
        except ValueError as exc:
            raise BagError(str(exc)) from exc
    return _Inputs(tparams, cparams, tset, cset, pipe, goal_file, tuple(warnings))


@dataclass(frozen=True)
class _Topics:
    """The bag's topics that a run reads.

    Attributes:
        image: the camera images.
        camera_info, goal, odom: the names asked for (normalized), whether read or not: a
            message is routed by its topic, in this order, anything else being an image.
        read: the topics read from the bag.
        warnings: what the bag lacks that the nodes can do without.
    """

    image: str
    camera_info: str
    goal: str
    odom: str
    read: tuple[str, ...]
    warnings: tuple[str, ...]


def _choose_topics(bag: BagReader, opts: ProcessOptions, inputs: _Inputs) -> _Topics:
    """The topics to read: the images, and what else the run takes from the bag.

    camera_info unless a calibration file is given, the goal image unless a goal file is, and
    odometry when the controller estimates d from it; their types checked.

    Raises:
        BagError: an invalid topic name, no image topic, no goal image, or a wrong type.
    """
    image = _pick_image_topic(bag, opts, inputs.tracker.image_transport)
    info = normalize_topic(opts.camera_info_topic)
    goal = normalize_topic(opts.goal_topic)
    read, warnings = [image], []
    if not opts.camera_info_file and info in bag.topics:
        _require_type(bag, info, CAMERA_INFO_TYPE)
        read.append(info)
    elif not opts.camera_info_file and inputs.tracker.intrinsics is not None:
        warnings.append(f'no {info} in the bag: K comes from the tracker parameter intrinsics '
                        f'{list(inputs.tracker.intrinsics)}, as tracker_node does until a camera_info '
                        'arrives')
    elif not opts.camera_info_file:
        warnings.append(f'no {info} in the bag and no intrinsics parameter: no frame is tracked, as '
                        'tracker_node tracks none without a camera_info; give the calibration with '
                        '--camera-info FILE')
    if not inputs.goal_file:
        if goal not in bag.topics:
            raise BagError(f'{bag.path} has no goal image topic {goal}: give the goal with '
                           '--goal-image FILE or choose the topic with --goal-topic')
        _require_type(bag, goal, IMAGE_TYPE)
        read.append(goal)
    odom = normalize_topic(opts.odom_topic)
    if inputs.controller.n_source == 'estimate' and inputs.controller.use_odom:
        if odom in bag.topics and bag.topics[odom].msgtype == ODOMETRY_TYPE:
            read.append(odom)
        else:
            warnings.append(f'use_odom is set but the bag has no {ODOMETRY_TYPE} on {odom}: '
                            'd is not estimated (choose the topic with --odom-topic)')
    return _Topics(image, info, goal, odom, tuple(read), tuple(warnings))


def _require_type(bag: BagReader, topic: str, msgtype: str) -> None:
    if bag.topics[topic].msgtype != msgtype:
        raise BagError(f'{bag.path}: {topic} has type {bag.topics[topic].msgtype}, not {msgtype}')


class _Replay:
    """The nodes' data path over a bag's messages, writing what they would publish.

    Holds one run's state: tracker_node's pipeline, controller_node's ControllerReplay, the
    results bag's writer and the rows of results.csv, all on the recorded clock; times in the
    rows are seconds from t0, the bag's start.
    """

    def __init__(self, bag: BagReader, writer: BagWriter, enc: _Encoder, inputs: _Inputs,
                 topics: _Topics):
        self.bag_path = bag.path
        self.writer, self.enc, self.topics, self.pipe = writer, enc, topics, inputs.pipe
        self.ts = typestore()
        self.t0 = bag.start_ns or 0
        self.ctrl = ControllerReplay(inputs.controller, self.t0)
        self.stamped = inputs.controller.use_stamped_cmd_vel
        self.cmd_frame = inputs.controller.cmd_frame_id
        self.images = 0  # camera images read
        # A frame read before any calibration, waiting for the camera_info of its stamp (as
        # tracker_node's frame waits briefly for it): (msg, t_ns) or None.
        self._held = None
        self.rows: list[dict] = []
        writer.add_topic('/homography', 'std_msgs/msg/Float64MultiArray', [_qos()])
        writer.add_topic('/tracker/status', 'diagnostic_msgs/msg/DiagnosticArray', [_qos()])
        cmd_type = 'geometry_msgs/msg/TwistStamped' if self.stamped else 'geometry_msgs/msg/Twist'
        writer.add_topic('/cmd_vel', cmd_type, [_qos()])
        writer.add_topic('/goal_reached', 'std_msgs/msg/Bool', [_qos()])

    def message(self, topic: str, msgtype: str, t_ns: int, data) -> None:
        """One message of the bag, received at t_ns (the watchdog's ticks before it first)."""
        msg = self._decode(topic, msgtype, t_ns, data)
        held, self._held = self._held, None
        if held is not None and not (topic == self.topics.camera_info
                                     and stamp_text(msg.header.stamp) == stamp_text(held[0].header.stamp)):
            self._image(*held)  # its camera_info did not come next: dropped, as live
            held = None
        self.watchdog_until(t_ns)
        if topic == self.topics.camera_info:
            with contextlib.suppress(ValueError):  # the node ignores it (with a warning)
                self.pipe.on_camera_info(msg)
            if held is not None:
                self._image(*held)
        elif topic == self.topics.goal:
            self.pipe.on_goal_image(msg)
        elif topic == self.topics.odom:
            with contextlib.suppress(ValueError):  # non-finite: the node ignores it (with a warning)
                self.ctrl.on_odometry(odometry_pose(msg), t_ns)
        elif not self.pipe.has_intrinsics:
            # Before any calibration the frame waits for the camera_info of its stamp, as
            # tracker_node's frame waits briefly for it; decoded again from a copy, since `data`
            # views bytes that the reader reuses.
            self._held = (self._decode(topic, msgtype, t_ns, bytes(data)), t_ns)
        else:
            self._image(msg, t_ns)

    def flush(self) -> None:
        """At the end of the bag: a frame still waiting for its camera_info is processed (dropped)."""
        held, self._held = self._held, None
        if held is not None:
            self._image(*held)

    def watchdog_until(self, t_ns: int) -> None:
        """controller_node's watchdog ticks up to and including t_ns that publish a command."""
        for tw, cmd, reached, state in self.ctrl.advance(t_ns):
            row = self._row('watchdog', tw, controller='timeout' if state == 'timed_out' else state)
            self._emit(tw, cmd, reached, row)
            self.rows.append(row)

    def _decode(self, topic: str, msgtype: str, t_ns: int, data):
        # `data` views the bag's bytes: a raw image is read once, by msg_to_gray, in place
        # (a CompressedImage is small: rosbags deserializes it).
        try:
            return (image_from_cdr(data) if msgtype == IMAGE_TYPE
                    else self.ts.deserialize_cdr(bytes(data), msgtype))
        except Exception as exc:  # a message that does not decode is corrupt data
            raise BagError(f'{self.bag_path}: a {msgtype} message on {topic} at '
                           f'{(t_ns - self.t0) * 1e-9:.3f} s does not decode: {exc}') from exc

    def _row(self, event: str, t_ns: int, **fields) -> dict:
        row = dict.fromkeys(CSV_FIELDS, '')
        row.update(event=event, time_s=_g((t_ns - self.t0) * 1e-9), **fields)
        return row

    def _image(self, msg, t_ns: int) -> None:
        """A camera image, as tracker_node's image callback takes it; one row."""
        self.images += 1
        row = self._row('frame', t_ns, frame=str(self.images - 1), stamp=stamp_text(msg.header.stamp))
        outcome = self.pipe.on_image(msg)
        if outcome.dropped is not None:
            kind, reason = outcome.dropped
            row.update(state='dropped', gate=kind, reason=reason)
        else:
            self._tracked(outcome.result, msg.header, t_ns, row)
        self.rows.append(row)

    def _tracked(self, result, header, t_ns: int, row: dict) -> None:
        """A frame the tracker processed: its figures into `row`, its outputs published.

        homography and tracker/status in tracker_node's order, then the homography to the
        controller and what it answers.
        """
        row.update(state=result.state, gate=result.gate or '',
                   reason=result.reason or (self.pipe.goal_error if result.state == 'no_goal' else ''),
                   path=result.path, inliers=str(result.n_inliers),
                   correspondences=str(result.n_points), inlier_ratio=_g(result.inlier_ratio),
                   rms_px=_g(result.rms), condition=_g(result.condition),
                   planar_residual=_g(result.planar_residual))
        h = result.H
        if h is not None:
            self.writer.write('/homography', t_ns, self.enc.homography(h))
            row['h_error'] = _g(homography_error(h))
            row.update({f'h{i}{j}': _g(h[i, j]) for i in range(3) for j in range(3)})
        self.writer.write('/tracker/status', t_ns, self.enc.status(header, self.pipe.status(result)))
        if h is None:
            return
        out, reason = self.ctrl.on_homography(h, t_ns)
        if out is None:
            row['controller'] = f'dropped: {reason}'
            return
        row['controller'] = 'accepted'
        t_out, cmd, reached, _source = out
        self._emit(t_out, cmd, reached, row)

    def _emit(self, t_ns: int, cmd, reached, row: dict) -> None:
        """What controller_node publishes: cmd_vel unless silent, goal_reached when given."""
        if cmd is not None:
            self.writer.write('/cmd_vel', t_ns, self.enc.twist(cmd, self.stamped, t_ns, self.cmd_frame))
            row.update(vx=_g(cmd.vx), vy=_g(cmd.vy), wz=_g(cmd.wz), solution=cmd.solution,
                       saturated=str(bool(cmd.saturated)).lower())
        if reached is not None:
            self.writer.write('/goal_reached', t_ns, self.enc.boolean(reached))
            row['goal_reached'] = str(bool(reached)).lower()


def _replay_bag(bag: BagReader, results: Path, storage: str, enc: _Encoder, inputs: _Inputs,
                topics: _Topics) -> _Replay:
    """The bag's messages through a _Replay, in receive order, into the results bag `results`.

    Then the watchdog until the bag's end: the node ticked until the recording stopped.
    """
    with BagWriter(results, storage) as writer:
        replay = _Replay(bag, writer, enc, inputs, topics)
        for topic, msgtype, t_ns, data in bag.messages(topics.read, views=True):
            replay.message(topic, msgtype, t_ns, data)
        replay.flush()
        if bag.end_ns is not None:
            replay.watchdog_until(bag.end_ns)
    return replay


def _write_tables(out: Path, bag_path, inputs: _Inputs, topics: _Topics, replay: _Replay) -> dict:
    """results.csv and summary.json in `out`; returns the summary."""
    with open(out / 'results.csv', 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS, lineterminator='\n')
        w.writeheader()
        w.writerows(replay.rows)
    pipe, ctrl = inputs.pipe, replay.ctrl
    summary = {
        'bag': str(Path(bag_path)),
        'image_topic': topics.image,
        'images': replay.images,
        'frames': pipe.frames,
        'tracked': pipe.frames_tracking,
        'dropped': dict(pipe.dropped),
        'controller': {**ctrl.counts, 'drop_reasons': ctrl.drop_reasons, 'odometry': ctrl.odometry},
        'commands': sum(1 for r in replay.rows if r['vx'] != ''),
        'warnings': [*inputs.warnings, *topics.warnings],
        'tracker_parameters': {k: _jsonable(v) for k, v in sorted(inputs.tparams.items())},
        'controller_parameters': {k: _jsonable(v) for k, v in sorted(inputs.cparams.items())},
    }
    (out / 'summary.json').write_text(json.dumps(summary, indent=2, sort_keys=True) + '\n')
    return summary


def process_bag(bag_path, out, opts: ProcessOptions | None = None) -> dict:
    """Run the tracker and the controller on the images of a bag; write DIR `out`.

    Returns:
        A summary: frames, tracked, dropped, commands, seconds (wall time), fps.

    Raises:
        BagError: bad input (missing path, not a bag, corrupt, no image topic, unknown type,
            bad parameter or calibration files), with nothing left in `out`.
    """
    # Before the clock starts: the first _Encoder loads the type store, a one-off cost.
    enc = _Encoder()
    opts = opts or ProcessOptions()
    inputs = _resolve_inputs(opts)
    t_start = time.perf_counter()
    # The node's OpenCV thread count too (one by default, the fastest here), for this call only.
    with _opencv_threads(inputs.tracker.opencv_threads), BagReader(bag_path) as bag:
        topics = _choose_topics(bag, opts, inputs)
        with atomic_output_dir(out) as tmp:
            replay = _replay_bag(bag, tmp / 'results', opts.storage, enc, inputs, topics)
            summary = _write_tables(tmp, bag_path, inputs, topics, replay)
            if opts.plots:
                _plots(replay.rows, tmp)
    seconds = time.perf_counter() - t_start
    frames = inputs.pipe.frames
    return {**summary, 'seconds': seconds, 'fps': frames / seconds if seconds > 0 else math.inf}


@contextlib.contextmanager
def _opencv_threads(n: int):
    previous = set_opencv_threads(n)
    try:
        yield
    finally:
        set_opencv_threads(previous)


def _jsonable(v):
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return v
