"""The lens model: CameraInfo's distortion models, the inverse to 0.01 px, the remap maps."""

import cv2
import numpy as np
import pytest

from dhc_ros.core.lens import Lens, calibration_fields

W, H = 640, 480
K = [500.0, 0.0, 319.5, 0.0, 500.0, 239.5, 0.0, 0.0, 1.0]
K_SKEW = [520.0, 1.5, 330.0, 0.0, 505.0, 236.0, 0.0, 0.0, 1.0]
LENSES = {
    # The barrel lens (a typical wide webcam), with a little tangential distortion.
    'barrel': ('plumb_bob', [-0.28, 0.07, 0.0005, -0.0003, 0.0]),
    'rational': ('rational_polynomial', [-0.3, 0.1, 0.001, 0.0005, 0.0, 0.05, 0.0, 0.02]),
    # An Azure Kinect colour camera's published D (its CameraInfo in issue #44 of its driver).
    'kinect': ('rational_polynomial', [0.77990, -2.98028, 0.000748, 5.66e-05, 1.69975, 0.65722,
                                       -2.81191, 1.63024]),
    'fisheye': ('equidistant', [-0.02, 0.01, -0.005, 0.001]),
}


def grid(n=40):
    u, v = np.meshgrid(np.linspace(0, W - 1, n), np.linspace(0, H - 1, n))
    return np.column_stack([u.ravel(), v.ravel()])


def lens(name, k=K):
    model, d = LENSES[name]
    return Lens.from_fields(W, H, model, d, k)


@pytest.mark.parametrize('name', sorted(LENSES))
@pytest.mark.parametrize('k', [K, K_SKEW])
def test_undistort_inverts_distort_to_a_hundredth_of_a_pixel(name, k):
    lz = lens(name, k)
    ideal = grid()
    # Both ways round: ideal -> delivered -> ideal, and delivered -> ideal -> delivered,
    # over the whole image (the corners are where a 5-iteration inverse falls short).
    back = lz.undistort_points(lz.distort_points(ideal))
    assert np.max(np.hypot(*(back - ideal).T)) < 0.01
    there = lz.distort_points(lz.undistort_points(ideal))
    assert np.max(np.hypot(*(there - ideal).T)) < 0.01


@pytest.mark.parametrize('name', sorted(LENSES))
def test_forward_model_is_opencvs(name):
    lz = lens(name)
    ideal = grid()
    kk = np.array(K).reshape(3, 3)
    xy = np.column_stack([(ideal[:, 0] - K[2]) / K[0], (ideal[:, 1] - K[5]) / K[4]])
    if lz.model == 'equidistant':
        ref = cv2.fisheye.distortPoints(xy.reshape(-1, 1, 2), kk, lz.D).reshape(-1, 2)
    else:
        ref, _ = cv2.projectPoints(np.column_stack([xy, np.ones(len(xy))]), np.zeros(3), np.zeros(3),
                                   kk, lz.D)
        ref = ref.reshape(-1, 2)
    np.testing.assert_allclose(lz.distort_points(ideal), ref, atol=1e-9)


def test_opencvs_default_five_iterations_are_not_enough_for_the_barrel_lens():
    # Why undistort_points iterates to a tolerance: cv2.undistortPoints' default leaves
    # more than a hundredth of a pixel near the corners.
    lz = lens('barrel')
    ideal = grid()
    delivered = lz.distort_points(ideal)
    kk = np.array(K).reshape(3, 3)
    five = cv2.undistortPoints(delivered.reshape(-1, 1, 2), kk, lz.D, P=kk).reshape(-1, 2)
    assert np.max(np.hypot(*(five - ideal).T)) > 0.01


def test_barrel_distortion_pulls_the_corners_in():
    lz = lens('barrel')
    corner = lz.distort_points([[0.0, 0.0]])[0]
    assert corner[0] > 10 and corner[1] > 10


@pytest.mark.parametrize('name', ['barrel', 'rational', 'fisheye'])
def test_a_straight_line_stays_straight_through_the_maps_and_undistortion(name):
    lz = lens(name)
    ideal = np.full((H, W), 230, np.uint8)
    # A near-horizontal line close to the top, where the lens bends it most.
    cv2.line(ideal, (-50, 40), (W + 50, 70), 20, 3, cv2.LINE_AA)
    mx, my = lz.distortion_maps()
    delivered = cv2.remap(ideal, mx, my, cv2.INTER_LINEAR, borderValue=230)
    dark = 230.0 - delivered.astype(float)
    pts = []
    for x in range(60, W - 60, 4):
        col = dark[:, x]
        rows = np.nonzero(col > 20)[0]
        if rows.size == 0:
            continue
        lo, hi = rows.min() - 2, rows.max() + 3
        wts = col[lo:hi]
        pts.append([x, float(np.sum(wts * np.arange(lo, hi)) / np.sum(wts))])
    pts = np.array(pts)
    assert len(pts) > 100

    def straightness(p):
        c = p - p.mean(axis=0)
        return np.linalg.svd(c, compute_uv=False)[-1] / np.sqrt(len(p))

    # Bent in the delivered image (so the check can fail), straight once undistorted.
    assert straightness(pts) > 2.0
    assert straightness(lz.undistort_points(pts)) < 0.1


def test_all_zero_distortion_is_the_pinhole_and_touches_nothing():
    for model, n in (('plumb_bob', 5), ('rational_polynomial', 8), ('equidistant', 4),
                     ('plumb_bob', 0), ('', 0)):
        lz = Lens.from_fields(W, H, model, [0.0] * n, K)
        assert lz.is_pinhole and lz.describe() == 'pinhole'
        pts = grid() + 0.123
        out = lz.undistort_points(pts)
        assert out is not pts and np.array_equal(out, pts)
        assert np.array_equal(lz.distort_points(pts), pts)
        mx, my = lz.distortion_maps()
        u, v = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
        assert np.array_equal(mx, u) and np.array_equal(my, v)


@pytest.mark.parametrize('model, d, what', [
    ('fisheye', [0.1, 0, 0, 0], "unknown distortion model 'fisheye'"),
    ('kannala_brandt', [0.0] * 4, "unknown distortion model 'kannala_brandt'"),
    ('plumb_bob', [0.1, 0, 0, 0], 'plumb_bob takes 5 coefficients, D has 4'),
    ('rational_polynomial', [0.1, 0, 0, 0, 0], 'rational_polynomial takes 8 coefficients, D has 5'),
    ('equidistant', [0.1, 0, 0, 0, 0], 'equidistant takes 4 coefficients, D has 5'),
    ('', [0.1, 0, 0, 0, 0], 'distortion_model is empty but D is not zero'),
    ('plumb_bob', [float('nan'), 0, 0, 0, 0], 'must be finite'),
])
def test_unusable_distortion_is_refused_naming_it(model, d, what):
    with pytest.raises(ValueError, match=what):
        Lens.from_fields(W, H, model, d, K)


def test_bad_k_is_refused():
    with pytest.raises(ValueError, match='K has 8 values'):
        Lens.from_fields(W, H, 'plumb_bob', [], K[:8])
    with pytest.raises(ValueError, match='not a pinhole matrix'):
        Lens.from_fields(W, H, 'plumb_bob', [], [0.0] * 9)


def test_rectified_uses_ps_left_block_and_ignores_d():
    p = [480.0, 0.0, 321.0, -48.0, 0.0, 482.0, 238.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    lz = Lens.from_fields(W, H, 'plumb_bob', [-0.28, 0.07, 0, 0, 0], K, p, rectified=True)
    assert lz.is_pinhole
    np.testing.assert_array_equal(lz.K, [[480, 0, 321], [0, 482, 238], [0, 0, 1]])
    # Even a model the tracker does not know: the rectified image has no distortion.
    assert Lens.from_fields(W, H, 'weird', [1.0], K, p, rectified=True).is_pinhole
    with pytest.raises(ValueError, match="rectified: P's left 3x3 is not a pinhole"):
        Lens.from_fields(W, H, 'plumb_bob', [], K, [0.0] * 12, rectified=True)
    with pytest.raises(ValueError, match='P must hold 12 values'):
        Lens.from_fields(W, H, 'plumb_bob', [], K, [], rectified=True)


def test_from_camera_info_reads_the_message_fields():
    class Info:
        width, height, distortion_model = W, H, 'plumb_bob'
        d = LENSES['barrel'][1]
        k = K
        p = K[:3] + [0.0] + K[3:6] + [0.0] + K[6:] + [0.0]

    lz = Lens.from_camera_info(Info())
    assert lz.model == 'plumb_bob' and (lz.width, lz.height) == (W, H)
    np.testing.assert_array_equal(lz.D, LENSES['barrel'][1])
    assert Lens.from_camera_info(Info(), rectified=True).is_pinhole


def test_points_the_lens_cannot_produce_are_nan():
    # r (1 - 0.28 r^2) is largest at r = 1.09: no ideal point distorts beyond 0.727 f = 363 px
    # from the centre. A delivered point there must not come back as a wrong finite one.
    lz = Lens.from_fields(W, H, 'plumb_bob', [-0.28, 0.0, 0.0, 0.0, 0.0], K)
    out = lz.undistort_points([[319.5 + 350.0, 239.5], [319.5 + 380.0, 239.5]])
    assert np.all(np.isfinite(out[0])) and np.all(np.isnan(out[1]))


def test_scaled_lens_matches_a_resized_image():
    lz = lens('barrel')
    half = lz.scaled(0.5)
    assert (half.width, half.height) == (W // 2, H // 2)
    # The same ray: a full-size ideal pixel and its half-size one distort to the same place.
    p = np.array([[100.0, 50.0], [600.0, 400.0]])
    full = lz.distort_points(p)
    small = half.distort_points((p + 0.5) * 0.5 - 0.5)
    np.testing.assert_allclose((small + 0.5) * 2 - 0.5, full, atol=1e-9)


def test_equality_compares_every_field():
    assert lens('barrel') == lens('barrel')
    assert lens('barrel') != lens('rational')
    assert lens('barrel') != lens('barrel', K_SKEW)
    assert lens('barrel') != Lens.from_fields(W + 2, H, *LENSES['barrel'], K)


# -- construction and its checks, what each call returns ---------------------------------------------

P = [500.0, 0.0, 319.5, 0.0, 0.0, 500.0, 239.5, 0.0, 0.0, 0.0, 1.0, 0.0]


def test_calibration_fields_reads_camera_calibrations_yaml_layout():
    # Hand-written YAML may hold integers: the arrays are float64 all the same.
    doc = {'image_width': 640, 'image_height': 480, 'distortion_model': 'plumb_bob',
           'camera_matrix': {'rows': 3, 'cols': 3, 'data': [500, 0, 320, 0, 500, 240, 0, 0, 1]},
           'distortion_coefficients': {'rows': 1, 'cols': 5, 'data': [0, 0, 0, 0, 1]},
           'projection_matrix': {'rows': 3, 'cols': 4, 'data': [500, 0, 320, 0, 0, 500, 240, 0, 0, 0, 1, 0]}}
    w, h, model, d, k, p = calibration_fields(doc)
    assert (w, h, model) == (640, 480, 'plumb_bob') and type(w) is int and type(h) is int
    assert k.dtype == np.float64 and k.tolist() == [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]
    assert d.dtype == np.float64 and d.tolist() == [0.0, 0.0, 0.0, 0.0, 1.0]
    assert p.dtype == np.float64 and p.tolist() == [500.0, 0.0, 320.0, 0.0, 0.0, 500.0, 240.0, 0.0, 0.0, 0.0,
                                                    1.0, 0.0]
    same = Lens.from_fields(W, H, 'plumb_bob', [0, 0, 0, 0, 1], [500, 0, 320, 0, 500, 240, 0, 0, 1])
    assert Lens.from_fields(w, h, model, d, k, p) == same
    # Optional fields absent, or present but empty: '' and empty float arrays.
    for extra in ({}, {'distortion_model': None, 'distortion_coefficients': None, 'projection_matrix': None},
                  {'distortion_coefficients': {'data': None}, 'projection_matrix': {'data': []}}):
        doc = {'image_width': '320', 'image_height': 240.0, 'camera_matrix': {'data': K}, **extra}
        w, h, model, d, k, p = calibration_fields(doc)
        assert (w, h, model) == (320, 240, '')
        assert d.shape == (0,) and p.shape == (0,) and d.dtype == p.dtype == np.float64
        assert k.tolist() == K
    with pytest.raises(KeyError):
        calibration_fields({'image_width': 1, 'image_height': 1})


@pytest.mark.parametrize('k, ok', [
    (np.eye(3), True),  # normalized coordinates
    ([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 1.0]], True),
    ([[500.0, 1.5, 320.0], [0.0, 480.0, 240.0], [0.0, 0.0, 1.0]], True),  # skew is allowed
    ([[0.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]], False),
    ([[500.0, 0.0, 320.0], [0.0, 0.0, 240.0], [0.0, 0.0, 1.0]], False),
    ([[500.0, 0.0, 320.0], [0.0, -500.0, 240.0], [0.0, 0.0, 1.0]], False),
    ([[500.0, 0.0, 320.0], [0.5, 500.0, 240.0], [0.0, 0.0, 1.0]], False),  # k21 must be 0
    ([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 2.0]], False),
    ([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.1, 0.0, 1.0]], False),
    ([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, None]], False),
    ([[500.0, 0.0], [0.0, 500.0]], False),
])
def test_k_must_be_a_pinhole_matrix(k, ok):
    if ok:
        assert np.array_equal(Lens(np.array(k, dtype=float)).K, np.array(k, dtype=float))
        return
    with pytest.raises(ValueError, match='^K is not a pinhole matrix with fx, fy > 0: '):
        Lens(k)


def test_the_refusals_name_what_is_wrong():
    with pytest.raises(ValueError, match=r'^K is not a pinhole matrix with fx, fy > 0: \[0.0, 0.0, 0.0'):
        Lens(np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r'^a pinhole lens takes no distortion coefficients, got \[0.1\]$'):
        Lens(np.eye(3), D=[0.1])
    with pytest.raises(ValueError, match=r"^unknown distortion model 'fish' \(supported: plumb_bob, "
                                         r'rational_polynomial, equidistant\)$'):
        Lens(np.eye(3), model='fish', D=[0.1])
    with pytest.raises(ValueError, match=r"^unknown distortion model 'fish' \(supported: plumb_bob, "
                                         r'rational_polynomial, equidistant; or rectified: true'):
        Lens.from_fields(W, H, 'fish', [0.1], K)
    with pytest.raises(ValueError, match=r'^distortion coefficients must be finite, got \[nan, 0.0'):
        Lens(np.eye(3), model='plumb_bob', D=[None, 0, 0, 0, 0])
    with pytest.raises(ValueError, match='^distortion coefficients must be finite'):
        Lens.from_fields(W, H, 'plumb_bob', [None, 0, 0, 0, 0], K)
    for w, h in ((-1, 480), (640, -1)):
        with pytest.raises(ValueError, match=f'^image size must not be negative, got {w}x{h}$'):
            Lens(np.eye(3), w, h)
    with pytest.raises(ValueError, match='^K is not a pinhole matrix'):
        Lens.from_fields(W, H, '', [], [500, 0, 320, 0, 500, 240, 0, 0, None])
    with pytest.raises(ValueError, match='^rectified: P must hold 12 values, got 0$'):
        Lens.from_fields(W, H, 'plumb_bob', [], K, None, rectified=True)


def test_a_lens_holds_its_fields_normalized():
    lz = Lens([[1, 0, 0], [0, 1, 0], [0, 0, 1]], 640.0, 480.0, 'plumb_bob', [[-0.28, 0.07, 0, 0, 0]])
    assert isinstance(lz.K, np.ndarray) and lz.K.dtype == np.float64 and np.array_equal(lz.K, np.eye(3))
    assert type(lz.width) is int and type(lz.height) is int and (lz.width, lz.height) == (640, 480)
    assert isinstance(lz.D, np.ndarray) and lz.D.dtype == np.float64 and lz.D.shape == (5,)
    assert Lens(np.eye(3), 0, 0).width == 0 and Lens(np.eye(3), 1, 1).height == 1  # 0 x 0: unknown size
    # None for D is no distortion; a rectified lens keeps the image size.
    assert Lens.from_fields(W, H, 'plumb_bob', None, K).is_pinhole
    rect = Lens.from_fields(W, H, 'plumb_bob', [], K, P, rectified=True)
    assert (rect.width, rect.height) == (W, H)
    assert lens('barrel').describe() == 'plumb_bob [-0.28, 0.07, 0.0005, -0.0003, 0]'
    assert lens('fisheye').describe() == 'equidistant [-0.02, 0.01, -0.005, 0.001]'


def test_scaled_takes_each_axis_its_own_factor():
    lz = lens('barrel')
    wide = lz.scaled(0.5, 0.25)
    assert (wide.width, wide.height) == (W // 2, H // 4)
    assert wide.K[0, 0] == pytest.approx(0.5 * lz.K[0, 0])
    assert wide.K[1, 1] == pytest.approx(0.25 * lz.K[1, 1])
    assert np.array_equal(wide.D, lz.D)


def test_points_come_back_as_float_arrays_one_point_or_many():
    pin = Lens(np.array(K).reshape(3, 3), W, H)
    for call in (pin.distort_points, pin.undistort_points):
        out = call([[100, 200], [300, 50]])
        assert out.dtype == np.float64 and out.tolist() == [[100.0, 200.0], [300.0, 50.0]]
        assert call(np.zeros((0, 2))).shape == (0, 2)
    lz = lens('barrel')
    corner = np.array([[10.0, 12.0]])
    one = lz.undistort_points(corner)
    assert one.shape == (1, 2) and np.hypot(*(one - corner)[0]) > 10.0  # a single point is undistorted too
    assert np.allclose(lz.distort_points(one), corner, atol=0.01)
    assert lz.undistort_points(np.zeros((0, 2))).shape == (0, 2)


def test_distortion_maps_need_an_image_size():
    lz = Lens.from_fields(0, 0, *LENSES['barrel'], K)
    with pytest.raises(ValueError, match='^distortion_maps needs an image size, got 0x0$'):
        lz.distortion_maps()
    for w, h in ((10, 0), (0, 10)):
        with pytest.raises(ValueError, match=f'^distortion_maps needs an image size, got {w}x{h}$'):
            lz.distortion_maps(w, h)
    mx, my = lz.distortion_maps(1, 1)
    assert mx.shape == my.shape == (1, 1) and mx.dtype == np.float32


def test_pixels_the_lens_cannot_produce_map_to_minus_one():
    # f = 250: the fold-over radius 0.727 f = 182 px is inside the 640 x 480 image.
    k = [250.0, 0.0, 319.5, 0.0, 250.0, 239.5, 0.0, 0.0, 1.0]
    lz = Lens.from_fields(W, H, 'plumb_bob', [-0.28, 0.0, 0.0, 0.0, 0.0], k)
    mx, my = lz.distortion_maps()
    outside = (mx == -1.0) & (my == -1.0)
    assert outside[0, 0] and outside[-1, -1]  # the corners
    assert not outside[240, 320] and abs(mx[240, 320] - 320.0) < 1.0  # the centre maps near itself
    assert np.all(np.isfinite(mx)) and np.all(np.isfinite(my))
    assert np.all((mx == -1.0) == (my == -1.0))
    assert np.all(mx[~outside] >= 0.0)
