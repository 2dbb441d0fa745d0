"""Where the robots of a fleet start and stop: the paper's task, moved along the wall per robot.

Each robot simulates its own world with the same wall (the robots do not see each other), so
robot k (k = 0, 1, ...) gets the scenario's start and goal moved k * spacing along the wall.
Such a goal keeps its distance to the wall and its heading relative to it; the controller's n
and d are still computed per robot from its own scenario (Scenario.goal_normal), so that a
layout of any other wall or mount gets the right ones too.

A layout is refused when a robot's goal camera sees too little of the textured wall (the goal
image would have few features), or its start camera too little of what the goal camera sees
(the tracker has to find the goal image from the start).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.render import PlaneRenderer
from dhc_ros.core.scenario import Scenario, paper_scenario

__all__ = ['DEFAULT_SPACING', 'MIN_GOAL_COVERAGE', 'MIN_SHARED_VIEW', 'fleet_layout', 'shared_view']

# The paper's task has 0.80 of the goal image on the wall, and its start sees 0.92 of that
# (shared_view). Moved along the wall the goal sees more wall, until its view passes the wall's
# far end; at 1.5 m spacing the 8th robot (10.5 m along) has 0.53 and 0.51, a 9th is refused.
MIN_GOAL_COVERAGE = 0.5
MIN_SHARED_VIEW = 0.5
DEFAULT_SPACING = 1.5  # m: paths 1.5 m apart are told apart in the demo's figure
_GRID = (64, 48)  # sample pixels of the goal image for shared_view


def shared_view(renderer: PlaneRenderer, goal, start) -> float:
    """Fraction of the wall in the goal camera's image that the camera at start sees too, 0..1.

    Sampled on a grid of goal-image pixels: each on the wall is carried to the start image by
    the two wall homographies and counts when it lands in the image, in front of the camera.
    """
    poly = renderer.visible_polygon(goal)
    if len(poly) < 3 or not renderer.faces_texture(start):
        return 0.0
    w, h = renderer.size
    u, v = np.meshgrid(np.linspace(0.0, w - 1.0, _GRID[0]), np.linspace(0.0, h - 1.0, _GRID[1]))
    pix = np.column_stack([u.ravel(), v.ravel()])
    contour = poly.astype(np.float32).reshape(-1, 1, 2)
    on_wall = np.array([cv2.pointPolygonTest(contour, (float(x), float(y)), False) >= 0
                        for x, y in pix])
    if not on_wall.any():
        return 0.0
    # goal pixel -> texture pixel (positive scale: the goal's depth) -> start pixel.
    to_start = renderer.texture_homography(start) @ np.linalg.inv(renderer.texture_homography(goal))
    q = np.column_stack([pix[on_wall], np.ones(int(on_wall.sum()))]) @ to_start.T
    depth = q[:, 2]
    with np.errstate(divide='ignore', invalid='ignore'):
        x, y = q[:, 0] / depth, q[:, 1] / depth
    seen = (depth > 0) & (x >= -0.5) & (x <= w - 0.5) & (y >= -0.5) & (y <= h - 0.5)
    return float(seen.mean())


def fleet_layout(n: int, spacing: float = DEFAULT_SPACING, scenario: Scenario | None = None,
                 mount: CameraMount | None = None) -> list[Scenario]:
    """Scenarios of n robots: the scenario's start and goal moved k * spacing (m) along the wall.

    The direction along the wall is the one that turns the wall's normal (a, b) by +90 degrees:
    for the paper's wall x + y = 10 it is (-1, 1)/sqrt(2), toward the middle of the texture as
    seen from the paper's goal. Robot 0 keeps the scenario's own task.

    Raises:
        ValueError: n < 1, a spacing that is not finite and > 0 (for n > 1), or a robot whose
            goal camera sees less than MIN_GOAL_COVERAGE of its image on the wall or whose start
            camera sees less than MIN_SHARED_VIEW of that (the message names the robot).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f'a fleet has at least one robot, got n={n!r}')
    spacing = float(spacing)
    if n > 1 and not (np.isfinite(spacing) and spacing > 0.0):
        raise ValueError(f'spacing must be a finite distance > 0 (m), got {spacing}')
    base = scenario or paper_scenario()
    nx, ny, _ = base.plane.normal_w
    along = np.array([-ny, nx])
    renderer = None
    out = []
    for k in range(n):
        dx, dy = (float(v) for v in k * spacing * along)
        sc = dataclasses.replace(
            base, goal=(base.goal[0] + dx, base.goal[1] + dy, base.goal[2]),
            start=(base.start[0] + dx, base.start[1] + dy, base.start[2]))
        # The textured side is the goal's: every robot's goal must keep it (one renderer).
        renderer = renderer or PlaneRenderer(base, np.zeros((2, 2, 3), np.uint8), mount=mount)
        coverage = renderer.coverage(sc.goal)
        shared = shared_view(renderer, sc.goal, sc.start)
        if coverage < MIN_GOAL_COVERAGE or shared < MIN_SHARED_VIEW:
            raise ValueError(
                f'robot {k + 1} of {n} (goal {np.round(sc.goal, 3).tolist()}, start '
                f'{np.round(sc.start, 3).tolist()}, {k * spacing:g} m along the wall): its goal camera '
                f'sees {coverage:.0%} of its image on the wall (at least {MIN_GOAL_COVERAGE:.0%} '
                f'needed) and its start camera {shared:.0%} of that (at least {MIN_SHARED_VIEW:.0%}); '
                'fewer robots or a smaller spacing')
        out.append(sc)
    return out
