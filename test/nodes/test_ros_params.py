"""ros_params: a node started with a parameter no dhc_ros node declares says so, naming the nearest."""

import subprocess
import sys
from pathlib import Path

import pytest

VENV_BIN = Path(sys.executable).parent


@pytest.mark.parametrize('how', [['-p', 'c_1:=-0.3'], 'file'])
def test_a_misspelt_parameter_is_warned_of_at_start(how, tmp_path):
    args = how
    if how == 'file':
        (tmp_path / 'p.yaml').write_text('/**:\n  ros__parameters:\n    c_1: -0.3\n    camera_rate: 30.0\n')
        args = ['--params-file', str(tmp_path / 'p.yaml')]
    # The warnings come before the declarations: a refused value of a real parameter then
    # stops the node right after them, so the test needs no deadline on a running node.
    proc = subprocess.run([str(VENV_BIN / 'controller_node'), '--ros-args', *args, '-p', 'c2:=0.5'],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0  # c2 > 0 is refused at start: the node stops after its checks
    out = proc.stdout + proc.stderr
    assert "unknown parameter 'c_1'" in out and 'did you mean c1' in out, out
    assert 'camera_rate' not in out.split("unknown parameter")[-1]


def test_the_executor_is_the_events_executor_unless_asked_otherwise():
    from dhc_ros.nodes.ros_params import EXECUTOR_ENV, executor_choice

    assert executor_choice({}) == 'events' and executor_choice({EXECUTOR_ENV: ''}) == 'events'
    assert executor_choice({EXECUTOR_ENV: 'single'}) == 'single'
    with pytest.raises(ValueError, match="DHC_ROS_EXECUTOR='threads': expected events or single"):
        executor_choice({EXECUTOR_ENV: 'threads'})


def test_a_bad_executor_choice_stops_the_node_naming_it():
    import os

    env = dict(os.environ, DHC_ROS_EXECUTOR='multi')
    proc = subprocess.run([str(VENV_BIN / 'controller_node')], capture_output=True, text=True, timeout=60,
                          env=env)
    assert proc.returncode == 1
    assert "controller_node: cannot start: DHC_ROS_EXECUTOR='multi': expected events or single" in proc.stderr


@pytest.mark.parametrize('choice', ['events', 'single'])
def test_a_node_runs_and_stops_on_sigterm_with_either_executor(choice):
    """Started as a user starts it, the node answers `enable` and stops cleanly on SIGTERM."""
    import os
    import signal

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import SetBool

    env = dict(os.environ, DHC_ROS_EXECUTOR=choice)
    proc = subprocess.Popen([str(VENV_BIN / 'controller_node'), '--ros-args', '-r', '__node:=exec_probe'],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node('exec_client', context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        client = node.create_client(SetBool, 'enable')
        assert client.wait_for_service(timeout_sec=30.0), 'enable service never appeared'
        future = client.call_async(SetBool.Request(data=True))
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.done() and future.result().success, future.result()
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
