"""World files: scenes of several textured rectangles for the simulator (docs/simulator.md).

A world is a list of textured rectangles, each with a pose in the world frame, a size and an
image, plus an optional floor and an optional route (poses for demos; the simulator does not
use it). `load_world` reads and validates a YAML world file; every refusal is a WorldFileError
(a ValueError) that names the file, the rectangle and the field, so a file written by another
program can be fixed from the message alone. `World.textured_rects` gives what
core/render.py's WorldRenderer draws.

The rectangle frame: a rectangle's orientation [roll, pitch, yaw] (radians) turns the world
axes into its own, R = Rz(yaw) Ry(pitch) Rx(roll) (camera_mount's convention). Its x axis is
the normal of the textured face (the photo is seen from the side x points to), its y axis the
texture's column direction (to the right of a viewer facing it) and its z axis the texture's
up, so orientation [0, 0, yaw] is a vertical wall whose textured face looks toward yaw.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dhc_ros.core.camera_mount import rot_x, rot_y, rot_z
from dhc_ros.core.render import DEFAULT_TEXTURE, PHOTOS, TexturedRect, load_texture
from dhc_ros.core.scenario import Scenario

__all__ = ['FORMAT_VERSION', 'Floor', 'Rectangle', 'World', 'WorldFileError', 'load_world', 'paper_world',
           'world_from_mapping']

FORMAT_VERSION = 1
_TOP_KEYS = ('version', 'description', 'rectangles', 'floor', 'route')
_RECT_KEYS = ('name', 'position', 'orientation', 'size', 'image')
_FLOOR_KEYS = ('image', 'z', 'center', 'size')
# Beyond these a world is a typo, not a scene (metres).
_MAX_COORD = 1e6
_MAX_SIZE = 1e4
FLOOR_NAME = 'floor'


class WorldFileError(ValueError):
    """A world file that cannot be used; the message names the file, the rectangle and the field."""


@dataclass(frozen=True)
class Rectangle:
    """One textured rectangle: pose in the world, size and image, as the file gives them.

    Attributes:
        name: unique within the world.
        position: its centre (x, y, z) in the world frame, metres.
        orientation: (roll, pitch, yaw), radians: R_world_rect = Rz(yaw) Ry(pitch) Rx(roll).
        size: (width along its y axis, height along its z axis), metres.
        image: a photo name of core/render.py's PHOTOS or an image file path (a relative path
            is relative to the world file's folder).
    """

    name: str
    position: tuple[float, float, float]
    orientation: tuple[float, float, float]
    size: tuple[float, float]
    image: str

    def rotation(self) -> np.ndarray:
        """R_world_rect, shape (3, 3): the rectangle's axes (face normal, right, up) as columns."""
        roll, pitch, yaw = self.orientation
        return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


@dataclass(frozen=True)
class Floor:
    """A horizontal textured rectangle, face up: the ground under the walls.

    Attributes:
        image: as a rectangle's.
        z: its height in the world frame (m; world z = 0 is base_link's origin, so a floor is
            below it, e.g. -0.3).
        center: (x, y) of its centre.
        size: (length along x, length along y), metres. The texture's columns run along +y and
            its rows along +x.
    """

    image: str
    z: float
    center: tuple[float, float]
    size: tuple[float, float]

    def rectangle(self) -> Rectangle:
        """The floor as a Rectangle named 'floor' (pitched -90 degrees: its face looks up)."""
        return Rectangle(FLOOR_NAME, (self.center[0], self.center[1], self.z), (0.0, -math.pi / 2, 0.0),
                         (self.size[1], self.size[0]), self.image)


@dataclass(frozen=True)
class World:
    """A scene of textured rectangles (see the module docstring for the frames).

    Attributes:
        rectangles: the walls (at least one).
        floor: an optional floor.
        route: optional poses (x, y, psi) of base_link along a path through the world, for
            demos and tests; the simulator does not use them.
        description: free text.
        source: the file it came from (for messages).
    """

    rectangles: tuple[Rectangle, ...]
    floor: Floor | None = None
    route: tuple[tuple[float, float, float], ...] = ()
    description: str = ''
    source: str = '<world>'
    _textures: dict = field(default_factory=dict, compare=False, repr=False)

    def surfaces(self) -> tuple[Rectangle, ...]:
        """Every rectangle to draw: the walls, then the floor if there is one."""
        return self.rectangles + ((self.floor.rectangle(),) if self.floor is not None else ())

    def walls(self) -> list[tuple[tuple[float, float], tuple[float, float]]]:
        """The vertical rectangles' ends on the ground, ((x0, y0), (x1, y1)) each (for figures)."""
        out = []
        for r in self.rectangles:
            right = r.rotation()[:, 1]  # the rectangle's width axis
            if abs(right[2]) > 1e-6:
                continue  # not vertical: no line on the ground
            half = 0.5 * r.size[0] * right[:2]
            (x, y) = r.position[:2]
            out.append(((float(x - half[0]), float(y - half[1])), (float(x + half[0]), float(y + half[1]))))
        return out

    def textured_rects(self) -> list[TexturedRect]:
        """The rectangles with their textures loaded, for WorldRenderer (each image loaded once)."""
        out = []
        for i, r in enumerate(self.surfaces()):
            what = _what(self.source, i, r.name, 'image', floor=i == len(self.rectangles))
            out.append(TexturedRect(r.name, r.position, r.rotation(), r.size, self._texture(r.image, what)))
        return out

    def _texture(self, image: str, what: str) -> np.ndarray:
        if image not in self._textures:
            base = Path(self.source).parent if self.source != '<world>' else Path.cwd()
            resolved = image if image in PHOTOS else str(base / Path(image).expanduser())
            try:
                self._textures[image] = load_texture(resolved)
            except (OSError, ValueError) as e:
                raise WorldFileError(f'{what}: {e}') from None
        return self._textures[image]


def _what(source: str, index: int | None, name: str | None, key: str, floor: bool = False) -> str:
    """'FILE: rectangle 2 (end_wall): size', the prefix of every message."""
    if floor:
        return f'{source}: floor: {key}'
    if index is None:
        return f'{source}: {key}'
    return f'{source}: rectangle {index} ({name if name else "unnamed"}): {key}'


def _numbers(value, n: int, what: str, *, positive: bool = False, limit: float = _MAX_COORD) -> tuple:
    """The n finite numbers of a list (bools refused), each |v| <= limit, and > 0 if positive."""
    ok = isinstance(value, (list, tuple)) and len(value) == n and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    if ok:
        vals = tuple(float(v) for v in value)
        ok = all(math.isfinite(v) and abs(v) <= limit and (v > 0 or not positive) for v in vals)
    if not ok:
        kind = f'positive numbers up to {limit:g}' if positive else f'finite numbers within +-{limit:g}'
        raise WorldFileError(f'{what}: must be a list of {n} {kind}, got {value!r}')
    return vals


def _number(value, what: str) -> float:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or abs(
            value) > _MAX_COORD:
        raise WorldFileError(f'{what}: must be a finite number within +-{_MAX_COORD:g}, got {value!r}')
    return float(value)


def _image(value, what: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise WorldFileError(f'{what}: must be a photo name ({", ".join(sorted(PHOTOS))}) or an image '
                             f'file path, got {value!r}')
    return value.strip()


def _keys(entry, allowed: tuple, required: tuple, what: str) -> None:
    if not isinstance(entry, Mapping):
        raise WorldFileError(f'{what}: must be a mapping with {", ".join(allowed)}, got {entry!r}')
    unknown = [k for k in entry if k not in allowed]
    if unknown:
        raise WorldFileError(f'{what}: unknown field {unknown[0]!r} (the fields are {", ".join(allowed)})')
    missing = [k for k in required if k not in entry]
    if missing:
        raise WorldFileError(f'{what}: field {missing[0]!r} is missing')


def _rectangle(entry, index: int, source: str, names: set) -> Rectangle:
    name = entry.get('name') if isinstance(entry, Mapping) else None
    label = name if isinstance(name, str) else None
    _keys(entry, _RECT_KEYS, ('name', 'position', 'size', 'image'), _what(source, index, label, 'fields'))
    if not isinstance(name, str) or not name.strip():
        raise WorldFileError(f'{_what(source, index, None, "name")}: must be a non-empty string, '
                             f'got {name!r}')
    name = name.strip()
    if name in names or name == FLOOR_NAME:
        raise WorldFileError(f'{_what(source, index, name, "name")}: {name!r} is used twice'
                             + (' (the floor is named floor)' if name == FLOOR_NAME else ''))
    names.add(name)

    def at(key):
        return _what(source, index, name, key)

    return Rectangle(name, _numbers(entry['position'], 3, at('position')),
                     _numbers(entry.get('orientation', [0.0, 0.0, 0.0]), 3, at('orientation'), limit=100.0),
                     _numbers(entry['size'], 2, at('size'), positive=True, limit=_MAX_SIZE),
                     _image(entry['image'], at('image')))


def _floor(entry, source: str) -> Floor:
    def at(key):
        return _what(source, None, None, key, floor=True)

    _keys(entry, _FLOOR_KEYS, ('image', 'z', 'size'), at('fields'))
    return Floor(_image(entry['image'], at('image')), _number(entry['z'], at('z')),
                 _numbers(entry.get('center', [0.0, 0.0]), 2, at('center')),
                 _numbers(entry['size'], 2, at('size'), positive=True, limit=_MAX_SIZE))


def world_from_mapping(data, source: str = '<world>') -> World:
    """A World from the parsed YAML of a world file (a mapping), validated.

    Images are not loaded here (see load_world, or World.textured_rects).

    Raises:
        WorldFileError: a field is missing, unknown or wrong; the message names `source`, the
            rectangle (its index in the list, from 0, and its name) and the field.
    """
    _keys(data, _TOP_KEYS, ('rectangles',), _what(source, None, None, 'top level'))
    version = data.get('version', FORMAT_VERSION)
    if version != FORMAT_VERSION or isinstance(version, bool):
        raise WorldFileError(f'{_what(source, None, None, "version")}: this is format {FORMAT_VERSION}, '
                             f'got {version!r}')
    description = data.get('description', '')
    if not isinstance(description, str):
        raise WorldFileError(f'{_what(source, None, None, "description")}: must be text, got {description!r}')
    rects = data['rectangles']
    if not isinstance(rects, list) or not rects:
        raise WorldFileError(f'{_what(source, None, None, "rectangles")}: must be a non-empty list, '
                             f'got {rects!r}')
    names: set = set()
    rectangles = tuple(_rectangle(e, i, source, names) for i, e in enumerate(rects))
    floor = _floor(data['floor'], source) if data.get('floor') is not None else None
    route = data.get('route', [])
    if not isinstance(route, list):
        raise WorldFileError(f'{_what(source, None, None, "route")}: must be a list of [x, y, psi], '
                             f'got {route!r}')
    poses = tuple(_numbers(p, 3, _what(source, None, None, f'route[{i}]')) for i, p in enumerate(route))
    return World(rectangles, floor, poses, description, source)


def load_world(path) -> World:
    """Read, validate and load a YAML world file (its images included, each once).

    Raises:
        FileNotFoundError: no such file.
        WorldFileError: not YAML, or a bad field (named with the file, rectangle and field), or
            an image that is neither a known photo nor a readable image file.
    """
    import yaml

    p = Path(path).expanduser()
    if not p.is_file():
        raise FileNotFoundError(f'world file {str(p)!r} not found')
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as e:
        raise WorldFileError(f'{p}: not valid YAML: {e}') from None
    world = world_from_mapping(data, str(p))
    world.textured_rects()  # every image is checked (and cached) now, not at the first frame
    return world


def paper_world(scenario: Scenario | None = None) -> World:
    """The scenario's single wall (default: the paper's) as a World of one rectangle.

    The rectangle faces the goal side, as PlaneRenderer's one-sided target does; its image
    is the default texture.
    """
    sc = scenario or Scenario()
    plane = sc.plane
    normal = np.asarray(plane.normal_w, dtype=float)
    side = plane.signed_distance([sc.goal[0], sc.goal[1], 0.0])
    front = np.sign(side) * normal
    centre = np.asarray(sc.wall_center, dtype=float)
    centre = centre - plane.signed_distance(centre) * normal
    yaw = math.atan2(front[1], front[0])
    wall = Rectangle('wall', tuple(float(v) for v in centre), (0.0, 0.0, yaw),
                     tuple(float(v) for v in sc.wall_size), DEFAULT_TEXTURE)
    return World((wall,), description="the paper's wall (Section IV)", source='<paper>')
