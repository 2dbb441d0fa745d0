"""Tests of dhc_ros.core.debug_draw: the tracker's debug image."""

import cv2
import numpy as np

from dhc_ros.core.debug_draw import draw_debug
from dhc_ros.core.feature_tracker import Tracker
from dhc_ros.core.render import PlaneRenderer, load_texture
from dhc_ros.core.scenario import Scenario

cv2.setNumThreads(1)


def test_debug_drawing():
    r = PlaneRenderer(Scenario(), load_texture('motorcycle_left'))
    gray = lambda pose: cv2.cvtColor(r.render(np.asarray(pose, float)), cv2.COLOR_BGR2GRAY)  # noqa: E731
    frame = gray([1.0, 1.2, 0.1])
    tracker = Tracker(gray(r.scenario.goal), r.scenario.camera.K)
    res = tracker.process(frame)
    img = draw_debug(tracker.goal_image, frame, res)
    assert img.shape == (480, 1280, 3) and img.dtype == np.uint8
    # Green lines for an accepted fit.
    assert np.count_nonzero((img[..., 1] > 150) & (img[..., 2] < 60) & (img[..., 0] < 60)) > 200
    lost = Tracker(gray(r.scenario.goal), r.scenario.camera.K).process(np.zeros_like(frame))
    assert draw_debug(None, frame, lost).shape == (480, 1280, 3)
