"""Camera view of a textured plane: the simulator's image of the target wall.

The wall is a rectangle on the scenario's vertical plane, centred at `wall_center` with size
`wall_size` = (width, height) in metres, carrying a photograph as its texture. A pinhole
camera with the scenario's intrinsics K is rigidly mounted on the vehicle (a CameraMount, see
dhc_ros.core.camera_mount): with the identity mount (the default) it sits at the vehicle origin
at height z = 0 and looks along the vehicle's x axis (frames as in dhc_ros.core.homography).
World z = 0 is the height of the vehicle's origin (base_link), so a mount with z > 0 puts the
optical centre that far above it, and `wall_center`'s z is measured from the same origin.
The camera pose in the world is the vehicle pose (x, y, psi on the ground) composed with the
mount: R_world_optical = Rz(psi) R_base_optical, c = (x, y, 0) + Rz(psi) t_mount.

Each texture pixel (u, v) maps to a wall point by an affine map A, and a wall point to an
image pixel by K [R^T | -R^T c]; together they form the plane-induced homography
T = K R^T [a_u, a_v, a_0 - c] (texture pixels -> image pixels), and the frame is one
cv2.warpPerspective. Pixel centres sit at integer coordinates, as in OpenCV and in K.

The texture is printed on the side of the wall that faces the scenario's goal pose; from the
other side the wall shows the background (a one-sided target). When part of the wall is
behind the camera the warp alone would also paint the mirror image of that part, so the
wall polygon is clipped against a near plane and only pixels inside its projection are kept.

WorldRenderer draws a world of several such rectangles (TexturedRect, built by core/world.py
from a world file), each with its own pose and texture, nearest surface first per pixel (a
z-buffer of inverse depth); PlaneRenderer stays the paper's single wall, its images unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from dhc_ros.core.camera_mount import CameraMount, rot_z
from dhc_ros.core.homography import camera_rotation
from dhc_ros.core.scenario import CameraModel, Scenario

__all__ = ['DEFAULT_TEXTURE', 'PHOTOS', 'RESOLUTIONS', 'PlaneRenderer', 'TexturedRect', 'WorldRenderer',
           'load_texture', 'resized_camera']

# Image sizes sim_node offers besides the camera's own (`resolution` parameter).
RESOLUTIONS = {'1280x720': (1280, 720), '1920x1080': (1920, 1080)}

# Photographs that scikit-image ships inside its wheel (no download), with the function and
# the item of its result. Licences are stated in each function's docstring in skimage.data.
PHOTOS = {
    'astronaut': ('astronaut', None),
    'coffee': ('coffee', None),
    'chelsea': ('chelsea', None),
    'rocket': ('rocket', None),
    'hubble_deep_field': ('hubble_deep_field', None),
    'immunohistochemistry': ('immunohistochemistry', None),
    'motorcycle_left': ('stereo_motorcycle', 0),
    'motorcycle_right': ('stereo_motorcycle', 1),
    'camera': ('camera', None),
    'brick': ('brick', None),
    'grass': ('grass', None),
    'gravel': ('gravel', None),
}
# Textured over most of its area and not repetitive, so features are found and matched
# across the whole wall: it gave the most and best-spread ORB inliers between the goal and
# start views of the paper's scenario among the shipped photos (Middlebury 2014 stereo set).
DEFAULT_TEXTURE = 'motorcycle_left'

# Wall points closer than this to the camera plane (metres) are not drawn: their projection
# is unbounded and they cover at most a few pixels.
_NEAR = 1e-3


def load_texture(name_or_path: str) -> np.ndarray:
    """Load a texture: a scikit-image photo name (see PHOTOS) or an image file path.

    Returns:
        The image as BGR uint8, shape (H, W, 3).

    Raises:
        FileNotFoundError: the name is not a known photo and no such file exists.
        ValueError: the file exists but cannot be decoded as an image, or is too small.
    """
    if not isinstance(name_or_path, str) or not name_or_path:
        raise ValueError(f'texture must be a photo name or a file path, got {name_or_path!r}')
    if name_or_path in PHOTOS:
        import skimage.data

        func, item = PHOTOS[name_or_path]
        img = getattr(skimage.data, func)()
        if item is not None:
            img = img[item]
        img = np.asarray(img)
        if img.ndim == 2:
            bgr = cv2.cvtColor(img.astype(np.uint8), cv2.COLOR_GRAY2BGR)
        else:
            bgr = cv2.cvtColor(img[..., :3].astype(np.uint8), cv2.COLOR_RGB2BGR)
    else:
        path = Path(name_or_path).expanduser()
        if not path.is_file():
            raise FileNotFoundError(
                f'texture {name_or_path!r} is neither a file nor a known photo '
                f'({", ".join(sorted(PHOTOS))})')
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f'texture file {str(path)!r} cannot be decoded as an image')
    if bgr.shape[0] < 2 or bgr.shape[1] < 2:
        raise ValueError(f'texture {name_or_path!r} is too small: {bgr.shape[1]}x{bgr.shape[0]}')
    return np.ascontiguousarray(bgr)


def resized_camera(camera: CameraModel, width: int, height: int) -> CameraModel:
    """The camera at another image size with the same horizontal field of view.

    The image is scaled by s = width / camera.width about its edges (pixel centres at integer
    coordinates, so a continuous coordinate is u + 0.5: fx' = s fx, cx' = s (cx + 0.5) - 0.5),
    then cropped (or extended) symmetrically to `height` rows: a 4:3 camera at 16:9 keeps its
    horizontal field of view and loses the top and bottom, as a 16:9 sensor behind the same lens.
    """
    if int(width) < 2 or int(height) < 2:
        raise ValueError(f'an image size is at least 2x2, got {width}x{height}')
    s = int(width) / camera.width
    crop = (s * camera.height - int(height)) / 2.0
    return CameraModel(s * camera.fx, s * camera.fy, s * (camera.cx + 0.5) - 0.5,
                       s * (camera.cy + 0.5) - 0.5 - crop, int(width), int(height),
                       f'{camera.name}@{int(width)}x{int(height)}')


def _clip_polygon(poly: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Sutherland-Hodgman: the part of a convex polygon (N, D) with normal . p >= offset."""
    if len(poly) == 0:
        return poly
    side = poly @ normal - offset
    if np.all(side >= 0):
        return poly  # wholly inside: the loop below would copy it unchanged
    out = []
    for i in range(len(poly)):
        j = (i + 1) % len(poly)
        p, q, sp, sq = poly[i], poly[j], side[i], side[j]
        if sp >= 0:
            out.append(p)
        if (sp >= 0) != (sq >= 0):
            out.append(p + (q - p) * (sp / (sp - sq)))
    return np.array(out).reshape(-1, poly.shape[1])


def _checked_camera(rotation, centre) -> tuple[np.ndarray, np.ndarray]:
    """A full camera pose, validated: R_world_optical (3, 3) and the optical centre (3,)."""
    rot = np.asarray(rotation, dtype=float)
    c = np.asarray(centre, dtype=float)
    if rot.shape != (3, 3) or not np.all(np.isfinite(rot)) or not np.allclose(
            rot.T @ rot, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
        raise ValueError(f'a camera rotation is a finite proper rotation (3, 3), got {rotation!r}')
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ValueError(f'a camera centre is a finite (x, y, z), got {centre!r}')
    return rot, c


def _mounted_camera_pose(mount: CameraMount, r_base_optical: np.ndarray, t_base: np.ndarray,
                         pose) -> tuple[np.ndarray, np.ndarray]:
    """The mounted camera at vehicle pose (x, y, psi): (R_world_optical, optical centre)."""
    p = np.asarray(pose, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f'a pose is a finite (x, y, psi), got {pose!r}')
    if mount.is_identity:
        # The identity mount keeps the original arithmetic: the same images bit for bit.
        return camera_rotation(p[2]), np.array([p[0], p[1], 0.0])
    rz = rot_z(p[2])
    return rz @ r_base_optical, np.array([p[0], p[1], 0.0]) + rz @ t_base


def _image_rect(size: tuple[int, int]) -> list[tuple[np.ndarray, float]]:
    """The image's edges as half-planes normal . p >= offset (pixel centres at integers)."""
    w, h = size
    return [(np.array([1.0, 0.0]), -0.5), (np.array([-1.0, 0.0]), -(w - 0.5)),
            (np.array([0.0, 1.0]), -0.5), (np.array([0.0, -1.0]), -(h - 0.5))]


def _image_polygon(corners_w: np.ndarray, rot: np.ndarray, c: np.ndarray, k: np.ndarray,
                   image_rect) -> np.ndarray:
    """Image polygon (N, 2) of a convex world polygon (M, 3): near-clipped, then clipped to the image.

    Empty (0, 2) when no part of it is in front of the camera inside the image.
    """
    cam = (corners_w - c) @ rot  # rows: corners in the camera frame
    cam = _clip_polygon(cam, np.array([0.0, 0.0, 1.0]), _NEAR)
    if len(cam) < 3:
        return np.zeros((0, 2))
    pix = cam @ k.T
    poly = pix[:, :2] / pix[:, 2:3]
    for normal, offset in image_rect:
        poly = _clip_polygon(poly, normal, offset)
        if len(poly) < 3:
            return np.zeros((0, 2))
    return poly


def _warp_texture(tex: np.ndarray, work: np.ndarray, t: np.ndarray, depth: np.ndarray,
                  size: tuple[int, int], bg: tuple) -> np.ndarray:
    """The full-frame warp of one textured plane by T, its part behind the camera blanked.

    `depth` holds the camera depths of the rectangle's corners; `work` is a scratch array of
    the texture's shape.
    """
    if not np.all(depth > _NEAR):
        # The warp maps every pixel to where its line (not ray) meets the plane, so texture
        # behind the camera would show up mirrored. Depth is affine in texture pixels
        # (row 3 of T), so blank the texture's behind part, a convex polygon, instead.
        th, tw = tex.shape[:2]
        rect = np.array([[-1.0, -1.0], [tw, -1.0], [tw, th], [-1.0, th]])
        behind = _clip_polygon(rect, -t[2, :2], t[2, 2] - _NEAR)
        np.copyto(work, tex)
        tex = work
        if len(behind) >= 3:
            # 8 fractional bits keep the polygon's edges where the clip put them.
            cv2.fillConvexPoly(tex, np.round(behind * 256).astype(np.int32), bg,
                               lineType=cv2.LINE_8, shift=8)
    return cv2.warpPerspective(tex, t, size, flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=bg)


class PlaneRenderer:
    """Renders the scenario's textured wall as the scenario's pinhole camera sees it.

    The methods taking `pose` take the vehicle pose (x, y, psi) and look through the mounted
    camera; render_camera() takes any full camera pose.

    Args:
        scenario: plane, wall rectangle, goal (which fixes the textured side) and camera.
        texture: BGR uint8 image, shape (H, W, 3), stretched over the wall rectangle.
        background: grey level 0..255 of everything that is not the wall.
        mount: the camera's pose on the vehicle (default: the identity mount).
    """

    def __init__(self, scenario: Scenario, texture: np.ndarray, background: int = 0,
                 mount: CameraMount | None = None):
        tex = np.asarray(texture)
        if tex.ndim != 3 or tex.shape[2] != 3 or tex.dtype != np.uint8:
            raise ValueError(f'texture must be uint8 (H, W, 3), got {tex.dtype} {tex.shape}')
        if tex.shape[0] < 2 or tex.shape[1] < 2:
            raise ValueError(f'texture is too small: {tex.shape}')
        if not 0 <= int(background) <= 255:
            raise ValueError(f'background must be a grey level 0..255, got {background}')
        width, height = (float(v) for v in scenario.wall_size)
        if not (np.isfinite(width) and np.isfinite(height) and width > 0 and height > 0):
            raise ValueError(f'wall_size must be positive, got {scenario.wall_size}')
        if mount is not None and not isinstance(mount, CameraMount):
            raise ValueError(f'mount must be a CameraMount, got {type(mount).__name__}')
        self.mount = mount or CameraMount()
        self._r_base_optical = self.mount.rotation_optical()
        self._t_base = self.mount.translation
        self.scenario = scenario
        self.texture = np.ascontiguousarray(tex)
        self.background = int(background)
        self.camera = scenario.camera
        self.K = scenario.camera.K
        self.size = (int(scenario.camera.width), int(scenario.camera.height))

        plane = scenario.plane
        normal = np.asarray(plane.normal_w, dtype=float)
        if abs(normal[2]) > 1e-9:
            raise ValueError(f'the wall plane must be vertical, normal {normal}')
        centre = np.asarray(scenario.wall_center, dtype=float)
        if centre.shape != (3,) or not np.all(np.isfinite(centre)):
            raise ValueError(f'wall_center must be a finite (x, y, z), got {scenario.wall_center}')
        off = plane.signed_distance(centre)
        if abs(off) > 1e-3:
            raise ValueError(f'wall_center {tuple(centre)} is {off:.4f} m off the plane')
        centre = centre - off * normal
        goal_side = plane.signed_distance([scenario.goal[0], scenario.goal[1], 0.0])
        if abs(goal_side) < 1e-9:
            raise ValueError('the goal camera lies on the wall plane')
        # Unit normal of the textured face, pointing toward the goal side.
        self._front = np.sign(goal_side) * normal
        self._plane = plane
        # A viewer facing the texture looks along -front; its right is (-front) x up, and the
        # texture's rows run downward, so the photo is seen unmirrored and upright.
        e_u = np.cross(-self._front, [0.0, 0.0, 1.0])
        e_v = np.array([0.0, 0.0, -1.0])
        th, tw = self.texture.shape[:2]
        su, sv = width / tw, height / th
        origin = centre + (0.5 * su - width / 2) * e_u + (0.5 * sv - height / 2) * e_v
        # Texture pixel (u, v, 1) -> world point, shape (3, 3) with columns a_u, a_v, a_0.
        self._affine = np.column_stack([su * e_u, sv * e_v, origin])
        half_w, half_h = width / 2, height / 2
        self.corners_w = np.array([centre + sx * half_w * e_u + sy * half_h * e_v
                                   for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
        # Grey images are rendered from a grey texture: a third of the work of colour.
        self._textures = {False: self.texture, True: cv2.cvtColor(self.texture, cv2.COLOR_BGR2GRAY)}
        self._work = {m: np.empty_like(t) for m, t in self._textures.items()}
        self._blank = np.full((self.size[1], self.size[0], 3), self.background, np.uint8)
        self._image_rect = _image_rect(self.size)

    def camera_pose(self, pose) -> tuple[np.ndarray, np.ndarray]:
        """The mounted camera at vehicle pose (x, y, psi): (R_world_optical, optical centre).

        R_world_optical (3, 3) has the optical axes (x right, y down, z forward) as columns in
        world coordinates; the centre is a world point (3,).
        """
        return _mounted_camera_pose(self.mount, self._r_base_optical, self._t_base, pose)

    @staticmethod
    def _checked(rotation, centre) -> tuple[np.ndarray, np.ndarray]:
        return _checked_camera(rotation, centre)

    def faces_texture(self, pose) -> bool:
        """Whether the camera centre is on the textured side of the wall plane."""
        return self._faces(self.camera_pose(pose)[1])

    def _faces(self, c: np.ndarray) -> bool:
        return float(np.dot(self._front, c) - np.dot(self._front, self.corners_w[0])) > 1e-9

    def texture_homography(self, pose) -> np.ndarray:
        """Plane-induced homography texture pixels -> image pixels at pose, shape (3, 3).

        Valid for wall points in front of the camera; normalised so that T[2, 2] is the depth
        of the texture's pixel (0, 0) centre (its sign tells front from behind).
        """
        return self._texture_homography(*self.camera_pose(pose))

    def _texture_homography(self, rot: np.ndarray, c: np.ndarray) -> np.ndarray:
        a = self._affine.copy()
        a[:, 2] -= c
        return self.K @ rot.T @ a

    def visible_polygon(self, pose) -> np.ndarray:
        """Image polygon (N, 2) of the wall part in front of the camera, clipped to the image.

        Empty (0, 2) when nothing of the textured face is visible.
        """
        return self._visible_polygon(*self.camera_pose(pose))

    def _visible_polygon(self, rot: np.ndarray, c: np.ndarray) -> np.ndarray:
        if not self._faces(c):
            return np.zeros((0, 2))
        return _image_polygon(self.corners_w, rot, c, self.K, self._image_rect)

    def coverage(self, pose) -> float:
        """Fraction of the image area that shows the wall at pose, 0..1."""
        poly = self.visible_polygon(pose)
        if len(poly) < 3:
            return 0.0
        x, y = poly[:, 0], poly[:, 1]
        area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
        return float(area / (self.size[0] * self.size[1]))

    def blank(self, mono: bool = False) -> np.ndarray:
        """An image of background only: BGR (height, width, 3), or (height, width) if mono."""
        return np.ascontiguousarray(self._blank[..., 0]) if mono else self._blank.copy()

    def render(self, pose, mono: bool = False) -> np.ndarray:
        """The image of the mounted camera at vehicle pose (x, y, psi).

        Returns:
            uint8 BGR of shape (height, width, 3), or grey (height, width) if mono (rendered
            from the grey texture; within one grey level of converting the colour image).
        """
        return self._render(*self.camera_pose(pose), mono)

    def render_camera(self, rotation, centre, mono: bool = False) -> np.ndarray:
        """The image of a camera at any pose: R_world_optical (3, 3) and its centre (3,)."""
        return self._render(*self._checked(rotation, centre), mono)

    def _render(self, rot: np.ndarray, c: np.ndarray, mono: bool) -> np.ndarray:
        if not self._faces(c):
            return self.blank(mono)
        depth = (self.corners_w - c) @ rot[:, 2]
        if np.all(depth <= _NEAR):
            return self.blank(mono)
        t = self._texture_homography(rot, c)
        bg = (self.background,) * (1 if mono else 3)
        return _warp_texture(self._textures[mono], self._work[mono], t, depth, self.size, bg)


# --- worlds of several textured rectangles -------------------------------------------------
@dataclass(frozen=True, eq=False)
class TexturedRect:
    """One textured rectangle of a world, as WorldRenderer takes it (core/world.py builds them).

    Attributes:
        name: a name for messages and labels.
        center: the rectangle's centre in the world (x, y, z), metres.
        rotation: R_world_rect, shape (3, 3): the rectangle's axes in world coordinates as
            columns. x is the normal of the textured face (the texture is seen from the side x
            points to), y the direction of the texture's columns (to the right of a viewer
            facing the texture), z its up direction (the texture's rows run along -z), so the
            photo is seen unmirrored and upright.
        size: (width along y, height along z), metres.
        texture: BGR uint8, shape (H, W, 3), stretched over the rectangle.
    """

    name: str
    center: tuple[float, float, float]
    rotation: np.ndarray
    size: tuple[float, float]
    texture: np.ndarray


class _Surface:
    """A TexturedRect prepared for rendering: texture map, corners and plane (n . X = offset)."""

    def __init__(self, rect: TexturedRect):
        tex = np.asarray(rect.texture)
        if tex.ndim != 3 or tex.shape[2] != 3 or tex.dtype != np.uint8 or min(tex.shape[:2]) < 2:
            raise ValueError(f'rectangle {rect.name!r}: texture must be uint8 (H, W, 3), at least 2x2, '
                             f'got {tex.dtype} {tex.shape}')
        rot = np.asarray(rect.rotation, dtype=float)
        if rot.shape != (3, 3) or not np.all(np.isfinite(rot)) or not np.allclose(
                rot.T @ rot, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
            raise ValueError(f'rectangle {rect.name!r}: rotation must be a proper rotation (3, 3), '
                             f'got {rect.rotation!r}')
        centre = np.asarray(rect.center, dtype=float)
        if centre.shape != (3,) or not np.all(np.isfinite(centre)):
            raise ValueError(f'rectangle {rect.name!r}: center must be a finite (x, y, z), '
                             f'got {rect.center!r}')
        width, height = (float(v) for v in rect.size)
        if not (np.isfinite(width) and np.isfinite(height) and width > 0 and height > 0):
            raise ValueError(f'rectangle {rect.name!r}: size must be positive, got {rect.size!r}')
        self.name = rect.name
        self.normal = rot[:, 0].copy()
        self.offset = float(self.normal @ centre)
        e_u, e_v = rot[:, 1], -rot[:, 2]
        th, tw = tex.shape[:2]
        su, sv = width / tw, height / th
        # The same texture map as PlaneRenderer's: pixel centres of the texture at integers.
        origin = centre + (0.5 * su - width / 2) * e_u + (0.5 * sv - height / 2) * e_v
        self.affine = np.column_stack([su * e_u, sv * e_v, origin])
        self.corners = np.array([centre + sx * width / 2 * e_u + sy * height / 2 * e_v
                                 for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
        tex = np.ascontiguousarray(tex)
        self.textures = {False: tex, True: cv2.cvtColor(tex, cv2.COLOR_BGR2GRAY)}
        self.work = {m: np.empty_like(t) for m, t in self.textures.items()}

    def side(self, c: np.ndarray) -> float:
        """Signed distance of a point from the plane, positive on the textured side."""
        return float(self.normal @ c - self.offset)

    def homography(self, k: np.ndarray, rot: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Texture pixels -> image pixels, shape (3, 3): K R^T [a_u, a_v, a_0 - c]."""
        a = self.affine.copy()
        a[:, 2] -= c
        return k @ rot.T @ a


class WorldRenderer:
    """Renders a world of textured rectangles as the (mounted) pinhole camera sees it.

    Every rectangle in front of the camera and inside its view is drawn; per pixel the nearest
    surface wins (a z-buffer of inverse depth, which for a plane is affine in the pixel
    coordinates: 1/z = n_c . K^-1 [u, v, 1] / d_c for the plane n_c . X = d_c in the camera
    frame). A rectangle is textured on the face its x axis points to; seen from behind it is an
    untextured surface of the background level that still hides what lies behind it. Rectangles
    behind the camera or outside the view are culled by their corners, all at once. When a
    frame shows one textured face and nothing else, the image is the same single warp as
    PlaneRenderer's (a wall partly behind the camera included).

    Args:
        rects: the rectangles (at least one).
        camera: intrinsics and image size.
        background: grey level 0..255 of everything that shows no rectangle.
        mount: the camera's pose on the vehicle (default: the identity mount).
    """

    def __init__(self, rects, camera: CameraModel, background: int = 0, mount: CameraMount | None = None):
        rects = tuple(rects)
        if not rects or not all(isinstance(r, TexturedRect) for r in rects):
            raise ValueError('a world needs at least one TexturedRect')
        if not 0 <= int(background) <= 255:
            raise ValueError(f'background must be a grey level 0..255, got {background}')
        if mount is not None and not isinstance(mount, CameraMount):
            raise ValueError(f'mount must be a CameraMount, got {type(mount).__name__}')
        self.rects = rects
        self.names = tuple(r.name for r in rects)
        self.mount = mount or CameraMount()
        self._r_base_optical = self.mount.rotation_optical()
        self._t_base = self.mount.translation
        self.camera = camera
        self.K = camera.K
        self.background = int(background)
        self.size = (int(camera.width), int(camera.height))
        self._surfaces = [_Surface(r) for r in rects]
        # Every rectangle's corners (R, 4, 3) and planes, for culling them all in one go.
        self._corners = np.array([s.corners for s in self._surfaces])
        self._normals = np.array([s.normal for s in self._surfaces])
        self._offsets = np.array([s.offset for s in self._surfaces])
        w, h = self.size
        k = self.K
        # The view's side planes through the optical centre, as x < a z (left), x > b z (right),
        # y < c z (top), y > d z (bottom) in the camera frame: outside when all corners are.
        self._frustum = ((-0.5 - k[0, 2]) / k[0, 0], (w - 0.5 - k[0, 2]) / k[0, 0],
                         (-0.5 - k[1, 2]) / k[1, 1], (h - 0.5 - k[1, 2]) / k[1, 1])
        self._blank = {False: np.full((h, w, 3), self.background, np.uint8),
                       True: np.full((h, w), self.background, np.uint8)}
        self._image_rect = _image_rect(self.size)
        self._kinv_t = np.linalg.inv(self.K).T
        self._u = np.ascontiguousarray(np.broadcast_to(np.arange(w, dtype=np.float32), (h, w)))
        self._v = np.ascontiguousarray(np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w)))
        self._zbuf = np.zeros((h, w), np.float32)

    def camera_pose(self, pose) -> tuple[np.ndarray, np.ndarray]:
        """The mounted camera at vehicle pose (x, y, psi): (R_world_optical (3, 3), centre (3,))."""
        return _mounted_camera_pose(self.mount, self._r_base_optical, self._t_base, pose)

    def blank(self, mono: bool = False) -> np.ndarray:
        """An image of background only: BGR (height, width, 3), or (height, width) if mono."""
        return self._blank[bool(mono)].copy()

    def render(self, pose, mono: bool = False) -> np.ndarray:
        """The image of the mounted camera at vehicle pose (x, y, psi): uint8 BGR, or grey if mono."""
        return self._render(*self.camera_pose(pose), mono)

    def render_camera(self, rotation, centre, mono: bool = False) -> np.ndarray:
        """The image of a camera at any pose: R_world_optical (3, 3) and its centre (3,)."""
        return self._render(*_checked_camera(rotation, centre), mono)

    def labels(self, pose) -> np.ndarray:
        """Which rectangle each pixel shows, int16 (height, width): its index in `rects`.

        -1 where the pixel shows the background (nothing, or the back of a rectangle).
        """
        rot, c = self.camera_pose(pose)
        labels = np.full((self.size[1], self.size[0]), -1, np.int16)
        self._zbuffer(self._views(rot, c), rot, c, labels=labels)
        return labels

    def coverage(self, pose) -> dict[str, float]:
        """Fraction of the image showing each rectangle's texture at pose, by name (0..1)."""
        counts = np.bincount(self.labels(pose).ravel() + 1, minlength=len(self.rects) + 1)
        total = float(self.size[0] * self.size[1])
        return {name: float(counts[i + 1] / total) for i, name in enumerate(self.names)}

    def _views(self, rot: np.ndarray, c: np.ndarray) -> list[tuple[int, np.ndarray, bool]]:
        """(index, image polygon, textured face toward the camera) of each rectangle in view."""
        cam = (self._corners - c) @ rot  # (R, 4, 3): the corners in the camera frame
        x, y, z = cam[..., 0], cam[..., 1], cam[..., 2]
        left, right, top, bottom = self._frustum
        outside = (np.all(z <= _NEAR, axis=1) | np.all(x < left * z, axis=1) | np.all(x > right * z, axis=1)
                   | np.all(y < top * z, axis=1) | np.all(y > bottom * z, axis=1))
        sides = self._normals @ c - self._offsets
        out = []
        for i in np.flatnonzero(~outside & (np.abs(sides) > 1e-9)):  # in view, not edge-on
            poly = _image_polygon(self._surfaces[i].corners, rot, c, self.K, self._image_rect)
            if len(poly) >= 3:
                out.append((int(i), poly, bool(sides[i] > 0)))
        return out

    def _render(self, rot: np.ndarray, c: np.ndarray, mono: bool) -> np.ndarray:
        views = self._views(rot, c)
        if len(views) == 1 and views[0][2]:
            # One textured face and nothing else: PlaneRenderer's single warp, no z-buffer.
            s = self._surfaces[views[0][0]]
            depth = (s.corners - c) @ rot[:, 2]
            bg = (self.background,) * (1 if mono else 3)
            return _warp_texture(s.textures[mono], s.work[mono], s.homography(self.K, rot, c), depth,
                                 self.size, bg)
        out = self.blank(mono)
        if any(front for _, _, front in views):
            self._zbuffer(views, rot, c, out=out, mono=mono)
        return out

    def _zbuffer(self, views, rot: np.ndarray, c: np.ndarray, out: np.ndarray | None = None,
                 mono: bool = False, labels: np.ndarray | None = None) -> None:
        """Draw the views nearest-wins into `out` (an image) and/or `labels` (rectangle indices)."""
        w, h = self.size
        zbuf = self._zbuf
        zbuf.fill(0.0)  # inverse depth 0: infinitely far, so anything in front wins
        bg = (self.background,) * (1 if mono else 3)
        planes = []
        for i, poly, front in views:
            s = self._surfaces[i]
            # The plane in the camera frame: n_c . X = d_c; with X = z K^-1 p, 1/z = n_c . K^-1 p / d_c.
            g = self._kinv_t @ (rot.T @ s.normal) / (s.offset - s.normal @ c)
            planes.append((float(np.max(poly @ g[:2] + g[2])), i, poly, front, g))
        # Nearest first: the farther ones then win few pixels and warp only the box around those.
        for _, i, poly, front, g in sorted(planes, key=lambda v: -v[0]):
            x0, y0 = max(0, math.floor(poly[:, 0].min())), max(0, math.floor(poly[:, 1].min()))
            x1, y1 = min(w, math.ceil(poly[:, 0].max()) + 1), min(h, math.ceil(poly[:, 1].max()) + 1)
            if x1 <= x0 or y1 <= y0:
                continue
            win = np.zeros((y1 - y0, x1 - x0), np.uint8)
            cv2.fillConvexPoly(win, np.round((poly - (x0, y0)) * 256).astype(np.int32), 255,
                               lineType=cv2.LINE_8, shift=8)
            inv = cv2.addWeighted(self._u[y0:y1, x0:x1], float(g[0]), self._v[y0:y1, x0:x1], float(g[1]),
                                  float(g[2]))
            zroi = zbuf[y0:y1, x0:x1]
            cv2.bitwise_and(cv2.compare(inv, zroi, cv2.CMP_GT), win, dst=win)
            bx, by, bw, bh = cv2.boundingRect(win)
            if bw == 0 or bh == 0:
                continue  # hidden behind nearer ones
            cv2.copyTo(inv, win, zroi)
            if labels is not None:
                labels[y0:y1, x0:x1][win > 0] = i if front else -1
            if out is None:
                continue
            x0, y0, win = x0 + bx, y0 + by, win[by:by + bh, bx:bx + bw]
            roi = out[y0:y0 + bh, x0:x0 + bw]
            if not front:
                roi[win > 0] = self.background  # the back of a rectangle: untextured
                continue
            s = self._surfaces[i]
            shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
            warped = cv2.warpPerspective(s.textures[mono], shift @ s.homography(self.K, rot, c), (bw, bh),
                                         flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                         borderValue=bg)
            cv2.copyTo(warped, win, roi)
