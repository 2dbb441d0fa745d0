"""The tracker's gates (core/tracker_gates.py): each closes on the figure it exists for, at its limit.

And what one frame yields: TrackResult from an Attempt, the empty results, the input checks.
"""

import math

import numpy as np
import pytest

from dhc_ros.core.robust_fit import Fit
from dhc_ros.core.tracker_config import GATES, TrackerConfig
from dhc_ros.core.tracker_gates import (
    NO_POINTS,
    Attempt,
    TrackResult,
    check_gray,
    check_intrinsics,
    empty_result,
    gate_failure,
)

CFG = TrackerConfig()  # min_inliers 25, min_inlier_ratio 0.5, max_rms_px 1.5, max_condition 100,
# max_planar_residual 0.1


def fit(**kw):
    """A fit that passes every gate by a margin, with some figures replaced."""
    n = kw.pop('n', 100)
    base = dict(G=np.eye(3) * 2.0, H=np.eye(3), inliers=np.ones(n, bool), n_inliers=n, inlier_ratio=1.0,
                rms=0.2, condition=2.0, planar_residual=0.01)
    base.update(kw)
    return Fit(**base)


# (gate, figure, value at the limit (passes), value beyond it (fails))
LIMITS = [
    ('min_inliers', 'n_inliers', CFG.min_inliers, CFG.min_inliers - 1),
    ('min_inlier_ratio', 'inlier_ratio', CFG.min_inlier_ratio, math.nextafter(CFG.min_inlier_ratio, 0.0)),
    ('max_rms_px', 'rms', CFG.max_rms_px, math.nextafter(CFG.max_rms_px, math.inf)),
    ('max_condition', 'condition', CFG.max_condition, math.nextafter(CFG.max_condition, math.inf)),
    ('max_planar_residual', 'planar_residual', CFG.max_planar_residual,
     math.nextafter(CFG.max_planar_residual, math.inf)),
]


def test_a_good_fit_passes_every_gate():
    assert gate_failure(fit(), CFG) == (None, '')


@pytest.mark.parametrize('gate, figure, at, beyond', LIMITS)
def test_each_gate_closes_just_beyond_its_limit_on_its_own_figure(gate, figure, at, beyond):
    assert gate_failure(fit(**{figure: at}), CFG) == (None, '')  # the limit itself passes
    name, reason = gate_failure(fit(**{figure: beyond}), CFG)
    assert name == gate
    assert gate in reason


@pytest.mark.parametrize('gate, figure, at, beyond', LIMITS)
def test_each_gate_follows_its_own_parameter(gate, figure, at, beyond):
    # Moving one limit moves that gate only, and the figures of the other gates do not matter to it.
    value = fit(**{figure: beyond})
    looser = {'min_inliers': 10, 'min_inlier_ratio': 0.2, 'max_rms_px': 3.0, 'max_condition': 1000.0,
              'max_planar_residual': 0.5}[gate]
    assert gate_failure(value, TrackerConfig(**{gate: looser})) == (None, '')
    for other, other_figure, _, other_beyond in LIMITS:
        if other != gate:
            moved = TrackerConfig(**{gate: looser})
            assert gate_failure(fit(**{other_figure: other_beyond}), moved)[0] == other


@pytest.mark.parametrize('figure, gate', [('rms', 'max_rms_px'), ('condition', 'max_condition'),
                                          ('planar_residual', 'max_planar_residual')])
def test_a_figure_that_is_not_a_number_closes_its_gate(figure, gate):
    assert gate_failure(fit(**{figure: math.nan}), CFG)[0] == gate
    assert gate_failure(fit(**{figure: math.inf}), CFG)[0] == gate


def test_the_first_failing_gate_in_gates_order_is_named():
    order = [g for g in GATES if g in {name for name, *_ in LIMITS}]
    assert order == [name for name, *_ in LIMITS]
    everything_bad = fit(**{figure: beyond for _, figure, _, beyond in LIMITS})
    for k, (gate, *_rest) in enumerate(LIMITS):
        # With the gates before it all passing, each failing gate is the one reported.
        kw = {figure: beyond for _, figure, _, beyond in LIMITS[k:]}
        assert gate_failure(fit(**kw), CFG)[0] == gate
    assert gate_failure(everything_bad, CFG)[0] == 'min_inliers'


def test_the_reasons_give_the_figure_and_the_limit():
    assert gate_failure(fit(n_inliers=24), CFG)[1] == '24 inliers < min_inliers = 25'
    assert gate_failure(fit(inlier_ratio=0.4321), CFG)[1] == 'inlier ratio 0.432 < min_inlier_ratio = 0.5'
    assert gate_failure(fit(rms=1.62), CFG)[1] == 'RMS 1.620 px > max_rms_px = 1.5'
    assert gate_failure(fit(condition=123.456), CFG)[1] == 'condition 123.5 > max_condition = 100'
    assert gate_failure(fit(planar_residual=0.12345), CFG)[1] == \
        'planar-motion residual 0.1235 > max_planar_residual = 0.1'


def test_check_gray_takes_8_bit_grey_images_of_32_by_32_or_more():
    img = np.zeros((32, 40), np.uint8)[:, ::1]
    out = check_gray(img, 'image')
    assert out.shape == (32, 40) and out.dtype == np.uint8 and out.flags.c_contiguous
    strided = np.zeros((64, 80), np.uint8)[::2, ::2]
    assert not strided.flags.c_contiguous and check_gray(strided, 'image').flags.c_contiguous
    assert np.shares_memory(check_gray(img, 'image'), img)  # no copy when none is needed
    for bad in (np.zeros((32, 40, 3), np.uint8), np.zeros((32, 40), np.float32), np.zeros(64, np.uint8)):
        with pytest.raises(ValueError, match=r'^goal image must be an 8-bit grayscale image \(H, W\), got'):
            check_gray(bad, 'goal image')
    assert check_gray(np.zeros((40, 32), np.uint8), 'image').shape == (40, 32)  # 32 wide is enough
    for shape, size in (((31, 40), '40x31'), ((40, 31), '31x40')):
        with pytest.raises(ValueError, match=f'^image is too small: {size} \\(need 32x32\\)$'):
            check_gray(np.zeros(shape, np.uint8), 'image')


def test_check_intrinsics():
    k = np.array([[500, 0, 320], [0, 400, 240], [0, 0, 1]])
    out = check_intrinsics(k)
    assert out.dtype == np.float64 and np.array_equal(out, k)
    assert check_intrinsics(k.tolist()).dtype == np.float64
    small = np.diag([0.5, 0.25, 1.0])  # any fx, fy > 0
    assert np.array_equal(check_intrinsics(small), small)
    for bad in (np.eye(2), np.full((3, 3), np.nan), np.diag([0.0, 1.0, 1.0]), np.diag([1.0, -1.0, 1.0]),
                np.diag([1.0, 0.0, 1.0]),
                [[1, 0, 0], [0, 1, 0], [0, 0, None]]):
        with pytest.raises(ValueError, match=r'^K must be finite intrinsics of shape \(3, 3\) with fx, fy'):
            check_intrinsics(bad)


TIMINGS = {'track': 1.0, 'anchor': 0.0, 'detect': 0.0, 'total': 1.5}


def _attempt(gate=None, reason='', n=6, anchored=True):
    inliers = np.array([True, False, True, True, False, True])[:n]
    f = fit(n=n, inliers=inliers, n_inliers=int(inliers.sum()), inlier_ratio=inliers.mean(), rms=0.3,
            condition=3.0, planar_residual=0.02)
    pts_goal = np.arange(2 * n, dtype=float).reshape(n, 2)
    return Attempt('track', f, pts_goal, pts_goal + 100.0, gate, reason, anchored, n_points=n), f


def test_a_passing_attempt_gives_a_tracking_result_with_its_inliers():
    attempt, f = _attempt()
    assert attempt.ok
    r = attempt.result(TIMINGS)
    assert isinstance(r, TrackResult)
    assert (r.state, r.gate, r.reason, r.path, r.anchored) == ('tracking', None, '', 'track', True)
    assert np.array_equal(r.H, f.H) and r.H is not f.H  # a copy: the caller may keep it
    assert np.array_equal(r.G, f.G) and r.G is not f.G
    assert (r.n_inliers, r.n_points, r.inlier_ratio) == (4, 6, f.inlier_ratio)
    assert (r.rms, r.condition, r.planar_residual) == (0.3, 3.0, 0.02)
    assert np.array_equal(r.pts_goal, attempt.pts_goal[f.inliers])
    assert np.array_equal(r.pts_cur, attempt.pts_cur[f.inliers])
    assert r.timings is TIMINGS


def test_a_failed_gate_gives_a_lost_result_with_the_fit_for_diagnostics_only():
    attempt, f = _attempt(gate='max_rms_px', reason='RMS too large', anchored=True)
    assert not attempt.ok
    r = attempt.result(TIMINGS)
    assert (r.state, r.gate, r.reason) == ('lost', 'max_rms_px', 'RMS too large')
    assert r.H is None  # never published
    assert np.array_equal(r.G, f.G)  # kept for diagnostics
    assert r.anchored is False  # a failed anchoring did not re-place the tracks
    assert r.n_inliers == 4 and r.rms == 0.3


def test_an_attempt_without_a_fit_gives_an_empty_lost_result():
    a = Attempt.failed('detect', 'min_match_inliers', '3 keypoints in the image', n_points=3)
    assert a.fit is None and not a.ok and a.n_points == 3 and a.anchored is False
    assert a.pts_goal is NO_POINTS and a.pts_cur is NO_POINTS
    r = a.result(TIMINGS)
    assert (r.state, r.gate, r.path) == ('lost', 'min_match_inliers', 'detect')
    assert r.reason == '3 keypoints in the image'
    assert r.H is None and r.G is None and r.n_points == 3 and r.n_inliers == 0
    assert r.timings is TIMINGS and r.anchored is False
    assert Attempt.failed('track', 'min_inliers', 'none').n_points == 0


def test_empty_results():
    r = empty_result('no_goal', None, 'no goal image', 'none', TIMINGS)
    assert (r.state, r.gate, r.path, r.anchored) == ('no_goal', None, 'none', False)
    assert r.reason == 'no goal image'
    assert r.H is None and r.G is None
    assert (r.n_inliers, r.n_points, r.inlier_ratio) == (0, 0, 0.0)
    assert all(math.isnan(v) for v in (r.rms, r.condition, r.planar_residual))
    assert r.pts_goal.shape == (0, 2) and r.pts_cur.shape == (0, 2)
    assert r.timings is TIMINGS
    assert empty_result('lost', 'min_contrast', 'dark', 'none', TIMINGS, n_points=7).n_points == 7
