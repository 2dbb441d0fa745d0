"""The normal estimator: the derivation (docs/normal-estimation.md N1-N5) checked numerically,
accuracy against ground truth over random walls and pixel noise, refusal while ill-conditioned,
freezing near the goal."""

import math

import cv2
import numpy as np
import pytest

from dhc_ros.core.homography import Plane, euclidean_homography, plane_in_camera, relative_pose
from dhc_ros.core.normal_estimate import (
    EstimatorConfig,
    NormalEstimator,
    camera_position,
    false_normal,
    frame_line,
)
from dhc_ros.core.robust_fit import FitConfig, fit_homography
from dhc_ros.core.scenario import CAMERAS, Scenario, paper_scenario
from dhc_ros.experiments.feature_loop import FeatureCamera

FIT = FitConfig(method='usac_fast', reproj_threshold=5.0, refine=False)
# Accuracy bound asserted over the random walls below (docs/normal-estimation.md, "Accuracy"):
# once the estimator declares itself trustworthy its n is within this of the truth.
BOUND_DEG = 2.0


def _angle_deg(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return math.degrees(math.acos(min(1.0, abs(float(a @ b)) / np.linalg.norm(a) / np.linalg.norm(b))))


def _random_wall(rng):
    """A wall seen by the goal camera at (0, 0, 0): gamma in ]20, 160[ deg, d in [2, 6] m."""
    gamma = math.radians(rng.uniform(20.0, 160.0))
    d = rng.uniform(2.0, 6.0)
    # Goal camera at psi = 0: camera x = -world y, camera z = world x (homography.camera_rotation).
    n_w = np.array([math.sin(gamma), -math.cos(gamma)])  # world (x, y) of n = (cos g, 0, sin g)
    return Plane((float(n_w[0]), float(n_w[1]), 0.0), d), gamma, d


def test_one_frame_line_holds_the_true_normal_and_opencv_s_second_one():
    """(N1): the true w is on each frame's line; (N3): the other root is OpenCV's second normal."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        plane, gamma, d = _random_wall(rng)
        goal = (0.0, 0.0, 0.0)
        cur = (rng.uniform(-3, -0.5), rng.uniform(-2, 2), rng.uniform(-0.4, 0.4))
        if plane.signed_distance((cur[0], cur[1], 0.0)) * plane.signed_distance((0, 0, 0)) <= 0:
            continue
        h = euclidean_homography(goal, cur, plane)
        n, dd = plane_in_camera(plane, goal)
        assert dd == pytest.approx(d)
        p, b, _ = frame_line(h)
        w = np.array([math.cos(2 * gamma), math.sin(2 * gamma)])
        assert p + b @ w == pytest.approx(0.0, abs=1e-12)
        rot, t = relative_pose(goal, cur)
        c = -(rot.T @ t)[[0, 2]]
        # (N4): the camera's position from H and n, in units of d.
        np.testing.assert_allclose(camera_position(h, n), c / d, atol=1e-10)
        _, _, _, normals = cv2.decomposeHomographyMat(h, np.eye(3))
        front = [x.ravel() for x in normals if x.ravel()[2] > 0]
        assert min(_angle_deg(x, n) for x in front) < 1e-6
        assert min(_angle_deg(x, false_normal(n, c, d)) for x in front) < 1e-6


def _drive(cam: FeatureCamera, est: NormalEstimator, path, noise: float, rng):
    """Feed the estimator the fitted H along a path; returns the estimates and poses."""
    out = []
    for pose in path:
        uv, vis = cam.project(pose)
        if np.count_nonzero(vis) < 8:
            break
        fit = fit_homography(cam.goal_uv[vis], uv[vis] + rng.uniform(-noise, noise, (int(vis.sum()), 2)),
                             cam.K, FIT)
        if fit is None:
            continue
        out.append((est.update(fit.H, len(out), odom=pose), pose))
    return out


def _curved_path(start, goal, bend, steps=100):
    s = np.linspace(0.0, 0.9, steps)
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    side = np.array([-(goal - start)[1], (goal - start)[0], 0.0])
    side /= np.linalg.norm(side[:2])
    return [start + (goal - start) * si + side * bend * math.sin(math.pi * si) for si in s]


@pytest.mark.parametrize('noise', [0.1, 1.0, 2.0])
def test_accuracy_over_random_walls_and_noise(noise):
    rng = np.random.default_rng(int(noise * 10) + 7)
    trusted, worst, d_worst, d_end = 0, 0.0, 0.0, 0.0
    for _ in range(12):
        plane, gamma, d = _random_wall(rng)
        # Foot of the goal's perpendicular on the wall: the texture is centred there.
        n_w = np.array(plane.normal_w[:2])
        foot = n_w * d
        sc = Scenario(goal=(0.0, 0.0, 0.0), start=(0.0, 0.0, 0.0), plane_coefficients=(*n_w, -d),
                      wall_center=(foot[0], foot[1], 0.0), wall_size=(30.0, 8.0),
                      camera=CAMERAS['tum_freiburg1'])
        cam = FeatureCamera(sc, (61, 17))
        # Start 3-5 m back from the goal, off the normal line by 20-60 deg, yaw toward the goal.
        back = -n_w * rng.uniform(3.0, 5.0)
        ang = math.radians(rng.uniform(20.0, 60.0)) * rng.choice([-1, 1])
        ca, sa = math.cos(ang), math.sin(ang)
        p0 = np.array([ca * back[0] - sa * back[1], sa * back[0] + ca * back[1]])
        start = (p0[0], p0[1], 0.0)
        est = NormalEstimator()
        steps = _drive(cam, est, _curved_path(start, (0.0, 0.0, 0.0), 0.0), noise, rng)
        n_true, _ = plane_in_camera(sc.plane, sc.goal)
        for e, _pose in steps:
            if e.trustworthy:
                trusted += 1
                worst = max(worst, _angle_deg(e.n, n_true))
                if e.d_trustworthy:
                    d_worst = max(d_worst, abs(e.d / d - 1.0))
        d_end = max(d_end, abs(steps[-1][0].d / d - 1.0))
    assert trusted > 300, trusted  # it does become trustworthy on these paths
    assert worst < BOUND_DEG, worst
    # d: trusted once its relative std is below max_d_rel_std; 3 of those bound its error, and
    # after the whole approach (3-5 m of odometry) it is within 1 %.
    assert d_worst < 3 * EstimatorConfig().max_d_rel_std, d_worst
    assert d_end < 0.01, d_end


def test_refuses_while_the_view_has_not_changed():
    """Many frames from one pose (noise only): two normals fit equally, never trustworthy."""
    sc = paper_scenario()
    cam = FeatureCamera(sc, (33, 25))
    est = NormalEstimator()
    rng = np.random.default_rng(0)
    pose = (-2.0, -1.0, 0.3)
    steps = _drive(cam, est, [pose] * 300, 0.5, rng)
    assert len(steps) == 300
    assert not any(e.trustworthy for e, _ in steps)
    assert 'two normals fit' in steps[-1][0].reason


def test_refuses_along_the_normal_and_for_rotation_in_place():
    """Degenerate motions (N3): moving along the normal, and turning on the spot, resolve nothing."""
    sc = paper_scenario()
    est = NormalEstimator()
    start, goal = np.array(sc.start), np.array(sc.goal)
    for s in np.linspace(0.0, 0.8, 60):  # the paper's start lies on the goal's normal line
        e = est.update(euclidean_homography(sc.goal, start + (goal - start) * s, sc.plane), 0)
    assert not e.trustworthy
    est = NormalEstimator()
    for yaw in np.linspace(-0.3, 0.6, 60):
        e = est.update(euclidean_homography(sc.goal, (-1.0, -2.0, yaw), sc.plane), 0)
    assert not e.trustworthy


def test_freezes_near_the_goal_and_keeps_a_trusted_estimate():
    sc = paper_scenario()
    est = NormalEstimator()
    n_true, _ = sc.goal_normal()
    for pose in _curved_path(sc.start, sc.goal, 1.0):
        e = est.update(euclidean_homography(sc.goal, pose, sc.plane), 0)
    assert e.trustworthy
    frames = e.frames
    for k in range(50):  # near the goal: ||H^T H - I|| tiny whatever the yaw
        pose = (2.0 + 0.01 * math.sin(k), 2.0 - 0.01, 0.2 * math.cos(k))
        h = euclidean_homography(sc.goal, pose, sc.plane)
        _, _, par = frame_line(h)
        assert par < EstimatorConfig().min_parallax
        e = est.update(h + 0.01 * np.eye(3), 0)  # garbage that would move the fit if used
        assert e.frozen and e.frames == frames and e.trustworthy
    assert _angle_deg(e.n, n_true) < 1e-6


def test_bad_odometry_is_refused_without_changing_the_state():
    est = NormalEstimator()
    h = euclidean_homography((2, 2, 0), (0, 0, 0.2), paper_scenario().plane)
    with pytest.raises(ValueError, match='odometry'):
        est.update(h, 0, odom=(0.0, math.nan, 0.0))
    assert est.estimate.frames == 0
