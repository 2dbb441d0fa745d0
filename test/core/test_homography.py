import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from dhc_ros.core.homography import (
    Plane,
    alpha_estimate,
    camera_rotation,
    euclidean_homography,
    euclidean_to_pixel,
    intrinsics_matrix,
    normalize_homography,
    pixel_to_euclidean,
    pixel_to_euclidean_sv,
    planar_motion_residual,
    plane_in_camera,
    relative_pose,
    wrap_angle,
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


# -- conventions, input checks and the sign rules on their edge cases -----------------------------

def test_wrap_angle_floats_and_arrays():
    for a, expect in ((0.0, 0.0), (3.5, 3.5 - 2 * math.pi), (-3.5, 2 * math.pi - 3.5), (math.pi, -math.pi),
                      (7.0, 7.0 - 2 * math.pi), (-10.0, -10.0 + 4 * math.pi), (1.0, 1.0)):
        assert wrap_angle(a) == pytest.approx(expect, abs=1e-12)
        assert -math.pi <= wrap_angle(a) < math.pi
    arr = np.array([0.0, 3.5, -3.5, math.pi, 7.0, -10.0, 1.0])
    out = wrap_angle(arr)
    assert isinstance(out, np.ndarray) and out.shape == arr.shape
    assert_allclose(out, [wrap_angle(float(a)) for a in arr], atol=1e-12)
    assert_allclose(wrap_angle([3.5, -3.5]), [3.5 - 2 * math.pi, 2 * math.pi - 3.5], atol=1e-12)


def test_camera_rotation_is_proper_with_the_optical_axes_of_rep103():
    for psi in (0.0, 0.7, -2.0):
        r = camera_rotation(psi)
        assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        assert_allclose(r[:, 2], [math.cos(psi), math.sin(psi), 0.0], atol=1e-12)  # z: forward
        assert_allclose(r[:, 1], [0.0, 0.0, -1.0], atol=1e-12)  # y: down
        assert_allclose(r[:, 0], [math.sin(psi), -math.cos(psi), 0.0], atol=1e-12)  # x: right


def test_relative_pose_with_a_goal_off_the_diagonal():
    goal, cur = (1.0, -0.5, 0.2), (-1.5, 2.0, -0.3)
    rot, t = relative_pose(goal, cur)
    # X_cur = R X_goal + t: the goal camera's centre (X_goal = 0) is at t in the current frame.
    r_goal, r_cur = camera_rotation(goal[2]), camera_rotation(cur[2])
    centre_goal_w = np.array([goal[0], goal[1], 0.0])
    assert_allclose(t, r_cur.T @ (centre_goal_w - np.array([cur[0], cur[1], 0.0])), atol=1e-12)
    assert_allclose(rot, r_cur.T @ r_goal, atol=1e-12)
    assert t[1] == 0.0  # planar motion: no vertical offset
    h = euclidean_homography(goal, cur, SC.plane)
    assert planar_motion_residual(h) < 1e-12


def test_poses_must_be_three_finite_numbers():
    with pytest.raises(ValueError, match=r'^a pose is \(x, y, psi\), got shape \(2,\)'):
        relative_pose((0.0, 0.0), (0.0, 0.0, 0.0))
    for bad in ((0.0, math.nan, 0.0), (0.0, None, 0.0)):
        with pytest.raises(ValueError, match='^pose must be finite'):
            relative_pose(SC.goal, bad)
        with pytest.raises(ValueError, match='^pose must be finite'):
            plane_in_camera(SC.plane, bad)


def test_planes_from_coefficients_and_the_distance_of_the_camera():
    with pytest.raises(ValueError, match='^plane coefficients must be finite'):
        Plane.from_coefficients(None, 1.0, -3.0)
    with pytest.raises(ValueError, match='^plane coefficients must be finite'):
        Plane.from_coefficients(1.0, 1.0, math.inf)
    # A ceiling 1.5 m above the camera (z = 1.5): the camera centre is at height 0.
    ceiling = Plane.from_coefficients(0.0, 0.0, -1.5, e=1.0)
    n, d = plane_in_camera(ceiling, (3.0, -1.0, 0.4))
    assert d == pytest.approx(1.5)
    assert_allclose(n, [0.0, -1.0, 0.0], atol=1e-12)  # straight up: the optical -y axis
    # Close to a wall is fine (0.5 m); on it is refused.
    wall = Plane.from_coefficients(1.0, 0.0, -2.0)  # x = 2
    assert plane_in_camera(wall, (1.5, 7.0, 0.0))[1] == pytest.approx(0.5)
    assert plane_in_camera(wall, (2.0 - 1e-6, 7.0, 0.0))[1] == pytest.approx(1e-6)
    with pytest.raises(ValueError, match='^the camera centre lies on the plane$'):
        plane_in_camera(wall, (2.0, 7.0, 0.0))
    # The distance is measured from the camera's own (x, y), not from (y, x).
    assert plane_in_camera(wall, (0.5, -3.0, 0.0))[1] == pytest.approx(1.5)


def test_intrinsics_matrix_layout_and_refusals():
    assert_allclose(intrinsics_matrix(525.0, 520.0, 319.5, 239.5),
                    [[525.0, 0.0, 319.5], [0.0, 520.0, 239.5], [0.0, 0.0, 1.0]], rtol=0, atol=0)
    assert np.array_equal(intrinsics_matrix(1.0, 1.0, 0.0, 0.0), np.eye(3))  # normalized coordinates
    assert np.array_equal(intrinsics_matrix(0.5, 0.25, 0.0, 0.0), np.diag([0.5, 0.25, 1.0]))
    for bad in ((0.0, 1.0), (1.0, 0.0), (-1.0, 1.0), (1.0, -2.0), (None, 1.0), (math.nan, 1.0)):
        with pytest.raises(ValueError, match='^intrinsics need finite fx, fy > 0'):
            intrinsics_matrix(bad[0], bad[1], 0.0, 0.0)


@pytest.mark.parametrize('call, name', [
    (lambda m: normalize_homography(m), 'homography'),
    (lambda m: pixel_to_euclidean(m, np.eye(3)), 'pixel homography'),
    (lambda m: pixel_to_euclidean(np.eye(3), m), 'intrinsics'),
    (lambda m: euclidean_to_pixel(m, np.eye(3)), 'homography'),
    (lambda m: euclidean_to_pixel(np.eye(3), m), 'intrinsics'),
    (lambda m: planar_motion_residual(m), 'homography'),
    (lambda m: alpha_estimate(m, (0.0, 0.0, 1.0)), 'homography'),
])
def test_matrix_inputs_are_checked_by_name(call, name):
    with pytest.raises(ValueError, match=rf'^{name} must have shape \(3, 3\), got \(2, 2\)$'):
        call(np.eye(2))
    for bad in (np.full((3, 3), math.nan), [[1, 0, 0], [0, 1, 0], [0, 0, None]]):
        with pytest.raises(ValueError, match=f'^{name} must be finite$'):
            call(bad)


def test_planar_motion_residual_reads_the_middle_row():
    row, col = np.eye(3), np.eye(3)
    row[1] = [0.3, 1.0, -0.4]
    col[0, 1], col[2, 1] = 0.3, -0.4
    assert planar_motion_residual(row) == pytest.approx(0.5)
    assert planar_motion_residual(col) == 0.0
    last = np.eye(3)
    last[2] = [0.3, 0.0, 2.0]
    assert planar_motion_residual(last) == 0.0


def test_normalization_at_any_scale_and_rank_deficiency_relative_to_the_largest_value():
    h = euclidean_homography(SC.goal, (1.0, 1.5, 0.3), SC.plane)
    for scale in (1e-14, 1e14, -1e-9):
        assert_allclose(normalize_homography(scale * h), h, atol=1e-10)
    # Rank deficient: sigma_2 vanishes next to sigma_1, at whatever overall scale.
    for scale in (1e6, 1.0, 1e-6):
        flat = scale * np.diag([1.0, 1e-15, 0.0])
        with pytest.raises(ValueError, match='^homography is rank deficient'):
            normalize_homography(flat)
    # A singular H with sigma_2 > 0 still normalizes (the tracker's condition gate judges it).
    singular = np.diag([2.0, 2.0, 0.0])
    assert_allclose(normalize_homography(singular), np.diag([1.0, 1.0, 0.0]))
    g, sv = pixel_to_euclidean_sv(5.0 * singular, np.eye(3))
    assert_allclose(g, np.diag([1.0, 1.0, 0.0]))
    assert_allclose(sv, [1.0, 1.0, 0.0])


def test_pixel_to_euclidean_sv_returns_the_normalized_singular_values():
    k = CAMERAS['tum_freiburg2'].K
    h = euclidean_homography(SC.goal, (-1.0, 0.0, 0.4), SC.plane)
    out, sv = pixel_to_euclidean_sv(7.0 * euclidean_to_pixel(h, k), k)
    assert_allclose(out, h, atol=1e-10)
    assert sv[1] == pytest.approx(1.0)
    assert_allclose(sv, np.linalg.svd(h, compute_uv=False), atol=1e-10)


def test_sign_rule_without_points_is_the_optical_axis_ray():
    h = euclidean_homography(SC.goal, (1.0, 1.5, 0.3), SC.plane)
    k = CAMERAS['tum_freiburg2'].K
    g = euclidean_to_pixel(h, k)
    for scale in (2.0, -2.0):
        assert_allclose(normalize_homography(scale * h), h, atol=1e-10)
        assert_allclose(pixel_to_euclidean(scale * g, k), h, atol=1e-10)
    # h33 = 0 exactly (the optical-axis point at infinity in the current view): the sign is kept.
    edge = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # 90 deg yaw, no translation
    assert edge[2, 2] == 0.0
    assert np.array_equal(normalize_homography(edge), edge)
    assert np.array_equal(normalize_homography(-edge), -edge)
    assert np.array_equal(pixel_to_euclidean(edge, np.eye(3)), edge)
    assert np.array_equal(pixel_to_euclidean(-edge, np.eye(3)), -edge)
    # Only one point set given: the rule without points.
    pts = np.array([[0.1, 0.2], [0.3, -0.1], [-0.2, 0.0], [0.0, 0.3]])
    assert_allclose(normalize_homography(-2.0 * h, m_goal=pts), h, atol=1e-10)
    assert_allclose(normalize_homography(-2.0 * h, m_cur=pts), h, atol=1e-10)
    assert_allclose(pixel_to_euclidean(-2.0 * g, k, pts_goal=pts), h, atol=1e-10)
    assert_allclose(pixel_to_euclidean(-2.0 * g, k, pts_cur=pts), h, atol=1e-10)


def _scored(scores):
    """Normalized point pairs whose depth scores m_cur^T I m_goal are the given values."""
    goal = np.array([[0.0, 0.0, 1.0]] * len(scores))
    cur = np.array([[0.0, 0.0, s] for s in scores])
    return goal, cur


def _scored_pixels(scores):
    """Pixel pairs whose scores p_cur^T G p_goal are the given values for G = diag(1, 1, -1), K = I."""
    goal = np.array([[1.0, 0.0]] * len(scores))
    cur = np.array([[s + 1.0, 0.0] for s in scores])
    return goal, cur


FLIP = np.diag([1.0, 1.0, -1.0])  # h33 < 0: the rule without points would negate it


@pytest.mark.parametrize('scores, positive', [
    ([1.0, -1.0], True),  # a tie keeps the sign: at least as many in front as behind
    ([0.5, 0.5, -2.0, -2.0], True),
    ([0.2, 0.2, 0.2, -3.0], True),  # the majority decides, not the size of the scores
    ([3.0, -0.2, -0.2], False),
    ([1.0, -1.0, -1.0, 0.0], False),  # a zero score does not vote
    ([1.0, 1.0, 0.0, -1.0, -1.0], True),
    ([0.0, 0.0], True),
])
def test_the_positive_depth_vote(scores, positive):
    goal, cur = _scored(scores)
    assert_allclose(normalize_homography(3.0 * np.eye(3), goal, cur), np.eye(3) if positive else -np.eye(3))
    pg, pc = _scored_pixels(scores)
    assert_allclose(pixel_to_euclidean(FLIP, np.eye(3), pg, pc), FLIP if positive else -FLIP)
    # The other sign of the same G: the votes turn over, and so does the choice, except on a tie.
    tie = sum(s > 0 for s in scores) == sum(s < 0 for s in scores)
    expect = -FLIP if tie else (FLIP if positive else -FLIP)
    assert_allclose(pixel_to_euclidean_sv(-2.0 * FLIP, np.eye(3), pg, pc)[0], expect)


def test_a_tied_depth_vote_keeps_the_sign():
    goal, cur = _scored([2.0, -1.0, 0.5, -0.5])
    assert_allclose(normalize_homography(2.0 * np.eye(3), goal, cur), np.eye(3))
    assert_allclose(normalize_homography(-2.0 * np.eye(3), goal, cur), -np.eye(3))
    pg, pc = _scored_pixels([2.0, -1.0, 0.5, -0.5])
    assert_allclose(pixel_to_euclidean(FLIP, np.eye(3), pg, pc), FLIP)
    assert_allclose(pixel_to_euclidean(-FLIP, np.eye(3), pg, pc), -FLIP)


def test_the_pixel_sign_test_agrees_with_the_normalized_one():
    """The pixel shortcut p_cur^T K^-T K^-1 G p_goal is m_cur^T H m_goal, point by point."""
    k = CAMERAS['tum_freiburg2'].K
    k_inv = np.linalg.inv(k)
    rng = np.random.default_rng(5)
    signs = set()
    for _ in range(60):
        h = euclidean_homography(SC.goal, (rng.uniform(-3, 1), rng.uniform(-3, 1), rng.uniform(-2, 2)),
                                 SC.plane)
        g = euclidean_to_pixel(h, k) * rng.choice([-3.0, 0.5])
        pg = rng.uniform([0, 0], [640, 480], (7, 2))
        pc = rng.uniform([-2000, -2000], [2000, 2000], (7, 2))  # unrelated: the votes split
        ng = np.hstack([pg, np.ones((7, 1))]) @ k_inv.T
        nc = np.hstack([pc, np.ones((7, 1))]) @ k_inv.T
        out = pixel_to_euclidean(g, k, pg, pc)
        assert_allclose(out, normalize_homography(k_inv @ g @ k, ng, nc), atol=1e-9)
        signs.add(bool(np.sign(out[2, 2]) == np.sign(h[2, 2])))
    assert signs == {True, False}


def test_point_sets_must_match_in_shape():
    h = np.eye(3)
    with pytest.raises(ValueError, match=r'^points must have shape \(N, 2\) or \(N, 3\)'):
        normalize_homography(h, np.ones(3), np.ones(3))
    with pytest.raises(ValueError, match=r'^points must have shape'):
        normalize_homography(h, np.ones((4, 4)), np.ones((4, 4)))
    with pytest.raises(ValueError, match='^point sets differ in shape'):
        normalize_homography(h, np.ones((4, 2)), np.ones((3, 2)))
    for pg, pc in ((np.ones((4, 2)), np.ones((3, 2))), (np.ones((4, 3)), np.ones((4, 3))),
                   (np.ones(4), np.ones(4))):
        with pytest.raises(ValueError, match=r'^pixel points must both have shape \(N, 2\)'):
            pixel_to_euclidean(h, np.eye(3), pg, pc)
