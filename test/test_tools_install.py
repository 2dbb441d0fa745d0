"""The README's command that adds the tools' packages to a robot install works as written.

`python3 -m venv --system-site-packages ~/dhc-tools && ~/dhc-tools/bin/pip install -r
requirements-tools.txt`: here into a temporary venv (with this run's pins, as constraints.txt
gives them), then every module the tools import from those packages must import.
"""

import subprocess
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODULES = ('rosbags', 'matplotlib', 'psutil', 'tqdm', 'dask', 'distributed')


def test_readme_names_the_command():
    readme = (ROOT / 'README.md').read_text()
    assert 'python3 -m venv --system-site-packages ~/dhc-tools' in readme
    assert 'pip\ninstall -r src/dhc_ros/requirements-tools.txt' in readme or \
        'pip install -r src/dhc_ros/requirements-tools.txt' in readme


@pytest.mark.slow
def test_requirements_tools_installs_into_a_venv_and_its_modules_import(tmp_path):
    env_dir = tmp_path / 'dhc-tools'
    venv.create(env_dir, with_pip=True, system_site_packages=True)
    py = env_dir / 'bin' / 'python'
    pip = [str(py), '-m', 'pip', 'install', '--quiet', '-r', str(ROOT / 'requirements-tools.txt'),
           '-c', str(ROOT / 'constraints.txt')]
    proc = subprocess.run(pip, capture_output=True, text=True, timeout=600)
    if proc.returncode != 0 and ('NewConnectionError' in proc.stderr or 'Temporary failure' in proc.stderr):
        pytest.skip(f'no package index: {proc.stderr.strip().splitlines()[-1]}')
    assert proc.returncode == 0, proc.stderr[-2000:]
    check = subprocess.run([str(py), '-c', f'import {", ".join(MODULES)}'], capture_output=True, text=True,
                           timeout=120)
    assert check.returncode == 0, check.stderr


def test_every_tool_module_is_listed():
    from dhc_ros.cli.main import TOOL_PACKAGES

    assert set(TOOL_PACKAGES) == set(MODULES)
