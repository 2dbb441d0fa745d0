import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from dhc_ros.msgs.homography_msg import RouteTag, homography_to_msg, msg_to_homography, msg_to_route_tag


def test_homography_round_trip_and_documented_layout():
    h = np.arange(9.0).reshape(3, 3)
    msg = homography_to_msg(h)
    assert [d.label for d in msg.layout.dim] == ['rows', 'cols']
    assert [(d.size, d.stride) for d in msg.layout.dim] == [(3, 9), (3, 3)]
    assert list(msg.data) == list(range(9))  # row-major
    np.testing.assert_array_equal(msg_to_homography(msg), h)


def test_empty_layout_is_accepted_for_nine_values():
    np.testing.assert_array_equal(msg_to_homography(Float64MultiArray(data=[1.0] * 9)), np.ones((3, 3)))


def test_data_offset_is_respected():
    msg = Float64MultiArray(data=[7.0] + list(np.eye(3).ravel()))
    msg.layout.data_offset = 1
    np.testing.assert_array_equal(msg_to_homography(msg), np.eye(3))


@pytest.mark.parametrize('data, dims, word', [
    ([1.0] * 8, [], '9 values'),
    ([1.0] * 10, [], '9 values'),
    ([1.0] * 9, [(9, 9)], '3 x 3'),
    ([1.0] * 9, [(1, 9), (9, 9)], '3 x 3'),
])
def test_malformed_messages_are_refused_with_the_reason(data, dims, word):
    msg = Float64MultiArray(data=data)
    msg.layout.dim = [MultiArrayDimension(label='x', size=s, stride=t) for s, t in dims]
    with pytest.raises(ValueError, match=word):
        msg_to_homography(msg)


def test_homography_to_msg_refuses_wrong_shape():
    with pytest.raises(ValueError, match='shape'):
        homography_to_msg(np.eye(4))


def test_route_tagged_homography_round_trips_and_reads_as_plain_h():
    h = np.arange(9.0).reshape(3, 3)
    tag = RouteTag(4, True, (0.0, 0.6, 0.8), 2.5)
    msg = homography_to_msg(h, tag)
    assert msg_to_route_tag(msg) == tag
    # A controller that knows no routes reads the same H from the tagged message.
    np.testing.assert_array_equal(msg_to_homography(msg), h)
    assert msg_to_route_tag(homography_to_msg(h)) is None


@pytest.mark.parametrize('key, final, n, d, word', [
    (-1, False, (0.0, 0.0, 1.0), 1.0, 'route key'),
    (1.5, False, (0.0, 0.0, 1.0), 1.0, 'route key'),
    (True, False, (0.0, 0.0, 1.0), 1.0, 'route key'),
    (0, False, (0.0, 0.0, 2.0), 1.0, 'unit'),
    (0, False, (0.0, 0.0, -1.0), 1.0, 'n3 > 0'),
    (0, False, (0.0, 0.0, 1.0), 0.0, 'd must'),
    (0, False, (0.0, 0.0, 1.0), float('nan'), 'd must'),
])
def test_a_route_tag_that_names_no_usable_key_is_refused(key, final, n, d, word):
    with pytest.raises(ValueError, match=word):
        RouteTag(key, final, n, d)


@pytest.mark.parametrize('offset, head, word', [
    (2, [1.0, 0.0], 'data_offset'),
    (6, [-3.0, 0.0, 0.0, 0.0, 1.0, 1.0], 'integer'),
    (6, [2.5, 0.0, 0.0, 0.0, 1.0, 1.0], 'integer'),
    (6, [float('nan'), 0.0, 0.0, 0.0, 1.0, 1.0], 'integer'),
    (6, [1.0, 0.5, 0.0, 0.0, 1.0, 1.0], 'final'),
    (6, [1.0, 0.0, 0.0, 0.0, -1.0, 1.0], 'n3 > 0'),
    (6, [1.0, 0.0, 0.0, 0.0, 1.0, -2.0], 'd must'),
])
def test_a_malformed_route_tag_is_refused_with_the_reason(offset, head, word):
    msg = Float64MultiArray(data=head + [0.0] * 9)
    msg.layout.data_offset = offset
    with pytest.raises(ValueError, match=word):
        msg_to_route_tag(msg)
