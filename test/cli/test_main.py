"""`dhc`: a tool run without one of the tools' PyPI packages says which, and how to add them."""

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
