"""`dhc`: a missing tool package is named with how to add it; a closed pipe is no error."""

import os
import subprocess
import sys

import pytest

from dhc_ros.cli.main import TOOL_PACKAGES

# The module made unimportable, as on a robot installed with rosdep alone.
BLOCK = ('import sys; sys.modules[{module!r}] = None; '
         'from dhc_ros.cli.main import main; sys.exit(main({argv!r}))')


@pytest.mark.parametrize('module, argv', [
    ('rosbags', ['bag', 'info', '/nonexistent.mcap']),
    ('distributed', ['experiments', 'alpha', '--runs', '1', '--scheduler', 'local:1',
                     '--out', '/nonexistent/x']),
])
def test_a_missing_tool_package_is_one_line_naming_it_and_the_command(module, argv, tmp_path):
    proc = subprocess.run([sys.executable, '-c', BLOCK.format(module=module, argv=argv)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert f'the Python package {TOOL_PACKAGES[module]}' in lines[0]
    assert 'pip install -r' in lines[0] and 'requirements-tools.txt' in lines[0]


def test_every_tool_package_is_in_requirements_tools():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / 'requirements-tools.txt').read_text()
    assert all(f'\n{pkg}==' in text for pkg in TOOL_PACKAGES.values())


def test_a_reader_that_went_away_is_no_error_and_no_traceback(tmp_path):
    """`dhc ... | head`: stdout's reader closes early; dhc exits as a SIGPIPE'd process, quietly."""
    read, write = os.pipe()
    os.close(read)  # the reader is gone before dhc writes a line
    try:
        proc = subprocess.run([sys.executable, '-c', 'import sys; from dhc_ros.cli.main import main; '
                               "sys.exit(main(['demo', '--law-only', '--t-max', '1']))"],
                              stdout=write, stderr=subprocess.PIPE, text=True, cwd=tmp_path, timeout=120)
    finally:
        os.close(write)
    assert proc.returncode == 128 + 13, proc.stderr
    assert 'Traceback' not in proc.stderr and 'error' not in proc.stderr.lower(), proc.stderr
