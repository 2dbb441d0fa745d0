"""The robot and its companion computer as two hosts on one link, and a network outside.

A common set-up runs the camera and the base on the robot (here sim_node) and the vision on a
companion computer or laptop (tracker_node, controller_node), joined by a cable. This module
builds that set-up from network namespaces (netns.TestHosts: "robot", "companion", and
"outside", a third host on another link of the robot, standing for any other network the robot
is attached to), with the Fast DDS profile of system/link_profile.link_profile on robot and companion, and
runs two scenarios:

- `run_over_link`: the closed loop across the link. It measures the rate at which colour
  images reach the tracker, cuts the link for a while mid-path (the robot's end goes down),
  measures how soon the base stands still and whether it moves during the cut, then restores
  the link and runs on to the goal.
- `run_outside_attack`: sim_node and controller_node on the robot; a process on "outside"
  publishes `cmd_vel` and `homography` for a while; the base must not move. With
  `robot_profile=False` the robot runs DDS as it comes (every interface), the control case in
  which the same publisher does move it.

Each scenario's observer (a RunMonitor, like `dhc demo`'s) must be a process of the robot, so
the scenario runs in a child process started on the robot's namespace (`python -m
dhc_ros.harness.two_hosts SPEC`), which writes its figures as JSON; the parent makes and removes the
namespaces. Used by `dhc bench link` and test/test_two_hosts.py.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dhc_ros.harness.netns import Link, TestHosts, set_link_state
from dhc_ros.system.link_profile import link_firewall, link_profile
from dhc_ros.system.processes import stop_group

__all__ = ['run_outside_attack', 'run_over_link']

# The DDS of a host with a profile: the profile alone decides discovery and transports
# (ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT leaves Fast DDS's configuration to the XML).
PROFILE_DISCOVERY = 'SYSTEM_DEFAULT'
# What a host without a profile runs: Jazzy's default discovery, every interface.
DEFAULT_DISCOVERY = 'SUBNET'
# The loop's gains and camera: twice the default gains, as the closed-loop tests; colour
# images (bgr8, 900 KiB each at 640x480) so that the link carries what a colour camera sends.
FAST = {'c1': -1.0, 'c2': -1.0}
COLOUR = {'encoding': 'bgr8'}
# The outside publisher: a command and a homography of a pose 1 m from the goal, which the
# controller would turn into motion.
ATTACK_TWIST = (0.3, 0.0, 0.2)


def _profiles(hosts: TestHosts, links: dict[str, Link], folder: Path) -> dict[str, str]:
    """Write the link profile of robot and companion; paths by host."""
    link = links['companion']
    paths = {}
    for host, peer in (('robot', 'companion'), ('companion', 'robot')):
        path = folder / f'{host}.xml'
        path.write_text(link_profile(link.address(host), [link.address(peer)]))
        paths[host] = str(path)
    return paths


def _load_firewall(hosts: TestHosts, host: str, link: Link, folder: Path) -> None:
    """Load link_firewall for host's end of link on that host (nft)."""
    rules = folder / f'{host}.nft'
    rules.write_text(link_firewall(link.address(host), link.interface(host)))
    done = subprocess.run(hosts.exec_prefix(host) + ['nft', '-f', str(rules)], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f'nft -f {rules} failed on {host}: {done.stderr.strip()}')


def _run_child(hosts: TestHosts, spec: dict, folder: Path, timeout: float) -> dict:
    """Run the scenario of spec on the robot; its JSON result."""
    spec_path, out_path = folder / 'spec.json', folder / 'result.json'
    spec = dict(spec, out=str(out_path), prefix={h: hosts.exec_prefix(h) for h in hosts.names})
    spec_path.write_text(json.dumps(spec))
    log = open(folder / 'scenario.log', 'w')
    argv = hosts.exec_prefix('robot') + [sys.executable, '-m', 'dhc_ros.harness.two_hosts', str(spec_path)]
    proc = subprocess.Popen(argv,
                            stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        proc.wait(timeout=timeout)
    except BaseException:
        # SIGINT first: the child's ClosedLoop then stops the nodes it started.
        stop_group(proc, grace=15.0)
        raise
    finally:
        log.close()
    if proc.returncode != 0 or not out_path.exists():
        tail = (folder / 'scenario.log').read_text()[-3000:]
        raise RuntimeError(f'the scenario on the robot failed (exit {proc.returncode}):\n{tail}')
    return json.loads(out_path.read_text())


def run_over_link(cut_s: float = 5.0, t_max: float = 90.0, log_dir: str | os.PathLike | None = None,
                  sim: dict | None = None, firewall: bool = True) -> dict:
    """The closed loop with sim_node on the robot and tracker + controller on the companion.

    Both hosts run the link profile; firewall: both load link_firewall too (nft).
    Returns the figures (see `_loop_scenario`).
    """
    with TestHosts(['robot', 'companion']) as hosts, tempfile.TemporaryDirectory(prefix='dhc-link-') as tmp:
        folder = Path(log_dir) if log_dir else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        links = {'companion': hosts.link('robot', 'companion')}
        if firewall:
            for host in ('robot', 'companion'):
                _load_firewall(hosts, host, links['companion'], folder)
        spec = {'scenario': 'loop', 'firewall': firewall, 'cut_s': cut_s, 't_max': t_max,
                'profiles': _profiles(hosts, links, folder),
                'robot_netns': hosts.netns('robot'), 'robot_if': links['companion'].a_if,
                'sim': {**COLOUR, **(sim or {})}, 'log_dir': str(folder / 'logs')}
        return _run_child(hosts, spec, folder, timeout=t_max + cut_s + 120.0)


def run_outside_attack(robot_profile: bool = True, attack_s: float = 4.0,
                       log_dir: str | os.PathLike | None = None, routed: bool = False,
                       firewall: bool = False) -> dict:
    """sim_node and controller_node on the robot; `cmd_vel` and `homography` from outside.

    robot_profile: the robot runs the link profile (else DDS as it comes). routed: the outside
    host sends to the robot's address on the link, routed through the robot's outside address
    (else to that outside address). firewall: the robot loads link_firewall (nft).

    Returns how far the base moved while the outside publisher ran, what the controller
    received, and how many subscribers the outside publisher matched.
    """
    with TestHosts(['robot', 'companion', 'outside']) as hosts, \
            tempfile.TemporaryDirectory(prefix='dhc-link-') as tmp:
        folder = Path(log_dir) if log_dir else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        links = {'companion': hosts.link('robot', 'companion'), 'outside': hosts.link('robot', 'outside')}
        target = links['outside'].a_addr
        if routed:
            # The outside host routes the link's subnet through the robot and aims at the
            # robot's address on the link: Linux accepts a packet for any of its addresses on
            # any interface, so only a firewall stops this one (docs/two-hosts.md).
            subprocess.run(['ip', '-n', hosts.netns('outside'), 'route', 'add',
                            f'{links["companion"].a_addr}/32', 'via', links['outside'].a_addr], check=True)
            target = links['companion'].a_addr
        if firewall:
            _load_firewall(hosts, 'robot', links['companion'], folder)
        spec = {'scenario': 'attack', 'attack_s': attack_s, 'robot_profile': robot_profile,
                'routed': routed, 'firewall': firewall,
                'profiles': _profiles(hosts, links, folder), 'log_dir': str(folder / 'logs'),
                # The outside publisher tries both discovery paths: multicast on its link and
                # unicast to the robot's address there.
                'robot_outside_address': target}
        return _run_child(hosts, spec, folder, timeout=attack_s + 90.0)


# --- on the robot (the child process) ---------------------------------------------------------

def _dds(profile: str | None) -> dict:
    if profile is None:
        return {'ROS_AUTOMATIC_DISCOVERY_RANGE': DEFAULT_DISCOVERY, 'FASTRTPS_DEFAULT_PROFILES_FILE': ''}
    return {'ROS_AUTOMATIC_DISCOVERY_RANGE': PROFILE_DISCOVERY, 'FASTRTPS_DEFAULT_PROFILES_FILE': profile}


def _sim_setting(name: str, overrides: dict):
    """What sim_node runs with: an override, else config/sim.yaml, else its declared default."""
    from dhc_ros.params.files import load_parameter_files, overrides_for
    from dhc_ros.params.package_files import config_file
    from dhc_ros.params.sim_params import TABLE

    if name in overrides:
        return overrides[name]
    return overrides_for('/sim_node', load_parameter_files([config_file('sim.yaml')])).get(
        name, TABLE[name].default)


def _tracker_counts(loop) -> tuple[float, int, int] | None:
    tr = loop.monitor.rec.tracker
    try:
        return loop.monitor.now(), int(tr['frames']), int(tr['skipped'])
    except (KeyError, ValueError):
        return None


def _loop_scenario(spec: dict) -> dict:
    """Figures of the loop across the link (in the robot's namespace).

    image_rate_hz: images that reached the tracker per second (processed + skipped, from its
    status) over 3 s of tracking; stop_after_cut_s: from the cut to the last odometry pose that
    differs from the one before (the base standing still); moved_while_cut_m: how far the base
    went from cmd_timeout after the cut to the end of the cut; resumed_after_s: from the link's
    return to the first non-zero command; reached, time_s: the goal, over the whole run.
    """
    import numpy as np

    from dhc_ros.system.closed_loop import ClosedLoop, LoopOptions, Placement

    profiles, prefix = spec['profiles'], spec['prefix']
    companion = Placement(tuple(prefix['companion']), _dds(profiles['companion']))
    opts = LoopOptions(t_max=spec['t_max'], sim=spec['sim'], controller=dict(FAST))
    cmd_timeout = _sim_setting('cmd_timeout', spec['sim'])
    out: dict = {'camera_rate_hz': _sim_setting('camera_rate', spec['sim']),
                 'encoding': _sim_setting('encoding', spec['sim']), 'cmd_timeout_s': cmd_timeout,
                 'cut_s': spec['cut_s'], 'firewall': spec['firewall']}
    with ClosedLoop(opts, log_dir=spec['log_dir'], dds_env=_dds(profiles['robot']),
                    placement={'tracker_node': companion, 'controller_node': companion}) as loop:
        if not loop.spin_until(lambda: loop.monitor.rec.tracker.get('state') == 'tracking', 60.0):
            raise RuntimeError(f'the tracker across the link never tracked: {loop.monitor.rec.tracker}')
        loop.restart()
        t0 = time.monotonic()
        loop.spin(1.0)
        first = _tracker_counts(loop)
        loop.spin(3.0)
        last = _tracker_counts(loop)
        if first is None or last is None or last[0] <= first[0]:
            raise RuntimeError(f'no tracker status across the link: {loop.monitor.rec.tracker}')
        dt = last[0] - first[0]
        out['image_rate_hz'] = round(((last[1] - first[1]) + (last[2] - first[2])) / dt, 2)
        out['processed_rate_hz'] = round((last[1] - first[1]) / dt, 2)
        start_distance = loop.monitor.distance()
        # Cut halfway, while the base is at full speed.
        if not loop.spin_until(lambda: loop.monitor.distance() < 0.5 * start_distance, spec['t_max']):
            raise RuntimeError('the vehicle did not get halfway to the goal')
        t_cut = loop.monitor.now()
        set_link_state(spec['robot_netns'], spec['robot_if'], up=False)
        try:
            loop.spin(spec['cut_s'])
        finally:
            set_link_state(spec['robot_netns'], spec['robot_if'], up=True)
        t_back = loop.monitor.now()
        poses = [p for p in loop.monitor.rec.poses if t_cut <= p[0] <= t_back]
        moving = [p1[0] for p0, p1 in zip(poses, poses[1:], strict=False)
                  if math.dist(p0[1:3], p1[1:3]) > 1e-9 or abs(p1[3] - p0[3]) > 1e-9]
        out['stop_after_cut_s'] = round((moving[-1] if moving else t_cut) - t_cut, 3)
        still = [p for p in poses if p[0] >= t_cut + cmd_timeout + 0.1]
        out['moved_while_cut_m'] = (float(max(math.dist(p[1:3], still[0][1:3]) for p in still))
                                    if still else None)
        out['odom_during_cut'] = len(poses)
        reached = loop.run_to_goal()
        resumed = [tc for tc, *u in loop.monitor.rec.cmds if tc > t_back and any(u)]
        out['resumed_after_s'] = round(resumed[0] - t_back, 3) if resumed else None
        out['reached'] = bool(reached)
        out['time_s'] = round(time.monotonic() - t0, 2)
        err = loop.monitor.error()
        out['final_error'] = None if err is None else [float(v) for v in np.round(err, 4)]
        out['tracker_status'] = loop.monitor.rec.tracker
        out['controller_status'] = loop.monitor.rec.controller
        out['dead_processes'] = loop.dead()
    return out


def _attack_scenario(spec: dict) -> dict:
    """How far the outside publisher moved the base (in the robot's namespace)."""
    from dhc_ros.params.package_files import config_file
    from dhc_ros.system.closed_loop import DdsSession
    from dhc_ros.system.processes import NodeProcesses, stop_child
    from dhc_ros.system.run_monitor import RunMonitor

    out: dict = {k: spec[k] for k in ('robot_profile', 'routed', 'firewall', 'attack_s')}
    attacker = None
    monitor = None
    session = DdsSession(_dds(spec['profiles']['robot'] if spec['robot_profile'] else None))
    with session, NodeProcesses(session.env, spec['log_dir']) as procs:
        try:
            monitor = RunMonitor(context=session.context)
            session.executor.add_node(monitor)
            procs.start('sim_node', [config_file('sim.yaml')])
            procs.start('controller_node', [config_file('controller.yaml')])
            if not session.spin_until(lambda: bool(monitor.rec.poses and monitor.rec.controller), 30.0):
                raise RuntimeError('no odometry or controller status on the robot')
            session.spin(1.0)
            before = monitor.rec.poses[-1]
            received0 = int(monitor.rec.controller.get('received', 0))
            attacker_env = dict(session.env, **_dds(None), ROS_STATIC_PEERS=spec['robot_outside_address'])
            result_path = Path(spec['out']).with_name('attacker.json')
            attacker = subprocess.Popen(
                spec['prefix']['outside'] + [sys.executable, '-m', 'dhc_ros.harness.two_hosts',
                                              '--outside-publisher', str(spec['attack_s']),
                                              str(result_path)],
                env=attacker_env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                stderr=subprocess.STDOUT)
            session.spin_until(lambda: attacker.poll() is not None, spec['attack_s'] + 30.0)
            session.spin(1.0)
            after = monitor.rec.poses[-1]
            out['moved_m'] = float(math.dist(before[1:3], after[1:3]))
            out['turned_rad'] = float(abs(after[3] - before[3]))
            out['homographies_received'] = int(monitor.rec.controller.get('received', 0)) - received0
            out['outside_publisher'] = json.loads(result_path.read_text()) if result_path.exists() else None
            out['dead_processes'] = [n for n in procs.procs if not procs.alive(n)]
        finally:
            if attacker is not None:
                stop_child(attacker)
            if monitor is not None:
                session.executor.remove_node(monitor)
                monitor.destroy_node()
    return out


def _outside_publisher(seconds: float, result: str) -> None:
    """Publish cmd_vel and homography for `seconds` (on the outside host); write what matched."""
    import numpy as np
    import rclpy
    from geometry_msgs.msg import Twist
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    from dhc_ros.core.homography import euclidean_homography
    from dhc_ros.core.scenario import paper_scenario
    from dhc_ros.msgs.homography_msg import homography_to_msg

    sc = paper_scenario()
    h = euclidean_homography(sc.goal, (sc.goal[0] - 1.0, sc.goal[1], sc.goal[2] + 0.2), sc.plane)
    rclpy.init()
    node = Node('outside_publisher')
    cmd = node.create_publisher(Twist, 'cmd_vel', 10)
    hom = node.create_publisher(Float64MultiArray, 'homography', 10)
    twist = Twist()
    twist.linear.x, twist.linear.y, twist.angular.z = ATTACK_TWIST
    sent, matched = 0, {'cmd_vel': 0, 'homography': 0}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        cmd.publish(twist)
        hom.publish(homography_to_msg(np.asarray(h)))
        sent += 1
        matched = {'cmd_vel': max(matched['cmd_vel'], cmd.get_subscription_count()),
                   'homography': max(matched['homography'], hom.get_subscription_count())}
        rclpy.spin_once(node, timeout_sec=0.05)
    Path(result).write_text(json.dumps({'sent': sent, 'matched_subscribers': matched}))
    node.destroy_node()
    rclpy.try_shutdown()


def main(argv: list[str]) -> int:
    """Child entry: `SPEC` (a scenario on the robot) or `--outside-publisher SECONDS RESULT`."""
    if argv[:1] == ['--outside-publisher']:
        _outside_publisher(float(argv[1]), argv[2])
        return 0
    spec = json.loads(Path(argv[0]).read_text())
    scenario = {'loop': _loop_scenario, 'attack': _attack_scenario}[spec['scenario']]
    result = scenario(spec)
    tmp = spec['out'] + '.tmp'
    Path(tmp).write_text(json.dumps(result, indent=2))
    os.replace(tmp, spec['out'])
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
