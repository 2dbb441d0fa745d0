"""Debug drawing of the tracker's result: goal and current image side by side, with the matches.

Pure OpenCV and numpy (no rclpy): the tracker node publishes it, and offline tools can draw
the same picture.
"""

from __future__ import annotations

import cv2
import numpy as np

from dhc_ros.core.robust_fit import project_points
from dhc_ros.core.tracker_gates import TrackResult, check_gray

__all__ = ['draw_debug']


def draw_debug(goal_gray, cur_gray, result: TrackResult, max_lines: int = 80) -> np.ndarray:
    """The goal image and the current image side by side with the matches drawn.

    Inlier correspondences are joined by lines (at most max_lines, spread evenly), the goal
    image's border is drawn into the current image through G, and the state, failed gate,
    inliers and RMS are printed on top.

    Args:
        goal_gray: goal image (H, W) uint8, or None (a black panel is drawn).
        cur_gray: current image (H, W) uint8.
        result: the tracker's result for cur_gray.
        max_lines: most correspondence lines drawn.

    Returns:
        BGR image of shape (H, 2 W, 3), uint8.
    """
    cur = check_gray(cur_gray, 'image')
    h, w = cur.shape
    goal = np.zeros_like(cur) if goal_gray is None else check_gray(goal_gray, 'goal image')
    if goal.shape != cur.shape:
        goal = cv2.resize(goal, (w, h), interpolation=cv2.INTER_AREA)
    canvas = cv2.cvtColor(np.hstack([goal, cur]), cv2.COLOR_GRAY2BGR)
    ok = result.state == 'tracking'
    colour = (0, 200, 0) if ok else (0, 0, 255)
    n = result.pts_goal.shape[0]
    if n:
        pick = np.linspace(0, n - 1, min(n, max_lines)).round().astype(int)
        for (xg, yg), (xc, yc) in zip(result.pts_goal[pick], result.pts_cur[pick], strict=True):
            a = (int(round(xg)), int(round(yg)))
            b = (int(round(xc)) + w, int(round(yc)))
            cv2.line(canvas, a, b, colour, 1, cv2.LINE_AA)
            cv2.circle(canvas, b, 2, colour, -1, cv2.LINE_AA)
    if result.G is not None:
        border = np.array([[0.0, 0.0], [w - 1.0, 0.0], [w - 1.0, h - 1.0], [0.0, h - 1.0]])
        depth = border @ result.G[2, :2] + result.G[2, 2]
        q = project_points(result.G, border)
        # Only a border wholly in front of the camera projects to a closed quadrilateral.
        if np.all(depth > 0) and np.all(np.isfinite(q)) and np.all(np.abs(q) < 1e5):
            poly = np.round(q + (w, 0)).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(canvas, [poly], True, colour, 2, cv2.LINE_AA)
    text = result.state if ok else f'{result.state}: {result.gate or ""}'
    if result.n_inliers:
        text += f'  {result.n_inliers} inliers  rms {result.rms:.2f} px  ({result.path})'
    cv2.putText(canvas, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(canvas, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, colour, 1, cv2.LINE_AA)
    return canvas
