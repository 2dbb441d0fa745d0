"""Robots under namespaces on one DDS domain: each reaches its own goal, with no crosstalk.

The slow tests run two robots (6 node processes) with c1 = c2 = -1, as test_closed_loop.py.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.fleet_layout import fleet_layout
from dhc_ros.core.paper import L_E
from dhc_ros.params import presets
from dhc_ros.system.closed_loop import ClosedLoop, LoopOptions, check_namespace
from dhc_ros.system.fleet import Fleet, fleet_namespaces, fleet_options
from dhc_ros.system.processes import NodeProcesses

FAST = {'c1': -1.0, 'c2': -1.0}
# Every node's, in the root namespace; /diagnostics is absolute by design (diagnostic_aggregator
# reads it there for every robot; each status names its node: /robot1/tracker_node, ...).
ROS_TOPICS = {'/parameter_events', '/rosout', '/diagnostics'}


# --- fast: options, names and argument checks ------------------------------------------------
def test_fleet_options_give_each_robot_its_namespace_task_seed_and_goal_plane():
    base = LoopOptions(t_max=30.0, controller=dict(FAST), sim={'noise_std': 2.0})
    robots = fleet_options(base, 3)
    layout = fleet_layout(3)
    assert [o.namespace for o in robots] == ['/robot1', '/robot2', '/robot3'] == fleet_namespaces(3)
    for k, (o, sc) in enumerate(zip(robots, layout, strict=True)):
        assert o.sim['start_pose'] == list(sc.start) and o.sim['goal_pose'] == list(sc.goal)
        assert o.sim['seed'] == k and o.sim['noise_std'] == 2.0 and o.t_max == 30.0
        n, d = sc.goal_normal()
        assert o.controller['n'] == pytest.approx(list(n)) and o.controller['d'] == pytest.approx(d)
        assert o.controller['c1'] == -1.0
    assert base.namespace == '' and 'start_pose' not in base.sim  # base is not changed


def test_fleet_options_with_a_mount_give_the_level_goal_cameras_plane():
    robots = fleet_options(LoopOptions(controller={'camera_mount': presets.REALISTIC_MOUNT},
                                       sim={'camera_mount': presets.REALISTIC_MOUNT}), 2)
    # Robot 1 has the paper's goal: the --realistic preset's own n and d.
    assert robots[0].controller['n'] == pytest.approx(presets.REALISTIC['controller']['n'], abs=1e-12)
    assert robots[0].controller['d'] == pytest.approx(presets.REALISTIC['controller']['d'], abs=1e-12)
    n, d = fleet_layout(2)[1].goal_normal(CameraMount.from_sequence(presets.REALISTIC_MOUNT))
    assert robots[1].controller['d'] == pytest.approx(d)
    assert robots[1].controller['n'] == pytest.approx(list(n))


@pytest.mark.parametrize('base, match', [
    (LoopOptions(sim={'start_pose': [0.0, 0.0, 0.0]}), 'sim start_pose'),
    (LoopOptions(sim={'goal_pose': [0.0, 0.0, 0.0]}), 'sim goal_pose'),
    (LoopOptions(namespace='/a'), 'namespace')])
def test_fleet_options_refuse_what_the_layout_sets(base, match):
    with pytest.raises(ValueError, match=match):
        fleet_options(base, 2)


@pytest.mark.parametrize('ns', ['robot1', '/1robot', '/robot 1', '/robot1/', '/robot-1', 7])
def test_invalid_namespaces_are_refused_before_anything_starts(ns):
    with pytest.raises(ValueError, match='namespace'):
        check_namespace(ns)
    with pytest.raises(ValueError, match='namespace'):
        ClosedLoop(LoopOptions(namespace=ns))
    with pytest.raises(ValueError, match='namespace'):
        Fleet([LoopOptions(namespace='/ok'), LoopOptions(namespace=ns)])


def test_valid_namespaces_and_the_root():
    assert check_namespace('') == check_namespace('/') == ''
    assert check_namespace('/fleet/robot_1') == '/fleet/robot_1'


@pytest.mark.parametrize('a, b', [('/robot1', '/robot1'), ('', '/')])
def test_two_robots_in_one_namespace_are_refused(a, b):
    with pytest.raises(ValueError, match='share the namespace'):
        Fleet([LoopOptions(namespace=a), LoopOptions(namespace=b)])
    with pytest.raises(ValueError, match='at least one robot'):
        Fleet([])


def test_node_processes_put_a_namespace_in_the_ros_arguments(tmp_path, monkeypatch):
    seen = []

    class FakePopen:
        def __init__(self, argv, **kwargs):
            seen.append(argv)

        def poll(self):
            return 0

    monkeypatch.setattr(subprocess, 'Popen', FakePopen)
    procs = NodeProcesses(log_dir=None)
    procs.start('sim_node', ['f.yaml'], {'seed': 1}, namespace='/robot2')
    procs.start('tracker_node', ['g.yaml'])
    assert seen[0][1:] == ['--ros-args', '--params-file', 'f.yaml', '-p', 'seed:=1', '-r', '__ns:=/robot2']
    assert seen[1][1:] == ['--ros-args', '--params-file', 'g.yaml']  # no namespace: as before


# --- slow: two robots through DDS --------------------------------------------------------------
def graph_by_topic(node) -> dict[str, dict[str, set]]:
    """Topic -> {'pub': {(ns, name)}, 'sub': {(ns, name)}} of everything on the domain."""
    out = {}
    for name, _types in node.get_topic_names_and_types():
        ends = (('pub', node.get_publishers_info_by_topic(name)),
                ('sub', node.get_subscriptions_info_by_topic(name)))
        out[name] = {kind: {(i.node_namespace, i.node_name) for i in infos} for kind, infos in ends}
    return out


@pytest.mark.slow
def test_two_robots_reach_their_own_goals_with_no_crosstalk(tmp_path):
    robots = fleet_options(LoopOptions(t_max=60.0, controller=dict(FAST)), 2)
    with Fleet(robots, log_dir=tmp_path) as fleet:
        assert fleet.spin_until(lambda: all(lp.monitor.rec.goal for lp in fleet.loops), 20.0)
        fleet.restart()  # each sim_node's reset service, under its namespace
        reached = fleet.run_to_goal()
        summary = fleet.summary()
        graph = graph_by_topic(fleet.loops[0].monitor)
        nodes = set(fleet.loops[0].monitor.get_node_names_and_namespaces())
    assert reached, summary
    goals = [tuple(o.sim['goal_pose']) for o in robots]
    assert np.hypot(goals[0][0] - goals[1][0], goals[0][1] - goals[1][1]) > 1.0
    for o, loop, entry in zip(robots, fleet.loops, summary['robots'], strict=True):
        rec = loop.monitor.rec
        # Ground truth from the robot's own odom and goal_pose: its own start and goal (the
        # starts are 1.5 m apart; the record begins a few odom periods after the resets).
        assert rec.goal == pytest.approx(tuple(o.sim['goal_pose']), abs=1e-9)
        assert np.allclose(rec.poses[0][1:], o.sim['start_pose'], atol=0.25), rec.poses[0]
        assert loop.t_reset is not None and loop.t_reset <= rec.poses[0][0]  # the reset came first
        assert entry['reached'] and entry['final_distance'] < L_E and entry['namespace'] == o.namespace
        assert entry['dead_processes'] == [] and all(c == 0 for c in loop.exit_codes.values())
    # The graph: each robot's nodes under its namespace, and every topic's publishers and
    # subscribers of one robot only.
    for ns in ('/robot1', '/robot2'):
        names = ('sim_node', 'tracker_node', 'controller_node', 'run_monitor')
        assert {(name, ns) for name in names} <= nodes
        assert graph[f'{ns}/cmd_vel'] == {'pub': {(ns, 'controller_node')},
                                         'sub': {(ns, 'sim_node'), (ns, 'run_monitor')}}
        assert graph[f'{ns}/homography']['pub'] == {(ns, 'tracker_node')}
        assert graph[f'{ns}/homography']['sub'] == {(ns, 'controller_node')}
        assert graph[f'{ns}/camera/image_raw']['pub'] == {(ns, 'sim_node')}
        assert (ns, 'tracker_node') in graph[f'{ns}/camera/image_raw']['sub']
    assert {ns for _, ns in nodes} == {'/robot1', '/robot2'}
    for topic, ends in graph.items():
        if topic in ROS_TOPICS:
            continue
        owner = '/' + topic.split('/')[1]
        assert owner in ('/robot1', '/robot2'), topic  # no /cmd_vel, /homography, ...
        assert {ns for ns, _ in ends['pub'] | ends['sub']} == {owner}, (topic, ends)


@pytest.mark.slow
def test_demo_with_two_robots_writes_one_entry_and_one_bag_namespace_per_robot(tmp_path):
    exe = Path(sys.executable).parent / 'dhc'
    proc = subprocess.run([str(exe), 'demo', '--robots', '2', '--c1', '-1', '--c2', '-1', '--t-max', '60',
                           '--out', str(tmp_path)], capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    run = next(tmp_path.iterdir())
    summary = json.loads((run / 'summary.json').read_text())
    assert summary['reached'] and [r['namespace'] for r in summary['robots']] == ['/robot1', '/robot2']
    for r in summary['robots']:
        assert r['reached'] and r['final_distance'] < L_E and all(c == 0 for c in r['exit_codes'].values())
    assert summary['robots'][0]['goal'] != summary['robots'][1]['goal']
    counts = summary['bag']['messages']
    for ns, r in zip(('/robot1', '/robot2'), summary['robots'], strict=True):
        for topic in ('cmd_vel', 'homography', 'odom', 'camera/image_raw'):
            assert counts.get(f'{ns}/{topic}', 0) > 0, (ns, topic, counts)
        assert abs(counts[f'{ns}/odom'] - r['odom_messages']) <= 2, (counts, r['odom_messages'])
    assert not any(t.startswith('/cmd_vel') or t == '/odom' for t in counts)
    assert (run / 'fig5.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert (run / 'logs' / 'robot2' / 'sim_node.log').is_file()
    assert proc.stdout.count('GOAL REACHED') == 2


@pytest.mark.slow
def test_demo_with_two_robots_interrupted_leaves_no_process_behind(tmp_path):
    import signal
    import time

    import psutil

    exe = Path(sys.executable).parent / 'dhc'
    proc = subprocess.Popen([str(exe), 'demo', '--robots', '2', '--out', str(tmp_path), '--no-bag'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 30.0
        kids = []
        while time.monotonic() < deadline and len(kids) < 6:
            time.sleep(0.5)
            kids = psutil.Process(proc.pid).children(recursive=True)
        assert len(kids) >= 6
        time.sleep(3.0)  # nodes up and talking
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, out[-2000:]
    _gone, alive = psutil.wait_procs(kids, timeout=5)
    assert not alive, [p.cmdline() for p in alive]
    summary = json.loads(next(tmp_path.iterdir()).joinpath('summary.json').read_text())
    assert summary['interrupted'] and not summary['reached'] and len(summary['robots']) == 2
