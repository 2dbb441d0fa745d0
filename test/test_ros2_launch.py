"""`ros2 launch dhc_ros dhc.launch.py` and `dhc.launch.xml`, as a ROS user starts the package.

The package is colcon-built into a temporary workspace and launched by package name with the
system's `ros2` or one built from ../shared/ros2 (ros2_cli.py); without either the tests skip
and say why. Waits have deadlines, never fixed sleeps; every launch runs in its own session
and is stopped by its process group.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy_harness import Harness
from ros2_cli import installed_ros2, stop_process
from sensor_msgs.msg import Image
from std_msgs.msg import Bool

START_DEADLINE = 90.0  # s: three nodes on a loaded 2-core machine
GOAL_DEADLINE = 120.0  # s: the demo arrives after about 20 s of simulated motion


@pytest.fixture(scope='module')
def ros2(tmp_path_factory):
    return installed_ros2(tmp_path_factory.mktemp('ws'))


@pytest.fixture
def graph():
    h = Harness()
    node = h.node('launch_observer')
    yield h, node
    h.close()


@pytest.fixture
def launch(ros2):
    """launch(file, **arguments): `ros2 launch dhc_ros FILE name:=value ...`, stopped at teardown."""
    procs = []

    def start(file: str, **arguments):
        procs.append(ros2.popen('launch', 'dhc_ros', file, *(f'{k}:={v}' for k, v in arguments.items())))
        return procs[-1]

    yield start
    for proc in procs:
        stop_process(proc, grace=10.0)


def nodes_in(node, namespace: str) -> set[str]:
    return {name for name, ns in node.get_node_names_and_namespaces() if ns == namespace}


def wait_for(graph, predicate, timeout: float, proc=None) -> bool:
    h, _ = graph
    return h.spin_until(lambda: predicate() or (proc is not None and proc.poll() is not None), timeout) \
        and predicate()


def parameters(graph, fqn: str) -> dict:
    """Every parameter of a running node, through its parameter services."""
    h, node = graph
    lister = node.create_client(ListParameters, f'{fqn}/list_parameters')
    getter = node.create_client(GetParameters, f'{fqn}/get_parameters')
    try:
        assert h.spin_until(lambda: lister.service_is_ready() and getter.service_is_ready(), 30.0), fqn
        names = _call(h, lister, ListParameters.Request()).result.names
        values = _call(h, getter, GetParameters.Request(names=list(names))).values
        return {n: _value(v) for n, v in zip(names, values, strict=True)}
    finally:
        node.destroy_client(lister)
        node.destroy_client(getter)


def _call(h, client, request):
    future = client.call_async(request)
    assert h.spin_until(future.done, 30.0), client.srv_name
    return future.result()


def _value(v):
    fields = {ParameterType.PARAMETER_BOOL: 'bool_value', ParameterType.PARAMETER_INTEGER: 'integer_value',
              ParameterType.PARAMETER_DOUBLE: 'double_value', ParameterType.PARAMETER_STRING: 'string_value',
              ParameterType.PARAMETER_DOUBLE_ARRAY: 'double_array_value',
              ParameterType.PARAMETER_INTEGER_ARRAY: 'integer_array_value',
              ParameterType.PARAMETER_STRING_ARRAY: 'string_array_value'}
    value = getattr(v, fields[v.type]) if v.type in fields else None
    return list(value) if hasattr(value, '__len__') and not isinstance(value, str) else value


@pytest.mark.slow
def test_launch_py_with_the_simulator_drives_the_vehicle_to_the_goal(launch, graph):
    h, node = graph
    reached = []
    node.create_subscription(Bool, '/robot1/goal_reached', lambda m: reached.append(m.data), 10)
    proc = launch('dhc.launch.py', sim='true', namespace='/robot1')
    want = {'sim_node', 'tracker_node', 'controller_node'}
    assert wait_for(graph, lambda: want <= nodes_in(node, '/robot1'), START_DEADLINE, proc), \
        f'nodes under /robot1: {nodes_in(node, "/robot1")} (launch exit code {proc.poll()})'
    assert wait_for(graph, lambda: any(reached), GOAL_DEADLINE, proc), \
        f'no goal_reached true on /robot1/goal_reached (launch exit code {proc.poll()})'


def rviz_names(path: Path) -> tuple[set[str], set[str]]:
    """The topics of the RViz config's displays, and the frames it names."""
    doc = yaml.safe_load(path.read_text())['Visualization Manager']
    topics = {d['Topic']['Value'] for d in doc['Displays'] if 'Topic' in d}
    frames = {doc['Global Options']['Fixed Frame'], doc['Views']['Current']['Target Frame']}
    return topics, frames


@pytest.mark.slow
def test_every_topic_and_frame_of_the_rviz_config_exists_in_a_running_loop(ros2, launch, graph):
    _, node = graph
    topics, frames = rviz_names(Path(__file__).resolve().parents[1] / 'config' / 'dhc.rviz')
    proc = launch('dhc.launch.py', sim='true')
    assert wait_for(graph, lambda: {'sim_node', 'tracker_node', 'controller_node'} <= nodes_in(node, '/'),
                    START_DEADLINE, proc), proc.poll()
    # A viewer subscribes: the debug image and the goal estimate are made only for a listener.
    node.create_subscription(Image, '/tracker/debug_image', lambda m: None, 1)
    node.create_subscription(PoseStamped, '/goal_pose_estimate', lambda m: None, 5)

    def published():
        return {name for name, _ in node.get_topic_names_and_types()
                if node.get_publishers_info_by_topic(name)}

    assert wait_for(graph, lambda: topics | {'/tf', '/tf_static'} <= published(), 30.0), \
        sorted(topics - published())
    # The frames: from /tf and /tf_static as `ros2 topic echo` prints them (tf2_msgs is in the
    # ROS tools' environment, not necessarily in this process).
    seen, said = set(), []
    for topic in ('/tf', '/tf_static'):
        durability = 'transient_local' if topic == '/tf_static' else 'volatile'
        echo = ros2.run('topic', 'echo', '--once', '--no-daemon', '--qos-reliability', 'reliable',
                        '--qos-durability', durability, topic, 'tf2_msgs/msg/TFMessage', timeout=60.0)
        seen |= set(re.findall(r"frame_id: (\S+)", echo.stdout))
        said.append((topic, echo.returncode, echo.stdout[-300:], echo.stderr[-300:]))
    assert frames <= {f.strip("'") for f in seen}, (frames, said)


@pytest.mark.slow
def test_the_xml_file_starts_the_same_nodes_with_the_same_parameters(launch, graph):
    _, node = graph
    got = {}
    want = {'sim_node', 'tracker_node', 'controller_node'}
    for file, ns in (('dhc.launch.py', '/py'), ('dhc.launch.xml', '/xml')):
        proc = launch(file, sim='true', namespace=ns)
        assert wait_for(graph, lambda ns=ns: want <= nodes_in(node, ns), START_DEADLINE, proc), \
            (file, proc.poll())
        got[file] = {n: parameters(graph, f'{ns}/{n}') for n in sorted(want)}
        stop_process(proc, grace=10.0)
    py, xml = got['dhc.launch.py'], got['dhc.launch.xml']
    assert py == xml
    assert py['controller_node']['c1'] == -0.5 and py['tracker_node']['intrinsics'] == [0.0] * 4


@pytest.mark.slow
def test_a_real_vehicle_launch_remaps_the_camera_and_cmd_vel_and_starts_disabled(launch, graph):
    _, node = graph
    ns = '/robot3'
    proc = launch('dhc.launch.xml', sim='false', namespace=ns, camera_ns='/cam', cmd_vel='dhc/cmd_vel')
    want = {'tracker_node', 'controller_node'}
    assert wait_for(graph, lambda: want <= nodes_in(node, ns), START_DEADLINE, proc), proc.poll()
    assert nodes_in(node, ns) == want  # no simulator

    def subscribed(name):
        return {t for t, _ in node.get_subscriber_names_and_types_by_node(name, ns)}

    def published(name):
        return {t for t, _ in node.get_publisher_names_and_types_by_node(name, ns)}

    assert wait_for(graph, lambda: {'/cam/image_raw', '/cam/camera_info', '/cam/goal_image'}
                    <= subscribed('tracker_node'), 30.0), subscribed('tracker_node')
    assert wait_for(graph, lambda: f'{ns}/dhc/cmd_vel' in published('controller_node'), 30.0)
    ctrl = parameters(graph, f'{ns}/controller_node')
    assert ctrl['start_enabled'] is False and ctrl['use_stamped_cmd_vel'] is True
    assert max(ctrl['max_accel'] + ctrl['max_decel']) < 1e3
    assert parameters(graph, f'{ns}/tracker_node')['goal_source'] == 'capture'



@pytest.mark.slow
@pytest.mark.parametrize('file', ['dhc.launch.py', 'dhc.launch.xml'])
def test_params_dir_replaces_the_installed_parameter_files(launch, graph, tmp_path, file):
    _, node = graph
    root = Path(__file__).resolve().parents[1] / 'config'
    for name in ('tracker.yaml', 'controller.yaml'):
        text = (root / name).read_text()
        if name == 'controller.yaml':
            text = text.replace('c1: -0.5 ', 'c1: -0.3 ')
        (tmp_path / name).write_text(text)
    ns = '/robot4' + file.split('.')[-1]
    proc = launch(file, sim='false', namespace=ns, params_dir=str(tmp_path))
    assert wait_for(graph, lambda: 'controller_node' in nodes_in(node, ns), START_DEADLINE, proc), proc.poll()
    ctrl = parameters(graph, f'{ns}/controller_node')
    assert ctrl['c1'] == -0.3 and ctrl['start_enabled'] is True  # the given file, not config/robot/
