"""processes: the process group of the node executables, and what may import it."""

import subprocess
import sys
import time
from pathlib import Path

import pytest

from dhc_ros.system.processes import NodeProcesses, _ros_value, executable, stop_child

NODES = Path(__file__).resolve().parents[2] / 'dhc_ros' / 'nodes'


def test_no_node_module_imports_the_process_group():
    modules = sorted(f'dhc_ros.nodes.{p.stem}' for p in NODES.glob('*.py') if p.stem != '__init__')
    code = (f'import sys\nfor m in {modules!r}:\n    __import__(m)\n'
            "print(sorted(m for m in sys.modules"
            " if m in ('dhc_ros.system.processes', 'dhc_ros.system.closed_loop')))")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip() == '[]', out.stdout


def test_parameter_overrides_are_spelled_as_ros_args():
    assert [_ros_value(v) for v in (True, False, 0.5, 3, [1.0, 2.0], 'x')] == [
        'true', 'false', '0.5', '3', '[1.0,2.0]', 'x']


def test_an_unknown_executable_is_refused_by_name():
    with pytest.raises(FileNotFoundError, match="'no_such_node_exe' not found"):
        executable('no_such_node_exe')


def test_stop_child_interrupts_a_child():
    proc = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(30)'])
    assert stop_child(proc, grace=10.0) != 0 and proc.poll() is not None


def test_node_processes_stop_every_process_on_exit(monkeypatch, tmp_path):
    fake = tmp_path / 'fake_node'  # ignores --ros-args, sleeps until it is stopped
    fake.write_text(f'#!{sys.executable}\nimport time\ntime.sleep(30)\n')
    fake.chmod(0o755)
    monkeypatch.setattr('dhc_ros.system.processes.executable', lambda name: fake)
    with NodeProcesses(log_dir=tmp_path / 'logs') as group:
        proc = group.start('fake', overrides={'rate': 30.0})
        assert group.alive('fake')
    assert proc.poll() is not None and not group.alive('fake')
    assert (tmp_path / 'logs' / 'fake.log').is_file()


def test_a_command_runs_in_place_of_the_executable_with_the_ros_args_after_it(tmp_path):
    out = tmp_path / 'argv.txt'
    script = f'import sys, time; open({str(out)!r}, "w").write(" ".join(sys.argv[1:])); time.sleep(30)'
    with NodeProcesses() as group:
        proc = group.start('relay', overrides={'image_transport': 'raw'},
                           command=[sys.executable, '-c', script, 'tracker'])
        deadline = time.monotonic() + 10.0
        while not (out.is_file() and out.read_text()) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
    assert out.read_text() == 'tracker --ros-args -p image_transport:=raw'
    assert proc.poll() is not None
