"""The homography message: std_msgs/Float64MultiArray, the only code that knows its layout.

Topic `homography`: the 3x3 Euclidean H, goal -> current, row-major in `data` (9 values),
with layout.dim = [rows (size 3, stride 9), cols (size 3, stride 3)] and data_offset 0.

Repeating a route, the tracker tags each H with the route key it was computed against and that
key's plane, so that the controller never pairs one key's H with another key's plane
(docs/route.md): data_offset 6 and data[0:6] = [key index, 1 if it is the route's last key else
0, n1, n2, n3, d], the nine entries of H after them. A reader that knows no routes still reads
H correctly (the MultiArray layout says where the matrix starts); `msg_to_route_tag` reads the
tag (None for an untagged H, data_offset 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from std_msgs.msg import Float64MultiArray

__all__ = ['HOMOGRAPHY_LAYOUT', 'ROUTE_TAG_SIZE', 'RouteTag', 'homography_to_msg', 'msg_to_homography',
           'msg_to_route_tag']


# layout.dim of the homography message: (label, size, stride) of rows and columns.
HOMOGRAPHY_LAYOUT = (('rows', 3, 9), ('cols', 3, 3))
# Values before H in a route-tagged message: key, final, n (3), d.
ROUTE_TAG_SIZE = 6


@dataclass(frozen=True)
class RouteTag:
    """The route key an H was computed against, and what the controller needs of it.

    Attributes:
        key: the key's index in the route (route.yaml order).
        final: the key is the last of the repeat (its goal test ends the route).
        n: the key's plane normal (its level camera's optical frame, toward the plane, n3 > 0).
        d: the key camera's distance to that plane (m).
    """

    key: int
    final: bool
    n: tuple[float, float, float]
    d: float

    def __post_init__(self):
        problem = self.problem()
        if problem:
            raise ValueError(problem)

    def problem(self) -> str | None:
        """Why the tag is unusable (naming the field), or None."""
        if not (isinstance(self.key, (int, np.integer)) and not isinstance(self.key, bool)
                and 0 <= self.key < 2 ** 31):
            return f'route key must be an integer >= 0, got {self.key!r}'
        n = np.asarray(self.n, dtype=float)
        if n.shape != (3,) or not np.isfinite(n).all() or abs(float(np.linalg.norm(n)) - 1.0) > 1e-6:
            return f'route key {self.key}: n must be a finite unit 3-vector, got {self.n!r}'
        if not n[2] > 0:
            return f'route key {self.key}: n must point toward the plane (n3 > 0), got n3 = {n[2]:g}'
        if not (np.isfinite(self.d) and self.d > 0):
            return f'route key {self.key}: d must be finite and > 0 m, got {self.d!r}'
        return None


def homography_to_msg(h, tag: RouteTag | None = None) -> Float64MultiArray:
    """Float64MultiArray (rows x cols = 3 x 3, row-major) for H of shape (3, 3).

    tag: the route key H was computed against (data[0:6] before H, data_offset 6), or None.
    """
    a = np.asarray(h, dtype=float)
    if a.shape != (3, 3):
        raise ValueError(f'homography must have shape (3, 3), got {a.shape}')
    if tag is not None and not isinstance(tag, RouteTag):
        raise ValueError(f'tag must be a RouteTag, got {type(tag).__name__}')
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride)
                      for label, size, stride in HOMOGRAPHY_LAYOUT]
    values = a.reshape(-1).tolist()
    if tag is None:
        msg.layout.data_offset = 0
        msg.data = values
    else:
        msg.layout.data_offset = ROUTE_TAG_SIZE
        head = [float(tag.key), 1.0 if tag.final else 0.0, *(float(v) for v in tag.n), float(tag.d)]
        msg.data = head + values
    return msg


def msg_to_homography(msg: Float64MultiArray) -> np.ndarray:
    """H of shape (3, 3) from a Float64MultiArray; ValueError naming what is wrong.

    An empty layout is accepted for 9 values (row-major); a layout that is present must say
    3 x 3. Values are not checked for finiteness here (control.check_homography does that).
    """
    data = np.asarray(msg.data, dtype=float)
    off = int(msg.layout.data_offset)
    dims = list(msg.layout.dim)
    if dims:
        sizes = [int(d.size) for d in dims]
        if sizes != [3, 3]:
            raise ValueError(f'homography layout must be 3 x 3, got dims {sizes}')
    if data.size - off != 9:
        raise ValueError(f'homography needs 9 values after data_offset {off}, got {data.size - off}')
    return data[off:].reshape(3, 3).copy()


def msg_to_route_tag(msg: Float64MultiArray) -> RouteTag | None:
    """The route tag of a homography message, or None if it is untagged (data_offset 0).

    ValueError naming the problem for any other data_offset or a tag that is not a usable key
    (a non-integer index, a final flag other than 0 or 1, a normal that is not unit with n3 > 0,
    d not > 0).
    """
    off = int(msg.layout.data_offset)
    if off == 0:
        return None
    if off != ROUTE_TAG_SIZE:
        raise ValueError(f'homography data_offset must be 0 (untagged) or {ROUTE_TAG_SIZE} (route tag), '
                         f'got {off}')
    if len(msg.data) < ROUTE_TAG_SIZE:
        raise ValueError(f'route tag needs {ROUTE_TAG_SIZE} values before H, got {len(msg.data)}')
    key, final, n1, n2, n3, d = (float(v) for v in msg.data[:ROUTE_TAG_SIZE])
    if not (np.isfinite(key) and key >= 0 and key == int(key) and key < 2 ** 31):
        raise ValueError(f'route key (data[0]) must be an integer >= 0, got {key!r}')
    if final not in (0.0, 1.0):
        raise ValueError(f'route final flag (data[1]) must be 0 or 1, got {final!r}')
    return RouteTag(int(key), final == 1.0, (n1, n2, n3), d)
