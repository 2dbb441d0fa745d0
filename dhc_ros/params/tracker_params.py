"""tracker_node's parameters: the one definition (docs/tracker.md is generated from it).

The fit's parameters carry a fit_ prefix (FitConfig fields); the others are TrackerConfig
fields or the node's own (goal source, intrinsics until a camera_info arrives, warnings).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.robust_fit import FIT_METHODS, FitConfig
from dhc_ros.core.route_follower import FollowConfig
from dhc_ros.core.scenario import CAMERAS
from dhc_ros.core.tracker_config import DETECTORS, MATCHERS, TrackerConfig
from dhc_ros.params.common import CAMERA_MOUNT
from dhc_ros.params.table import Param, ParamTable

__all__ = ['GOAL_SOURCES', 'IMAGE_TRANSPORTS', 'TABLE', 'TEACH_DEFAULTS', 'TEACH_PLANES', 'TrackerSettings']

GOAL_SOURCES = ('topic', 'file', 'capture', 'route', 'teach')
TEACH_PLANES = ('parameters', 'estimate')
# behavior/route_teach.TeachConfig's defaults, spelled out: params sits below behavior (a test
# checks that they agree).
TEACH_DEFAULTS = {'key_error': 0.3, 'min_inlier_fraction': 0.5, 'key_distance': 2.0, 'key_angle': 0.35}
IMAGE_TRANSPORTS = ('raw', 'compressed')
_T, _F, _R = TrackerConfig(), FitConfig(), FollowConfig()
_CAM = CAMERAS['tum_freiburg1']
_MANY = 100_000


def _goal_file_rule(p) -> str | None:
    if p['goal_source'] == 'file' and not p['goal_image_file']:
        return 'goal_source is file but goal_image_file is empty'
    return None


def _route_rule(p) -> str | None:
    if p['goal_source'] in ('route', 'teach') and not p['route_folder']:
        return f'goal_source is {p["goal_source"]} but route_folder is empty'
    if p['goal_source'] == 'teach':
        n = p['teach_n']
        if not n[2] > 0:
            return f'teach_n must point toward the plane ahead (teach_n[2] > 0), got {list(n)}'
        if not p['teach_d'] > 0:
            return 'goal_source is teach but teach_d is 0: set the distance (m) to the plane the keys see'
    return None


def _goal_save_rule(p) -> str | None:
    if p['goal_save_file'] and not p['goal_save_file'].lower().endswith('.png'):
        return f'goal_save_file must name a .png file (the goal is saved as PNG), got {p["goal_save_file"]!r}'
    return None


def _intrinsics_rule(p) -> str | None:
    values = p['intrinsics']
    if all(v == 0 for v in values):
        return None  # none: wait for a camera_info
    if values[0] <= 0 or values[1] <= 0:
        return (f'intrinsics must be [fx, fy, cx, cy] with fx, fy > 0, or all zero (none: wait for a '
                f'camera_info), got {list(values)}')
    return None


TABLE = ParamTable('tracker_node', (
    # the node
    Param('autostart', True, 'configure and activate at start (a managed node that runs as a plain one); '
          'false: unconfigured until a lifecycle manager (nav2 lifecycle_manager, ros2 lifecycle set) '
          'brings it up', read_only=True),
    # the goal image
    Param('goal_source', 'topic', 'where the goal image comes from: topic (camera/goal_image, latched), '
          'file (goal_image_file, read at start), capture (the capture_goal service only; it also works '
          'with topic and file), route (the keys of route_folder, repeated one after the other) or teach '
          '(teach a new route into route_folder while the base is driven)',
          choices=GOAL_SOURCES, read_only=True),
    Param('goal_image_file', '', 'goal image file (any format OpenCV reads), for goal_source file',
          read_only=True),
    Param('goal_save_file', '', 'after each successful capture_goal, save the goal image there (PNG, '
          'native size) with its calibration beside it (same name, .yaml); goal_source file with '
          "goal_image_file set to it loads both ('': do not save)"),
    # repeating a route (goal_source route; docs/route.md)
    Param('route_folder', '', 'the route to repeat (a folder with route.yaml), for goal_source route; the '
          'new folder to teach into, for goal_source teach', read_only=True),
    Param('route_reverse', False, 'repeat the keys last to first (homing: the base drives back through the '
          'taught poses, the camera facing as taught)', read_only=True),
    Param('route_autostart', True, 'start the repeat with the first image (from the nearest trackable key); '
          'false: wait for the route/start service', read_only=True),
    Param('route_switch_tolerance', _R.switch_tolerance, 'an intermediate key counts as passed when '
          '||H - I||_F against it falls below this (larger: corners cut more; smaller: slower near each '
          'key)', 1e-3, 10.0, read_only=True),
    Param('route_switch_distance', _R.switch_distance, 'and d ||H - I||_F (about the distance to the '
          "key's pose, m; d is the key's) below this: a key that sees a far wall is passed near it, not "
          'metres before', 1e-3, 100.0, read_only=True),
    Param('route_lost_timeout', _R.lost_timeout, 'route state lost after this long without a valid '
          'homography against the current key (s)', 1e-3, 3600.0, read_only=True),
    # teaching a route on a robot (goal_source teach; docs/route.md)
    Param('teach_key_error', TEACH_DEFAULTS['key_error'], 'teach: a frame becomes a key when ||H - I||_F '
          'against the last key reaches this', 1e-3, 10.0, read_only=True),
    Param('teach_min_inlier_fraction', TEACH_DEFAULTS['min_inlier_fraction'], 'teach: or when the inliers '
          'fall below this fraction of those just after the last key', 1e-3, 1.0, read_only=True),
    Param('teach_key_distance', TEACH_DEFAULTS['key_distance'], 'teach: or after this much odometry travel '
          '(m)', 1e-3, 1000.0, read_only=True),
    Param('teach_key_angle', TEACH_DEFAULTS['key_angle'], 'teach: or after this much odometry yaw (rad)',
          1e-3, 6.3, read_only=True),
    Param('teach_plane', 'parameters', "teach: each key's n and d: parameters (teach_n, teach_d) or estimate "
          '(the online normal estimate over the motion after the key where it becomes trustworthy, '
          'teach_n and teach_d elsewhere)', choices=TEACH_PLANES, read_only=True),
    Param('teach_n', (0.0, 0.0, 1.0), "teach: the keys' plane normal (level optical frame, toward the "
          'plane); the estimate\'s fallback', length=3, read_only=True),
    Param('teach_d', 0.0, 'teach: the distance (m) from the camera to that plane (required for teach)',
          0.0, 1000.0, read_only=True),
    Param('teach_max_odom_age', 0.5, 'teach: a frame is taught only with an odometry pose this recent (s)',
          1e-3, 10.0, read_only=True),
    Param('capture_timeout', 2.0, 'capture_goal fails if no camera image comes within this (s)',
          1e-3, 3600.0),
    # camera
    # All zero by default, as CameraInfo's K for an uncalibrated camera: a real camera's
    # homography is never computed with made-up intrinsics. Setting them is an explicit opt-in.
    Param('intrinsics', (0.0, 0.0, 0.0, 0.0), 'fx, fy, cx, cy (px), used until a camera_info arrives; '
          'all zero: none, no homography before a camera_info of the image size', length=4),
    Param('rectified', False, "the images are rectified (image_proc's image_rect): intrinsics from "
          "camera_info's P (left 3x3), its D ignored; false: raw images, K and D (plumb_bob, "
          'rational_polynomial, equidistant)', read_only=True),
    CAMERA_MOUNT,
    Param('image_transport', 'raw', 'raw: sensor_msgs/Image on camera/image_raw; compressed: '
          'sensor_msgs/CompressedImage (JPEG or PNG) on <camera/image_raw as remapped>/compressed',
          choices=IMAGE_TRANSPORTS, read_only=True),
    Param('process_width', 0, 'process images wider than this downscaled to this width (INTER_AREA, '
          'intrinsics scaled to match; 0: native size)', 0, _MANY, read_only=True),
    Param('warn_period', 5.0, 'throttle period of the warnings about dropped images (s)', 1e-3, 3600.0),
    Param('status_every_frame', True, 'publish tracker/status for every processed image (stamped with it: '
          'what dhc bench loop and the bag tools read); false: once a second and at once when the '
          'state or level changes, as /diagnostics'),
    Param('debug_max_lines', 80, 'most correspondence lines drawn in tracker/debug_image', 0, _MANY),
    Param('opencv_threads', 1, 'OpenCV worker threads (0: OpenCV default, all cores); also applied by '
          'dhc bag process', 0, 256),
    # keypoints: find the goal in any view
    Param('detector', _T.detector, 'keypoint detector (sift and akaze where the OpenCV build has them)',
          choices=DETECTORS),
    Param('n_features', _T.n_features, 'most keypoints per camera image', 10, _MANY),
    Param('goal_features', _T.goal_features, 'most keypoints of the goal image (matching costs '
          'n_features x goal_features)', 10, _MANY),
    Param('matcher', _T.matcher, "ratio (Lowe's ratio test) or cross (mutual nearest neighbours)",
          choices=MATCHERS),
    Param('ratio', _T.ratio, 'ratio test threshold', 0.01, 1.0),
    Param('min_goal_features', _T.min_goal_features, 'a goal image with fewer keypoints or corners is '
          'refused', 4, _MANY),
    Param('goal_corners', _T.goal_corners, 'most sub-pixel corners of the goal (the goal points of the '
          'tracks); >= min_goal_features', 4, _MANY),
    # optical flow
    Param('lk_window', _T.lk_window, 'Lucas-Kanade window side (px, odd)', 5, 101, step=2),
    Param('lk_levels', _T.lk_levels, 'Lucas-Kanade pyramid levels above the image', 0, 8),
    Param('lk_max_iters', _T.lk_max_iters, 'Lucas-Kanade iterations per level', 1, 1000),
    Param('lk_epsilon', _T.lk_epsilon, 'Lucas-Kanade stop criterion (px)', 1e-6, 10.0),
    Param('fb_max_error', _T.fb_max_error, 'forward-backward check when anchoring on the goal (px; 0: off)',
          0.0, 100.0),
    Param('track_fb_check', _T.track_fb_check, 'the same check on the frame-to-frame flow (costs a second '
          'flow)'),
    Param('min_tracks', _T.min_tracks, 'fewest tracks worth a tracking step or an anchoring', 4, _MANY),
    Param('max_tracks', _T.max_tracks, 'most tracks carried frame to frame (bounds the tracking cost); '
          '>= min_tracks', 4, _MANY),
    Param('anchor_corners', _T.anchor_corners, 'most goal corners sought when anchoring; >= min_tracks',
          4, _MANY),
    Param('anchor_interval', _T.anchor_interval, 're-anchor the tracks on the goal every this many tracked '
          'frames (0: only after detection and when tracking fails)', 0, _MANY),
    Param('anchor_rms_px', _T.anchor_rms_px, 're-anchor as soon as a tracked fit has a larger RMS (px)',
          1e-6, 100.0),
    # robust fit of the pixel homography
    Param('fit_method', _F.method, 'robust fit: magsac (MAGSAC++), ransac or usac_fast',
          choices=tuple(FIT_METHODS)),
    Param('fit_reproj_threshold', _F.reproj_threshold, 'inlier threshold of the robust fit (px)',
          1e-6, 100.0),
    Param('fit_max_iters', _F.max_iters, 'bound on the robust iterations (bounded time per frame)',
          1, 1_000_000),
    Param('fit_confidence', _F.confidence, 'confidence of the robust fit', 0.01, 0.9999),
    Param('fit_refine', _F.refine, 'least-squares refit on the inliers (helps ransac where OpenCV\'s RANSAC '
          'does not refine itself: a no-op on OpenCV 4.6, Ubuntu Noble; magsac and usac_fast end with '
          'their own)'),
    Param('fit_seed', _F.seed, 'RNG seed set before every fit: the same images give the same H',
          0, 2**31 - 1),
    # quality gates: a frame failing one publishes no homography; the status names it
    Param('min_contrast', _T.min_contrast, 'gate: smallest grey-level spread (std) of the image', 0.0, 255.0),
    Param('min_match_inliers', _T.min_match_inliers, 'gate: fewest inliers of the coarse keypoint fit '
          '(detection path)', 4, _MANY),
    Param('min_inliers', _T.min_inliers, 'gate: fewest inliers of the published fit', 4, _MANY),
    Param('min_inlier_ratio', _T.min_inlier_ratio, 'gate: smallest inliers / correspondences', 0.0, 1.0),
    Param('max_rms_px', _T.max_rms_px, 'gate: largest inlier reprojection RMS (px)', 1e-6, 100.0),
    Param('max_condition', _T.max_condition, 'gate: largest condition number of H', 1.0, 1e9),
    Param('max_planar_residual', _T.max_planar_residual, "gate: largest distance of H's middle row from "
          '[0, 1, 0] (planar motion, Eq. 7)', 1e-9, 100.0),
), rules=(_goal_file_rule, _route_rule, _goal_save_rule, _intrinsics_rule))

# ROS parameter name -> TrackerConfig field (the fit's fields carry a fit_ prefix).
TRACKER_FIELDS = tuple(f for f in TrackerConfig.__dataclass_fields__ if f != 'fit')
FIT_FIELDS = tuple(FitConfig.__dataclass_fields__)


@dataclass(frozen=True)
class TrackerSettings:
    """Everything tracker_node reads from its parameters (params/tracker_node.py)."""

    tracker: TrackerConfig
    goal_source: str
    goal_image_file: str
    intrinsics: tuple[float, float, float, float] | None  # None: wait for a camera_info
    capture_timeout: float
    warn_period: float
    debug_max_lines: int
    opencv_threads: int
    rectified: bool = False
    camera_mount: CameraMount = CameraMount()
    image_transport: str = 'raw'
    process_width: int = 0
    goal_save_file: str = ''
    autostart: bool = True
    status_every_frame: bool = True
    route_folder: str = ''
    route_reverse: bool = False
    route_autostart: bool = True
    route_switch_tolerance: float = _R.switch_tolerance
    route_lost_timeout: float = _R.lost_timeout
    route_switch_distance: float = _R.switch_distance
    teach: dict | None = None  # goal_source teach: TeachConfig fields, plane, n, d, max_odom_age

    @property
    def follow(self) -> FollowConfig:
        """How the route's keys take over from each other (goal_source route)."""
        return FollowConfig(self.route_switch_tolerance, self.route_lost_timeout,
                            self.route_switch_distance)

    @classmethod
    def from_parameters(cls, p: Mapping) -> TrackerSettings:
        """Build from a complete name -> value mapping; ValueError names the offending parameter."""
        p = TABLE.validate(p)
        fit = FitConfig(**{f: p['fit_' + f] for f in FIT_FIELDS})
        tracker = TrackerConfig(fit=fit, **{f: p[f] for f in TRACKER_FIELDS})
        intrinsics = tuple(float(v) for v in p['intrinsics'])
        return cls(tracker, p['goal_source'], p['goal_image_file'],
                   None if not any(intrinsics) else intrinsics,
                   p['capture_timeout'], p['warn_period'], p['debug_max_lines'], p['opencv_threads'],
                   p['rectified'], CameraMount.from_sequence(p['camera_mount']),
                   image_transport=p['image_transport'], process_width=p['process_width'],
                   goal_save_file=p['goal_save_file'], autostart=p['autostart'],
                   status_every_frame=p['status_every_frame'],
                   route_folder=p['route_folder'], route_reverse=p['route_reverse'],
                   route_autostart=p['route_autostart'], route_switch_tolerance=p['route_switch_tolerance'],
                   route_lost_timeout=p['route_lost_timeout'],
                   route_switch_distance=p['route_switch_distance'],
                   teach=None if p['goal_source'] != 'teach' else {
                       'config': {k: p['teach_' + k] for k in TEACH_DEFAULTS},
                       'plane': p['teach_plane'], 'n': tuple(float(v) for v in p['teach_n']),
                       'd': float(p['teach_d']), 'max_odom_age': p['teach_max_odom_age']})
