import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from dhc_ros.core.homography import (
    Plane,
    alpha_estimate,
    euclidean_homography,
    euclidean_to_pixel,
    intrinsics_matrix,
    normalize_homography,
    pixel_to_euclidean,
    planar_motion_residual,
    plane_in_camera,
    relative_pose,
)
from dhc_ros.core.scenario import CAMERAS, paper_scenario

SC = paper_scenario()


def test_paper_normal_and_distance():
    # Section IV: n = [-sqrt(0.5), 0, sqrt(0.5)], d = sqrt(18) at the goal [2, 2, 0].
    n, d = plane_in_camera(SC.plane, SC.goal)
    assert_allclose(n, [-math.sqrt(0.5), 0.0, math.sqrt(0.5)], atol=1e-12)
    assert d == pytest.approx(math.sqrt(18.0))


def test_rotation_is_eq7_and_t_is_goal_origin_in_current_frame():
    a = 0.4
    rot, t = relative_pose((0.0, 0.0, 0.0), (1.0, 2.0, a))
    expected = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    assert_allclose(rot, expected, atol=1e-12)
    # Goal origin seen from the current camera: transform the world point by hand.
    c, s = math.cos(a), math.sin(a)
    p_body = np.array([c * -1.0 + s * -2.0, -s * -1.0 + c * -2.0])  # world offset in body axes
    assert_allclose(t, [-p_body[1], 0.0, p_body[0]], atol=1e-12)  # camera x = -body y, z = body x


def test_h_maps_goal_points_to_current_points():
    goal, cur = np.array(SC.goal), np.array([-1.0, 0.5, 0.3])
    rot, t = relative_pose(goal, cur)
    n, d = plane_in_camera(SC.plane, goal)
    h = euclidean_homography(goal, cur, SC.plane)
    # Points on the wall, in the goal camera frame.
    rng = np.random.default_rng(0)
    for _ in range(10):
        u, v = rng.uniform(-1, 1, 2)
        ray = np.array([u, v, 1.0])
        x_goal = ray * d / (n @ ray)  # on the plane n^T X = d (Eq. 2)
        x_cur = rot @ x_goal + t  # Eq. (1)
        m_cur = h @ (x_goal / x_goal[2])
        assert_allclose(m_cur / m_cur[2], x_cur / x_cur[2], atol=1e-10)  # Eq. (4)


def test_h_is_identity_at_goal_and_middle_singular_value_one():
    assert_allclose(euclidean_homography(SC.goal, SC.goal, SC.plane), np.eye(3), atol=1e-12)
    h = euclidean_homography(SC.goal, SC.start, SC.plane)
    assert np.linalg.svd(h, compute_uv=False)[1] == pytest.approx(1.0)
    assert planar_motion_residual(h) < 1e-12


@settings(max_examples=50, deadline=None)
@given(scale=st.floats(-1e3, 1e3).filter(lambda s: abs(s) > 1e-3),
       x=st.floats(-3, 3), y=st.floats(-3, 3), psi=st.floats(-0.6, 0.6))
def test_pixel_round_trip_recovers_h_for_any_scale_and_sign(scale, x, y, psi):
    k = CAMERAS['tum_freiburg2'].K
    h = euclidean_homography(SC.goal, (SC.goal[0] + x, SC.goal[1] + y, psi), SC.plane)
    g = euclidean_to_pixel(h, k) * scale
    # Goal pixels and their images: the sign test uses them.
    pts_goal = np.array([[100.0, 100.0], [500.0, 120.0], [320.0, 400.0], [50.0, 300.0]])
    ph = np.hstack([pts_goal, np.ones((4, 1))]) @ g.T
    pts_cur = ph[:, :2] / ph[:, 2:]
    assert_allclose(pixel_to_euclidean(g, k, pts_goal, pts_cur), h, atol=1e-8)


def test_normalize_rejects_bad_input():
    with pytest.raises(ValueError, match='shape'):
        normalize_homography(np.eye(2))
    with pytest.raises(ValueError, match='finite'):
        normalize_homography(np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match='rank'):
        normalize_homography(np.zeros((3, 3)))
    with pytest.raises(ValueError, match='fx'):
        intrinsics_matrix(0.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match='plane'):
        Plane.from_coefficients(0.0, 0.0, 1.0)


@settings(max_examples=100, deadline=None)
@given(x=st.floats(-6, 1.5), y=st.floats(-6, 1.5), psi=st.floats(-0.7, 1.5))
def test_alpha_estimate_reads_yaw_from_h(x, y, psi):
    h = euclidean_homography(SC.goal, (x, y, psi), SC.plane)
    n, _ = plane_in_camera(SC.plane, SC.goal)
    assert alpha_estimate(h, n) == pytest.approx(psi - SC.goal[2], abs=1e-9)
    # The scale of n does not matter, only its direction.
    assert alpha_estimate(h, 3.0 * n) == pytest.approx(psi - SC.goal[2], abs=1e-9)


@pytest.mark.parametrize('scale', [1.0, 3.7, 1e-3, 250.0, -1.0, -0.02, -42.0])
def test_normalize_recovers_h_from_any_scale_and_sign(scale):
    for cur in (SC.start, (1.0, 1.5, 0.3), (2.5, 0.5, -0.6)):
        h = euclidean_homography(SC.goal, cur, SC.plane)
        assert h[2, 2] > 0  # the goal's optical-axis point is in front: no points needed
        assert_allclose(normalize_homography(scale * h), h, atol=1e-10)


def wall_correspondences(goal, cur, plane):
    """Normalized images (N, 3) in both cameras of wall points that both cameras see."""
    rot, t = relative_pose(goal, cur)
    n, d = plane_in_camera(plane, goal)
    pts = []
    for u in np.linspace(-0.8, 0.8, 5):
        for v in (-0.3, 0.3):
            ray = np.array([u, v, 1.0])
            x_goal = ray * d / (n @ ray)
            x_cur = rot @ x_goal + t
            if x_goal[2] > 0 and x_cur[2] > 0:
                pts.append((x_goal / x_goal[2], x_cur / x_cur[2]))
    assert len(pts) >= 4
    return np.array([p[0] for p in pts]), np.array([p[1] for p in pts])


@pytest.mark.parametrize('scale', [2.0, -0.5, -30.0])
def test_normalize_takes_the_sign_from_positive_depth_of_points(scale):
    # The current camera at (7.5, 1) looks along -x: the wall point on the goal's optical axis,
    # (8, 2), is behind it, so h33 < 0 and only the matched points tell the sign.
    goal, cur = SC.goal, (7.5, 1.0, math.pi)
    h = euclidean_homography(goal, cur, SC.plane)
    assert h[2, 2] < 0
    m_goal, m_cur = wall_correspondences(goal, cur, SC.plane)
    assert_allclose(normalize_homography(scale * h, m_goal, m_cur), h, atol=1e-10)
    assert_allclose(normalize_homography(scale * h, m_goal[:, :2], m_cur[:, :2]), h, atol=1e-10)
