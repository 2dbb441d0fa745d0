"""The homography message: std_msgs/Float64MultiArray, the only code that knows its layout.

Topic `homography`: the 3x3 Euclidean H, goal -> current, row-major in `data` (9 values),
with layout.dim = [rows (size 3, stride 9), cols (size 3, stride 3)] and data_offset 0.

Like every module of msgs/, reading needs only the message's fields (rclpy's messages,
rosbags' and the raw CDR views of msgs/cdr.py all have them): nothing here imports a ROS
package at load time, so the ROS-free drivers (`dhc bag process`) decode as the nodes do.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from std_msgs.msg import Float64MultiArray

__all__ = ['HOMOGRAPHY_LAYOUT', 'homography_to_msg', 'msg_to_homography']


# layout.dim of the homography message: (label, size, stride) of rows and columns.
HOMOGRAPHY_LAYOUT = (('rows', 3, 9), ('cols', 3, 3))


def homography_to_msg(h) -> Float64MultiArray:
    """Float64MultiArray (rows x cols = 3 x 3, row-major) for H of shape (3, 3)."""
    a = np.asarray(h, dtype=float)
    if a.shape != (3, 3):
        raise ValueError(f'homography must have shape (3, 3), got {a.shape}')
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride)
                      for label, size, stride in HOMOGRAPHY_LAYOUT]
    msg.layout.data_offset = 0
    msg.data = a.reshape(-1).tolist()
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
