"""The package driven through the real ROS 2 command-line tools, as a ROS user does.

`colcon build` into a temporary workspace (src/dhc_ros a link to this checkout), then
`ros2 pkg`, `ros2 run`, `ros2 node`, `ros2 param` and `ros2 service` against it. The `ros2`
is the system's or one built from ../shared/ros2 (ros2_cli.py); without either the tests skip
and say why. Every process runs in its own session and is stopped by its process group.
Discovery can lag behind a node's start: waits have deadlines, never fixed sleeps, and the
verbs that look a node up get --no-daemon (no daemon left running) and a --timeout.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from contextlib import ExitStack
from pathlib import Path

import pytest
from rclpy_harness import Harness
from ros2_cli import ROOT, group_alive, installed_ros2, stop_process

NS = '/robot1'
NODES = {'controller_node': 'controller.yaml', 'tracker_node': 'tracker.yaml', 'sim_node': 'sim.yaml'}
START_DEADLINE = 60.0  # s for a node to show in the graph (a loaded 2-core machine: about 5-10 s)
C1_IN_FILE = -0.5  # config/controller.yaml


@pytest.fixture(scope='module')
def ros2_ws(tmp_path_factory):
    """`ros2` with this checkout built and installed in a temporary colcon workspace first."""
    return installed_ros2(tmp_path_factory.mktemp('ws'))


@pytest.fixture(scope='module')
def graph():
    """An rclpy node in this run's domain (conftest.py) that watches the ROS graph."""
    h = Harness()
    node = h.node('ros2_tools_observer')
    yield h, node
    h.close()


def names_in_graph(node) -> set[str]:
    return {f"{ns.rstrip('/')}/{name}" for name, ns in node.get_node_names_and_namespaces()}


def wait_for_nodes(graph, names, timeout: float, procs=()) -> set[str]:
    """Wait until all of names are in the graph; returns those missing (early if a process died)."""
    h, node = graph
    missing = set(names)

    def ready():
        missing.intersection_update(set(names) - names_in_graph(node))
        return not missing or any(p.poll() is not None for p in procs)

    h.spin_until(ready, timeout)
    return missing


def ros2_run(ros2_ws, stack: ExitStack, node: str, log: Path, ns: str = NS,
             *ros_args: str) -> subprocess.Popen:
    """`ros2 run dhc_ros NODE --ros-args -r __ns:=NS --params-file config/FILE` from the checkout."""
    out = stack.enter_context(open(log, 'w'))
    proc = ros2_ws.popen('run', 'dhc_ros', node, '--ros-args', '-r', f'__ns:={ns}', *ros_args,
                         '--params-file', f'config/{NODES[node]}', cwd=ROOT, stdout=out)
    stack.callback(stop_process, proc)
    return proc


@pytest.fixture(scope='module')
def robot1(ros2_ws, graph, tmp_path_factory):
    """The three nodes, each started with `ros2 run` under /robot1; stopped by process group."""
    logs = tmp_path_factory.mktemp('logs')
    with ExitStack() as stack:
        procs = {n: ros2_run(ros2_ws, stack, n, logs / f'{n}.log') for n in NODES}
        missing = wait_for_nodes(graph, [f'{NS}/{n}' for n in NODES], START_DEADLINE, procs.values())
        if missing:
            dead = {n: p.returncode for n, p in procs.items() if p.poll() is not None}
            text = {n: (logs / f'{n}.log').read_text()[-2000:] for n in NODES}
            pytest.fail(f'not in the graph after {START_DEADLINE} s: {missing}; exited: {dead}; logs: {text}')
        yield procs
    for name, proc in procs.items():
        assert not group_alive(proc.pid), f'{name}: a process of its group is still running'


def retry(run, ok, timeout: float = 30.0):
    """run() until ok(result) or the deadline; the last result (discovery may answer too early)."""
    deadline = time.monotonic() + timeout
    while True:
        result = run()
        if ok(result) or time.monotonic() > deadline:
            return result


def param_get(ros2_ws, name: str) -> subprocess.CompletedProcess:
    return ros2_ws.run('param', 'get', '--no-daemon', '--timeout', '10', f'{NS}/controller_node', name)


def param_set(ros2_ws, name: str, value: str) -> subprocess.CompletedProcess:
    return ros2_ws.run('param', 'set', '--no-daemon', '--timeout', '10', f'{NS}/controller_node', name, value)


def service_response(proc: subprocess.CompletedProcess) -> tuple[bool, str]:
    """(success, message) of a std_srvs response printed by `ros2 service call`."""
    m = re.search(r"_Response\(success=(True|False), message='(.*)'\)", proc.stdout)
    assert proc.returncode == 0 and m, proc.stdout + proc.stderr
    return m.group(1) == 'True', m.group(2)


def test_pkg_executables_lists_the_three_nodes(ros2_ws):
    proc = ros2_ws.run('pkg', 'executables', 'dhc_ros')
    assert proc.returncode == 0, proc.stderr
    listed = {tuple(line.split()) for line in proc.stdout.splitlines()}
    assert {('dhc_ros', n) for n in NODES} <= listed, proc.stdout


def test_pkg_prefix_is_the_workspace_install(ros2_ws):
    proc = ros2_ws.run('pkg', 'prefix', 'dhc_ros')
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == ros2_ws.env['AMENT_PREFIX_PATH'].split(os.pathsep)[0]


@pytest.mark.slow
@pytest.mark.parametrize('node', list(NODES))
def test_ros2_run_starts_the_node_under_the_namespace(ros2_ws, robot1, node):
    assert robot1[node].poll() is None, f'ros2 run {node} exited {robot1[node].returncode}'
    proc = retry(lambda: ros2_ws.run('node', 'list', '--no-daemon'),
                 lambda p: f'{NS}/{node}' in p.stdout.split())
    assert f'{NS}/{node}' in proc.stdout.split(), proc.stdout + proc.stderr


@pytest.mark.slow
@pytest.mark.parametrize('value, reason', [
    ('0.5', 'Parameter c1 out of range'),  # wrong sign: c1 < 0 (Theorem 1)
    ('-500.0', 'Parameter c1 out of range'),  # below the table's -100
    ('fast', 'Wrong parameter type'),
])
def test_param_set_refuses_a_bad_c1_with_the_reason(ros2_ws, robot1, value, reason):
    proc = param_set(ros2_ws, 'c1', value)
    # ros2param prints the refusal and its reason on stderr, and exits 0 all the same.
    assert 'Setting parameter failed' in proc.stderr and reason in proc.stderr, proc.stdout + proc.stderr
    got = param_get(ros2_ws, 'c1')
    assert got.stdout.strip() == f'Double value is: {C1_IN_FILE}', got.stdout + got.stderr


@pytest.mark.slow
def test_param_set_applies_an_in_range_c1(ros2_ws, robot1):
    try:
        proc = param_set(ros2_ws, 'c1', '-0.25')
        assert proc.returncode == 0 and 'Set parameter successful' in proc.stdout, proc.stdout + proc.stderr
        got = param_get(ros2_ws, 'c1')
        assert got.returncode == 0 and got.stdout.strip() == 'Double value is: -0.25', got.stdout + got.stderr
    finally:
        param_set(ros2_ws, 'c1', str(C1_IN_FILE))


@pytest.mark.slow
def test_service_call_enable_succeeds(ros2_ws, robot1):
    proc = ros2_ws.run('service', 'call', f'{NS}/enable', 'std_srvs/srv/SetBool', '{data: true}', timeout=60)
    ok, message = service_response(proc)
    assert ok, message  # start_enabled: true in config/controller.yaml, so 'already enabled'


@pytest.mark.slow
def test_service_call_capture_goal_succeeds_with_the_simulator(ros2_ws, robot1):
    proc = ros2_ws.run('service', 'call', f'{NS}/capture_goal', 'std_srvs/srv/Trigger', timeout=60)
    ok, message = service_response(proc)
    assert ok and message.startswith('goal captured: 640x480'), message


@pytest.mark.slow
@pytest.mark.parametrize('how', ['sigint_to_group', 'sigterm_to_ros2_run_only'])
def test_ros2_run_is_stopped_with_its_node(ros2_ws, graph, tmp_path, how):
    """SIGINT to the group ends `ros2 run` and the node cleanly; SIGTERM to `ros2 run` alone
    leaves the node running (ros2run does not pass it on), and stop_process ends it too."""
    name = f'/robot2/controller_node_{how}'
    with ExitStack() as stack:
        proc = ros2_run(ros2_ws, stack, 'controller_node', tmp_path / 'run.log', '/robot2',
                        '-r', f'__node:=controller_node_{how}')
        assert not wait_for_nodes(graph, [name], START_DEADLINE, [proc]), (tmp_path / 'run.log').read_text()
        if how == 'sigint_to_group':
            assert stop_process(proc) == 0, (tmp_path / 'run.log').read_text()
        else:
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=10) == -signal.SIGTERM
            assert group_alive(proc.pid), 'the node was expected to outlive ros2 run'
            stop_process(proc)
        assert not group_alive(proc.pid)
    h, node = graph
    assert h.spin_until(lambda: name not in names_in_graph(node), 30.0), f'{name} still in the graph'


@pytest.mark.slow
def test_ros2_lifecycle_brings_the_managed_nodes_up_and_down(ros2_ws, graph, tmp_path):
    """`ros2 lifecycle` against nodes started with autostart false, as a lifecycle manager does."""
    ns = '/robot3'

    def lifecycle(*args):
        return ros2_ws.run('lifecycle', *args, timeout=60)

    def state(node):
        proc = retry(lambda: lifecycle('get', '--no-daemon', f'{ns}/{node}'), lambda p: p.returncode == 0)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        return proc.stdout.split()[0]

    with ExitStack() as stack:
        procs = []
        for n in ('controller_node', 'tracker_node'):
            out = stack.enter_context(open(tmp_path / f'{n}.log', 'w'))
            # After the shipped file, which says autostart: true.
            proc = ros2_ws.popen('run', 'dhc_ros', n, '--ros-args', '-r', f'__ns:={ns}', '--params-file',
                                 f'config/{NODES[n]}', '-p', 'autostart:=false', cwd=ROOT, stdout=out)
            stack.callback(stop_process, proc)
            procs.append(proc)
        names = [f'{ns}/controller_node', f'{ns}/tracker_node']
        missing = wait_for_nodes(graph, names, START_DEADLINE, procs)
        assert not missing, missing

        def transition(node, *names):
            for t in names:
                # Without the daemon each call discovers the node anew: retried while not found.
                proc = retry(lambda t=t: lifecycle('set', '--no-daemon', f'{ns}/{node}', t),
                             lambda p: 'Node not found' not in p.stderr)
                assert proc.returncode == 0 and 'Transitioning successful' in proc.stdout, (
                    t, proc.stdout + proc.stderr)

        assert state('controller_node') == state('tracker_node') == 'unconfigured'
        transition('controller_node', 'configure', 'activate', 'deactivate')
        assert state('controller_node') == 'inactive'
        transition('tracker_node', 'configure')
        # Inactive, the tracker refuses capture_goal with the reason.
        ok, message = service_response(ros2_ws.run('service', 'call', f'{ns}/capture_goal',
                                                   'std_srvs/srv/Trigger', timeout=60))
        assert not ok and 'inactive (lifecycle)' in message, message
        for p in procs:
            assert p.poll() is None, 'a node exited'
