"""sim_node's parameters: the one definition (docs/simulator.md is generated from it)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.image_compression import CODECS, DEFAULT_JPEG_QUALITY, DEFAULT_PNG_LEVEL
from dhc_ros.core.lens import DISTORTION_MODELS, Lens
from dhc_ros.core.render import DEFAULT_TEXTURE, RESOLUTIONS, resized_camera
from dhc_ros.core.scenario import CAMERAS, CameraModel, Scenario, paper_scenario
from dhc_ros.core.simulator import SimConfig
from dhc_ros.core.vehicle import UNLIMITED_ACCEL, BaseDynamics, Limits
from dhc_ros.core.world import World, load_world
from dhc_ros.params.common import CAMERA_MOUNT
from dhc_ros.params.package_files import config_file
from dhc_ros.params.table import Param, ParamTable

__all__ = ['CAMERA_CHOICES', 'DISTORTION_CHOICES', 'ENCODINGS', 'RESOLUTION_CHOICES', 'TABLE',
           'SimSettings', 'load_sim_world', 'world_path']

ENCODINGS = ('mono8', 'bgr8')
DISTORTION_CHOICES = ('none',) + tuple(DISTORTION_MODELS)
RESOLUTION_CHOICES = ('native',) + tuple(RESOLUTIONS)
CAMERA_CHOICES = tuple(CAMERAS) + ('custom',)
_SC, _CFG = paper_scenario(), SimConfig()
_BASE = _CFG.base
_CAM = CAMERAS['tum_freiburg1']


def _names_rule(p) -> str | None:
    for name in ('odom_frame', 'base_frame', 'camera_frame', 'texture'):
        if not p[name]:
            return f'parameter {name} must not be empty'
    return None


def _custom_camera_rule(p) -> str | None:
    if p['camera'] == 'custom' and (p['custom_intrinsics'][0] <= 0 or p['custom_intrinsics'][1] <= 0):
        return ('custom_intrinsics must be [fx, fy, cx, cy] with fx, fy > 0, got '
                f'{list(p["custom_intrinsics"])}')
    return None


def _distortion_rule(p) -> str | None:
    model, d = p['distortion_model'], list(p['distortion'])
    if model != 'none' and len(d) != DISTORTION_MODELS[model]:
        return (f'distortion_model {model} takes {DISTORTION_MODELS[model]} coefficients, '
                f'distortion has {len(d)}: {d}')
    if not all(math.isfinite(v) for v in d):
        return f'distortion coefficients must be finite, got {d}'
    return None


TABLE = ParamTable('sim_node', (
    Param('physics_rate', _CFG.physics_rate, 'physics steps per second (Hz): the fixed integration step',
          1.0, 10000.0, read_only=True),
    Param('camera_rate', 30.0, 'camera frames per second (Hz)', 0.1, 1000.0, read_only=True),
    Param('odom_rate', 30.0, 'odom messages per second (Hz); the physics runs at physics_rate regardless',
          0.1, 1000.0, read_only=True),
    Param('cmd_timeout', _CFG.cmd_timeout, 'a command older than this stops the vehicle (s)', 1e-3, 3600.0),
    Param('use_stamped_cmd_vel', False, 'cmd_vel is geometry_msgs/TwistStamped (as Nav2 in Jazzy)',
          read_only=True),
    Param('vx_max', _CFG.limits.vx_max, 'saturation of the forward speed (m/s)', 0.001, 100.0),
    Param('vy_max', _CFG.limits.vy_max, 'saturation of the lateral speed (m/s, left positive)', 0.001, 100.0),
    Param('wz_max', _CFG.limits.wz_max, 'saturation of the yaw rate (rad/s)', 0.001, 100.0),
    Param('start_pose', _SC.start, 'start pose (x, y, psi) in odom; used at start and by reset', length=3),
    Param('goal_pose', _SC.goal, 'goal pose (x, y, psi) in odom: where camera/goal_image is taken',
          length=3, read_only=True),
    Param('plane', _SC.plane_coefficients, 'target wall a x + b y + c = 0 (vertical), [a, b, c]',
          length=3, read_only=True),
    Param('wall_center', _SC.wall_center, 'centre of the textured rectangle, on the wall (m); z = 0 is '
          "the height of base_link's origin (the camera's when camera_mount z is 0)", length=3,
          read_only=True),
    Param('wall_size', _SC.wall_size, 'width and height of the textured rectangle (m)', 0.001, 10000.0,
          length=2, read_only=True),
    Param('texture', DEFAULT_TEXTURE, 'a photo that scikit-image ships (motorcycle_left, astronaut, '
          'coffee, chelsea, ...) or an image file path', read_only=True),
    Param('world_file', '', 'a world file of textured rectangles (YAML, docs/simulator.md "World files") or '
          "the name of a shipped one (l_route); '' = the paper's single wall (plane, wall_center, wall_size, "
          'texture), which a world replaces', read_only=True),
    Param('background', 0, 'grey level of everything that is not the wall', 0, 255, read_only=True),
    Param('camera', _CAM.name, 'camera calibration: a published camera, or custom (custom_intrinsics and '
          'image_size)', choices=CAMERA_CHOICES, read_only=True),
    Param('custom_intrinsics', (_CAM.fx, _CAM.fy, _CAM.cx, _CAM.cy), 'fx, fy, cx, cy (px), for camera custom',
          length=4, read_only=True),
    Param('image_size', (_CAM.width, _CAM.height), 'width, height (px), for camera custom', 2, 100_000,
          length=2, read_only=True),
    Param('encoding', 'mono8', 'encoding of camera/image_raw and camera/goal_image (bgr8 frames need '
          'config/fastdds_large_images.xml)', choices=ENCODINGS),
    Param('noise_std', _CFG.noise_std, 'Gaussian pixel noise, standard deviation in grey levels (0: off)',
          0.0, 255.0),
    Param('drop_probability', _CFG.drop_probability, 'probability that a camera frame is not published',
          0.0, 1.0),
    Param('occlude_target', _CFG.occlude_target, 'render the background only (the target is hidden)'),
    Param('seed', _CFG.seed, 'seed of the noise and frame-drop generator', 0, 2**31 - 1, read_only=True),
    Param('odom_frame', 'odom', 'frame of odom and goal_pose (the world frame)', read_only=True),
    Param('base_frame', 'base_link', 'child frame of odom (the vehicle, REP-103: x forward, y left)',
          read_only=True),
    Param('camera_frame', 'camera_optical_frame', 'frame_id of the images and camera_info (x right, '
          'y down, z forward)', read_only=True),
    # The base's dynamics (docs/simulator.md, "The base"); the defaults are the ideal base.
    Param('actuation_delay', _BASE.actuation_delay, 'a command takes effect this long after it arrives '
          '(s); the timeout is delayed with it', 0.0, 10.0, read_only=True),
    Param('velocity_time_constant', _BASE.time_constant, 'first-order lag of the velocity [x, y, yaw] (s): '
          '63 % of a step after one time constant; 0: none', 0.0, 100.0, length=3),
    Param('max_accel', _BASE.max_accel, 'acceleration limit of the base [x, y, yaw] (m/s^2, rad/s^2), '
          f'speeding up and slowing down alike; {UNLIMITED_ACCEL:g}: unlimited', 0.001, UNLIMITED_ACCEL,
          length=3),
    Param('velocity_noise_std', _BASE.velocity_noise, 'random deviation of the velocity from its response '
          '[x, y, yaw], standard deviation (m/s, rad/s), correlated over the time constant, on axes with a '
          'non-zero target; 0: off',
          0.0, 10.0, length=3),
    # --- camera realism (issue 14 item 7; docs/simulator.md "Camera realism"): all off by default
    CAMERA_MOUNT,
    Param('distortion_model', 'none', 'lens distortion rendered and published in camera_info: none (ideal '
          'pinhole), plumb_bob (5 coefficients), rational_polynomial (8), equidistant (4)',
          choices=DISTORTION_CHOICES, read_only=True),
    Param('distortion', (0.0,) * 5, 'the distortion coefficients D of distortion_model (camera_info d)',
          read_only=True),
    Param('resolution', 'native', "image size: native (the camera's) or a 16:9 size with the camera's "
          'horizontal field of view', choices=RESOLUTION_CHOICES, read_only=True),
    Param('blur_sigma', 0.0, 'Gaussian blur of the image, standard deviation (px; 0: off)', 0.0, 50.0),
    Param('vignetting', 0.0, 'darkening of the farthest image corner (fraction; 0: off)', 0.0, 1.0),
    Param('exposure_gain', 0.0, 'amplitude of the slow gain drift (fraction; 0: off)', 0.0, 0.99),
    Param('exposure_offset', 0.0, 'amplitude of the slow offset drift (grey levels; 0: off)', 0.0, 255.0),
    Param('exposure_period', 10.0, 'period of the gain drift (s); the offset drifts 1.618 times slower',
          0.1, 3600.0),
    Param('publish_compressed', True, 'also publish camera/image_raw/compressed (encoded only while '
          'someone subscribes)', read_only=True),
    Param('compressed_codec', 'jpeg', 'codec of camera/image_raw/compressed', choices=CODECS),
    Param('jpeg_quality', DEFAULT_JPEG_QUALITY, 'JPEG quality of the compressed images', 1, 100),
    Param('png_level', DEFAULT_PNG_LEVEL, 'PNG compression level of the compressed images', 0, 9),
), rules=(_names_rule, _custom_camera_rule, _distortion_rule))


@dataclass(frozen=True)
class SimSettings:
    """Everything sim_node reads from its parameters."""

    scenario: Scenario
    sim: SimConfig
    start: tuple[float, float, float]
    camera_rate: float
    odom_rate: float
    encoding: str
    texture: str
    background: int
    odom_frame: str
    base_frame: str
    camera_frame: str
    use_stamped_cmd_vel: bool
    # --- camera realism
    mount: CameraMount = CameraMount()
    lens: Lens | None = None  # None: the ideal pinhole
    distortion_model: str = 'none'
    distortion: tuple[float, ...] = (0.0,) * 5
    publish_compressed: bool = True
    compressed_codec: str = 'jpeg'
    jpeg_quality: int = DEFAULT_JPEG_QUALITY
    png_level: int = DEFAULT_PNG_LEVEL
    world_file: str = ''  # '': the paper's single wall

    @classmethod
    def from_parameters(cls, p: Mapping) -> SimSettings:
        """Build from a complete name -> value mapping; ValueError names the offending parameter."""
        p = TABLE.validate(p)
        if p['camera'] == 'custom':
            fx, fy, cx, cy = (float(v) for v in p['custom_intrinsics'])
            width, height = (int(v) for v in p['image_size'])
            camera = CameraModel(fx, fy, cx, cy, width, height, 'custom')
        else:
            camera = CAMERAS[p['camera']]
        if p['resolution'] != 'native':
            camera = resized_camera(camera, *RESOLUTIONS[p['resolution']])

        def floats(name):
            return tuple(float(v) for v in p[name])

        scenario = Scenario(goal=floats('goal_pose'), start=floats('start_pose'),
                            plane_coefficients=floats('plane'), wall_center=floats('wall_center'),
                            wall_size=floats('wall_size'), camera=camera)
        scenario.plane  # noqa: B018 (validates the coefficients)
        sim = SimConfig(physics_rate=p['physics_rate'], cmd_timeout=p['cmd_timeout'],
                        limits=Limits(p['vx_max'], p['vy_max'], p['wz_max']),
                        noise_std=p['noise_std'], drop_probability=p['drop_probability'],
                        occlude_target=p['occlude_target'], seed=p['seed'],
                        base=BaseDynamics(p['actuation_delay'], floats('velocity_time_constant'),
                                          floats('max_accel'), floats('velocity_noise_std')),
                        blur_sigma=p['blur_sigma'], vignetting=p['vignetting'],
                        exposure_gain=p['exposure_gain'], exposure_offset=p['exposure_offset'],
                        exposure_period=p['exposure_period'])
        model, d = p['distortion_model'], tuple(float(v) for v in p['distortion'])
        # All-zero coefficients are the pinhole (nothing remapped), as core/lens.py reads them.
        lens = None if model == 'none' else Lens.from_fields(
            camera.width, camera.height, model, d, camera.K.reshape(-1))
        return cls(scenario, sim, scenario.start, p['camera_rate'], p['odom_rate'], p['encoding'],
                   p['texture'], p['background'], p['odom_frame'], p['base_frame'], p['camera_frame'],
                   p['use_stamped_cmd_vel'],
                   mount=CameraMount.from_sequence(p['camera_mount']),
                   lens=None if lens is None or lens.is_pinhole else lens,
                   distortion_model=model, distortion=d, publish_compressed=p['publish_compressed'],
                   compressed_codec=p['compressed_codec'], jpeg_quality=p['jpeg_quality'],
                   png_level=p['png_level'], world_file=p['world_file'].strip())


def world_path(world_file: str) -> Path | None:
    """The file the world_file parameter names: a path, or a shipped world's name; None for ''.

    A bare name (no folder, no suffix) that is not a file is looked up as config/worlds/NAME.yaml
    (installed share directory, else the source tree).

    Raises:
        FileNotFoundError: neither exists; the message names the parameter and where it looked.
    """
    name = world_file.strip()
    if not name:
        return None
    path = Path(name).expanduser()
    if path.is_file():
        return path
    if path.name == name and not path.suffix:
        try:
            return config_file(f'worlds/{name}.yaml')
        except FileNotFoundError as e:
            raise FileNotFoundError(f'world_file {name!r} is neither a file nor a shipped world: '
                                    f'{e}') from None
    raise FileNotFoundError(f'world_file {name!r}: no such file')


def load_sim_world(world_file: str) -> World | None:
    """The world of the world_file parameter, validated and its images loaded; None for ''."""
    path = world_path(world_file)
    return None if path is None else load_world(path)
