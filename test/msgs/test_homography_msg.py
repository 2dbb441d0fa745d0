import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from dhc_ros.msgs.homography_msg import homography_to_msg, msg_to_homography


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
