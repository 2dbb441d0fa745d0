"""Processing at a reduced width: the pixel-centre convention of the scaled intrinsics, checked numerically.

docs/tracker.md derives cx' = s (cx + 1/2) - 1/2; these tests check it on what cv2.INTER_AREA
produces and on rendered views, and that the homography does not change with the width.
"""

import dataclasses
import functools

import cv2
import numpy as np
import pytest

from dhc_ros.bench.tracker_bench import camera_720p
from dhc_ros.core.feature_tracker import Tracker
from dhc_ros.core.homography import euclidean_homography, intrinsics_matrix
from dhc_ros.core.image_scale import downscale, process_size, scale_intrinsics
from dhc_ros.core.render import PlaneRenderer, load_texture
from dhc_ros.core.scenario import paper_scenario


def test_process_size_keeps_the_aspect_and_never_upscales():
    assert process_size(1280, 720, 0) == (1280, 720)
    assert process_size(1280, 720, 640) == (640, 360)
    assert process_size(1920, 1080, 640) == (640, 360)
    assert process_size(1920, 1080, 1000) == (1000, 562)
    assert process_size(640, 480, 640) == (640, 480)
    assert process_size(640, 480, 1280) == (640, 480)


def test_scale_intrinsics_formula():
    k = intrinsics_matrix(500.0, 400.0, 320.0, 240.0)
    k[0, 1] = 2.0
    got = scale_intrinsics(k, 0.5, 0.25)
    np.testing.assert_allclose(got, [[250.0, 1.0, 159.75], [0.0, 100.0, 59.625], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(scale_intrinsics(k, 1.0, 1.0), k)


@pytest.mark.parametrize('width, new', [(1280, 640), (1280, 427), (1920, 640), (1000, 333)])
def test_an_edge_lands_where_the_pixel_centre_convention_says(width, new):
    # A vertical step at continuous x0 (pixel centres at integers), anti-aliased exactly: the
    # dark area of a row is x0 + 1/2, so each row's sum places the edge; INTER_AREA keeps means.
    x0 = 0.3 * width + 0.37
    xs = np.arange(width)
    row = np.clip(xs + 0.5 - x0, 0.0, 1.0)  # bright fraction of each pixel
    img = np.tile(row, (8, 1)).astype(np.float32)
    small = cv2.resize(img, (new, 8), interpolation=cv2.INTER_AREA)
    s = new / width
    x0_small = new - 0.5 - float(small[4].sum())  # where the edge is in the small image
    assert x0_small == pytest.approx(s * (x0 + 0.5) - 0.5, abs=1e-3)
    # The naive scaling (s * x0) is off by (1 - s) / 2 px: the test tells them apart.
    assert abs(x0_small - s * x0) > 0.1


@functools.cache
def renderer(width: int = 1280):
    cam = camera_720p()
    if width != cam.width:
        s = width / cam.width
        k = scale_intrinsics(cam.K, s, s)
        cam = dataclasses.replace(cam, fx=k[0, 0], fy=k[1, 1], cx=k[0, 2], cy=k[1, 2], width=width,
                                  height=round(cam.height * s))
    return PlaneRenderer(dataclasses.replace(paper_scenario(), camera=cam), load_texture('motorcycle_left'))


def test_a_downscaled_render_is_the_render_with_the_scaled_intrinsics():
    sc = paper_scenario()
    pose = np.array(sc.goal) + [-0.5, -0.4, 0.06]
    big = cv2.cvtColor(renderer(1280).render(pose), cv2.COLOR_BGR2GRAY)
    small = downscale(big, (640, 360)).astype(np.float32)
    direct = cv2.cvtColor(renderer(640).render(pose), cv2.COLOR_BGR2GRAY).astype(np.float32)
    window = cv2.createHanningWindow((640, 360), cv2.CV_32F)
    (dx, dy), _ = cv2.phaseCorrelate(direct, small, window)
    # The scaled K renders the same picture: no shift (the naive cx' = s cx would give 0.25 px).
    assert abs(dx) < 0.06 and abs(dy) < 0.06, (dx, dy)


def test_h_at_a_reduced_width_is_the_full_resolution_h():
    sc = paper_scenario()
    r = renderer(1280)
    k = r.K
    goal = cv2.cvtColor(r.render(sc.goal), cv2.COLOR_BGR2GRAY)
    poses = [np.array(sc.goal) + d for d in ([-0.8, -0.6, 0.1], [-0.5, -0.4, 0.06], [-0.2, -0.1, 0.02])]
    frames = [cv2.cvtColor(r.render(p), cv2.COLOR_BGR2GRAY) for p in poses]
    full = Tracker(goal, k)
    size = process_size(1280, 720, 640)
    s = (size[0] / 1280, size[1] / 720)
    reduced = Tracker(downscale(goal, size), scale_intrinsics(k, *s))
    for pose, f in zip(poses, frames, strict=True):
        truth = euclidean_homography(sc.goal, pose, sc.plane)
        a, b = full.process(f), reduced.process(downscale(f, size))
        assert a.H is not None and b.H is not None, (a.reason, b.reason)
        assert np.linalg.norm(a.H - truth) < 0.01
        assert np.linalg.norm(b.H - truth) < 0.01
        assert np.linalg.norm(a.H - b.H) < 0.01
