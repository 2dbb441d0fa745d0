"""bag.run_recorder: the demo's bag keeps latched topics always, the rest once armed, images thinned."""

import pytest
from bag_helpers import Harness, decoded
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image

from dhc_ros.bag.run_recorder import IMAGE_TOPIC, LATCHED_TOPICS, RUN_TOPICS, RunRecorder
from dhc_ros.nodes.qos import LATCHED


@pytest.fixture
def harness():
    h = Harness()
    yield h
    h.close()


def test_unarmed_only_latched_topics_are_kept_then_everything_with_images_thinned(harness, tmp_path):
    h = harness
    assert set(LATCHED_TOPICS) <= set(RUN_TOPICS) and IMAGE_TOPIC not in RUN_TOPICS
    rec = RunRecorder(h.context, h.executor, tmp_path / 'bag', image_rate=2.0)
    try:
        peer = h.node('peer')
        goal = peer.create_publisher(PoseStamped, '/goal_pose', LATCHED)
        odom = peer.create_publisher(Odometry, '/odom', 10)
        image = peer.create_publisher(Image, IMAGE_TOPIC, qos_profile_sensor_data)
        wanted = {'/goal_pose', '/odom', IMAGE_TOPIC}
        assert h.spin_until(lambda: not wanted & set(rec.missing()), 10.0), rec.missing()
        assert not rec.ready()  # the other run topics have no publisher here

        goal.publish(PoseStamped())
        for _ in range(5):
            odom.publish(Odometry())
            image.publish(Image(height=1, width=1, encoding='mono8', step=1, data=[0]))
            h.spin_for(0.02)
        h.spin_for(0.2)
        assert rec.counts.get('/goal_pose') == 1
        assert rec.counts.get('/odom', 0) == 0 and rec.counts.get(IMAGE_TOPIC, 0) == 0

        rec.arm()
        for _ in range(20):  # 1 s of images at 20 Hz, kept at 2 Hz
            odom.publish(Odometry())
            image.publish(Image(height=1, width=1, encoding='mono8', step=1, data=[0]))
            h.spin_for(0.05)
        h.spin_for(0.2)
    finally:
        path = rec.close()
    assert rec.close() == path  # idempotent
    assert len(decoded(path, '/odom')) == 20
    assert 2 <= len(decoded(path, IMAGE_TOPIC)) <= 3
    assert len(decoded(path, '/goal_pose')) == 1


def test_a_fleets_bag_records_each_namespace_and_not_the_root(harness, tmp_path):
    h = harness
    rec = RunRecorder(h.context, h.executor, tmp_path / 'bag', image_rate=2.0,
                      namespaces=('/robot1', '/robot2'))
    try:
        peer = h.node('peer')
        odom = {ns: peer.create_publisher(Odometry, f'{ns}/odom', 10) for ns in ('/robot1', '/robot2', '')}
        image = {ns: peer.create_publisher(Image, f'{ns}{IMAGE_TOPIC}', qos_profile_sensor_data)
                 for ns in ('/robot1', '/robot2')}
        wanted = {'/robot1/odom', '/robot2/odom', '/robot1' + IMAGE_TOPIC, '/robot2' + IMAGE_TOPIC}
        assert h.spin_until(lambda: not wanted & set(rec.missing()), 10.0), rec.missing()
        assert '/odom' not in rec.missing() and '/robot1/cmd_vel' in rec.missing()
        rec.arm()
        for k in range(20):  # 1 s at 20 Hz; robot2's odom at half the rate
            odom['/robot1'].publish(Odometry())
            odom[''].publish(Odometry())
            if k % 2 == 0:
                odom['/robot2'].publish(Odometry())
            for pub in image.values():
                pub.publish(Image(height=1, width=1, encoding='mono8', step=1, data=[0]))
            h.spin_for(0.05)
        h.spin_for(0.2)
    finally:
        path = rec.close()
    assert len(decoded(path, '/robot1/odom')) == 20 and len(decoded(path, '/robot2/odom')) == 10
    assert '/odom' not in rec.counts
    # Each namespace's images thinned on their own: both get 2 Hz.
    for ns in ('/robot1', '/robot2'):
        assert 2 <= len(decoded(path, ns + IMAGE_TOPIC)) <= 3
