import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dhc_ros.core.control import ControllerConfig, direct_command
from dhc_ros.core.decomposition import decompose, decomposition_command
from dhc_ros.core.homography import euclidean_homography, plane_in_camera, relative_pose
from dhc_ros.core.law_sim import run_analytic
from dhc_ros.core.scenario import paper_scenario

SC = paper_scenario()
N_TRUE, D_TRUE = plane_in_camera(SC.plane, SC.goal)


@pytest.mark.parametrize('pose', [(-4.0, -4.0, math.pi / 4), (0.0, 1.0, -0.3), (1.5, 2.5, 0.9)])
def test_decomposition_recovers_the_motion(pose):
    sol = decompose(euclidean_homography(SC.goal, pose, SC.plane), N_TRUE)
    rot, t = relative_pose(SC.goal, pose)
    assert_allclose(sol.R, rot, atol=1e-9)
    assert_allclose(sol.t_over_d, t / D_TRUE, atol=1e-9)
    assert_allclose(sol.n, N_TRUE, atol=1e-9)
    assert sol.alpha == pytest.approx(pose[2] - SC.goal[2])


def test_c_h_equals_direct_law_near_the_goal():
    # Near H = I both laws are the same linear map of the pose error.
    cfg = ControllerConfig()
    pose = (SC.goal[0] + 0.01, SC.goal[1] - 0.02, 0.005)
    h = euclidean_homography(SC.goal, pose, SC.plane)
    cd = direct_command(h, cfg, alpha_s=pose[2]).as_array()
    ch = decomposition_command(h, cfg).as_array()
    assert_allclose(ch, cd, rtol=0.05, atol=1e-4)


def test_c_h_closed_loop_converges():
    res = run_analytic(SC.goal, SC.start, SC.plane, ControllerConfig(), t_max=90.0,
                       law=decomposition_command)
    assert res.reached, res.final_error


def test_c_h_refuses_bad_shape():
    with pytest.raises(ValueError, match='shape'):
        decompose(np.eye(2), N_TRUE)


def test_noise_free_fitted_h_never_gives_nan_and_is_recovered():
    """OpenCV returns NaN for some exactly planar fitted H; the SVD fallback recovers them."""
    import cv2

    from dhc_ros.core.homography import euclidean_to_pixel, pixel_to_euclidean

    k = SC.camera.K
    path = run_analytic(SC.goal, SC.start, SC.plane, ControllerConfig()).poses
    pts = np.random.default_rng(0).uniform([0, 0], [640, 480], (100, 2))
    nan_cases = 0
    for pose in path:
        g = euclidean_to_pixel(euclidean_homography(SC.goal, pose, SC.plane), k)
        ph = np.hstack([pts, np.ones((100, 1))]) @ g.T
        cur = ph[:, :2] / ph[:, 2:]
        h = pixel_to_euclidean(cv2.findHomography(pts, cur, 0)[0], k, pts, cur)
        opencv_nan = not all(np.all(np.isfinite(n)) for n in cv2.decomposeHomographyMat(h, np.eye(3))[3])
        nan_cases += opencv_nan
        sol = decompose(h, N_TRUE)
        rot, t = relative_pose(SC.goal, pose)
        assert sol is not None
        # OpenCV's own solutions are good to ~2e-4 here; the SVD fallback's to 1e-6.
        tol = 1e-6 if opencv_nan else 1e-3
        if np.linalg.norm(t) > 0.05:  # the normal is unobservable without translation
            assert_allclose(sol.R, rot, atol=tol)
            assert_allclose(sol.t_over_d, t / D_TRUE, atol=tol)
    assert nan_cases > 0  # the case this guards against does occur on this path
