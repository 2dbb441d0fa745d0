"""unknown: parameters no dhc_ros node declares are named, with the nearest declared name."""

from dhc_ros.params.unknown import KNOWN, unknown_parameter_warnings


def test_a_misspelt_name_is_named_with_the_nearest_one():
    (w,) = unknown_parameter_warnings('/robot1/controller_node', ['c_1', 'c2'])
    assert "unknown parameter 'c_1'" in w and 'did you mean c1' in w
    assert w.startswith('/robot1/controller_node')


def test_names_of_other_dhc_ros_nodes_and_of_ros_itself_stay_silent():
    # sim.yaml's /** section gives the tracker camera_rate; rclpy declares use_sim_time.
    assert 'camera_rate' in KNOWN
    assert unknown_parameter_warnings('/tracker_node', ['camera_rate', 'use_sim_time',
                                                        'qos_overrides./cmd_vel.publisher.depth']) == []


def test_a_name_near_nothing_gets_no_guess():
    (w,) = unknown_parameter_warnings('/sim_node', ['zzzzqqq'])
    assert 'did you mean' not in w
