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
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from dhc_ros.core.camera_mount import CameraMount, rot_z
from dhc_ros.core.homography import camera_rotation
from dhc_ros.core.scenario import CameraModel, Scenario

__all__ = ['DEFAULT_TEXTURE', 'PHOTOS', 'RESOLUTIONS', 'PlaneRenderer', 'load_texture', 'resized_camera']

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
    out = []
    side = poly @ normal - offset
    for i in range(len(poly)):
        j = (i + 1) % len(poly)
        p, q, sp, sq = poly[i], poly[j], side[i], side[j]
        if sp >= 0:
            out.append(p)
        if (sp >= 0) != (sq >= 0):
            out.append(p + (q - p) * (sp / (sp - sq)))
    return np.array(out).reshape(-1, poly.shape[1])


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
        w, h = self.size
        self._image_rect = [(np.array([1.0, 0.0]), -0.5), (np.array([-1.0, 0.0]), -(w - 0.5)),
                            (np.array([0.0, 1.0]), -0.5), (np.array([0.0, -1.0]), -(h - 0.5))]

    def camera_pose(self, pose) -> tuple[np.ndarray, np.ndarray]:
        """The mounted camera at vehicle pose (x, y, psi): (R_world_optical, optical centre).

        R_world_optical (3, 3) has the optical axes (x right, y down, z forward) as columns in
        world coordinates; the centre is a world point (3,).
        """
        p = np.asarray(pose, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f'a pose is a finite (x, y, psi), got {pose!r}')
        if self.mount.is_identity:
            # The identity mount keeps the original arithmetic: the same images bit for bit.
            return camera_rotation(p[2]), np.array([p[0], p[1], 0.0])
        rz = rot_z(p[2])
        return rz @ self._r_base_optical, np.array([p[0], p[1], 0.0]) + rz @ self._t_base

    @staticmethod
    def _checked(rotation, centre) -> tuple[np.ndarray, np.ndarray]:
        rot = np.asarray(rotation, dtype=float)
        c = np.asarray(centre, dtype=float)
        if rot.shape != (3, 3) or not np.all(np.isfinite(rot)) or not np.allclose(
                rot.T @ rot, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
            raise ValueError(f'a camera rotation is a finite proper rotation (3, 3), got {rotation!r}')
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(f'a camera centre is a finite (x, y, z), got {centre!r}')
        return rot, c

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
        cam = (self.corners_w - c) @ rot  # rows: corners in the camera frame
        cam = _clip_polygon(cam, np.array([0.0, 0.0, 1.0]), _NEAR)
        if len(cam) < 3:
            return np.zeros((0, 2))
        pix = cam @ self.K.T
        poly = pix[:, :2] / pix[:, 2:3]
        for normal, offset in self._image_rect:
            poly = _clip_polygon(poly, normal, offset)
            if len(poly) < 3:
                return np.zeros((0, 2))
        return poly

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
        tex = self._textures[mono]
        bg = (self.background,) * (1 if mono else 3)
        if not np.all(depth > _NEAR):
            # The warp maps every pixel to where its line (not ray) meets the plane, so texture
            # behind the camera would show up mirrored. Depth is affine in texture pixels
            # (row 3 of T), so blank the texture's behind part, a convex polygon, instead.
            th, tw = tex.shape[:2]
            rect = np.array([[-1.0, -1.0], [tw, -1.0], [tw, th], [-1.0, th]])
            behind = _clip_polygon(rect, -t[2, :2], t[2, 2] - _NEAR)
            work = self._work[mono]
            np.copyto(work, tex)
            tex = work
            if len(behind) >= 3:
                # 8 fractional bits keep the polygon's edges where the clip put them.
                cv2.fillConvexPoly(tex, np.round(behind * 256).astype(np.int32), bg,
                                   lineType=cv2.LINE_8, shift=8)
        return cv2.warpPerspective(tex, t, self.size, flags=cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_CONSTANT, borderValue=bg)
