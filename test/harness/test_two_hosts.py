"""The robot and its companion computer as two hosts (network namespaces) on one link.

sim_node runs on the robot, tracker_node and controller_node on the companion, each host with
the link profile and firewall of `dhc link-profile`; a third host on another link of the robot
publishes cmd_vel and homography. Slow: each scenario starts its own processes (15-30 s).
"""

import shutil

import pytest

from dhc_ros.harness import netns, two_hosts

REASON = netns.unavailable_reason()
NFT = shutil.which('nft')
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(REASON is not None, reason=f'no test hosts here: {REASON}')]
needs_nft = pytest.mark.skipif(NFT is None, reason='nft (Debian package nftables) is not installed')
CMD_TIMEOUT = 0.5  # sim_node's (config/sim.yaml): the base's own watchdog
ODOM_PERIOD = 1.0 / 30.0


@needs_nft
def test_the_loop_across_the_link_survives_a_cut_with_the_base_still(tmp_path):
    r = two_hosts.run_over_link(cut_s=5.0, log_dir=tmp_path)
    # Colour images (bgr8, 900 KiB) reach the tracker at the camera rate.
    assert r['encoding'] == 'bgr8'
    assert r['image_rate_hz'] >= 0.95 * r['camera_rate_hz'], r
    # The cable is pulled mid-path at full speed: the robot hears no command, and its base
    # stops within its own command timeout and does not move for the rest of the cut.
    assert r['odom_during_cut'] >= 100, r
    assert r['stop_after_cut_s'] <= CMD_TIMEOUT + 2 * ODOM_PERIOD, r
    assert r['moved_while_cut_m'] == 0.0, r
    # Back on the cable, servoing resumes and reaches the goal.
    assert r['resumed_after_s'] is not None and r['resumed_after_s'] < 2.0, r
    assert r['reached'], r
    assert not r['dead_processes'], r


def assert_still(r):
    assert r['outside_publisher']['sent'] > 20, r  # it did publish, all along
    assert r['outside_publisher']['matched_subscribers'] == {'cmd_vel': 0, 'homography': 0}, r
    assert r['homographies_received'] == 0, r
    assert r['moved_m'] == 0.0 and r['turned_rad'] == 0.0, r
    assert not r['dead_processes'], r


def test_a_publisher_on_another_network_of_the_robot_does_not_move_the_base(tmp_path):
    # It tries multicast discovery on its link and unicast to the robot's address there.
    assert_still(two_hosts.run_outside_attack(robot_profile=True, log_dir=tmp_path))


def test_without_the_profile_the_same_publisher_drives_the_base(tmp_path):
    # The control case: DDS as it comes listens on every interface.
    r = two_hosts.run_outside_attack(robot_profile=False, log_dir=tmp_path)
    assert r['outside_publisher']['matched_subscribers']['cmd_vel'] >= 1, r
    assert r['homographies_received'] > 0, r
    assert r['moved_m'] > 0.1, r


@needs_nft
def test_the_firewall_stops_a_publisher_that_routes_to_the_link_address(tmp_path):
    assert_still(two_hosts.run_outside_attack(robot_profile=True, routed=True, firewall=True,
                                              log_dir=tmp_path))


def test_the_profile_alone_does_not_stop_a_publisher_that_routes_to_the_link_address(tmp_path):
    # Why the firewall: Linux takes a packet for the link address on any interface.
    r = two_hosts.run_outside_attack(robot_profile=True, routed=True, firewall=False, log_dir=tmp_path)
    assert r['moved_m'] > 0.1, r
