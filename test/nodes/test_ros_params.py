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
