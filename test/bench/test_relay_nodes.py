"""relay_nodes: the messaging floor's two relays (their figures are checked in test_benches.test_loop)."""

import subprocess
import sys

import pytest

from dhc_ros.bench import relay_nodes


@pytest.mark.parametrize('argv', [['relay_nodes'], ['relay_nodes', 'planner']])
def test_a_missing_or_unknown_role_is_refused_with_the_usage(argv, capsys):
    assert relay_nodes.main(argv) == 2
    assert 'tracker|controller' in capsys.readouterr().err


def test_an_unknown_image_transport_is_refused_naming_it():
    proc = subprocess.run([sys.executable, '-m', 'dhc_ros.bench.relay_nodes', 'tracker', '--ros-args',
                           '-p', 'image_transport:=theora'], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    why = "tracker_relay: cannot start: image_transport must be raw or compressed, got 'theora'"
    assert why in proc.stderr
