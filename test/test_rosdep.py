"""`rosdep install` works for package.xml: every key resolves for jazzy on ubuntu:noble, without pip.

The real rosdep (from PyPI, in a virtual environment of its own, cached between runs) resolves
the keys offline against the rosdistro snapshot in ../shared/rosdistro (its README). Skipped,
with the reason, when the snapshot or rosdep cannot be had.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROSDEP = 'rosdep==0.27.0'
SNAPSHOT = Path(os.environ.get('DHC_ROSDISTRO_SNAPSHOT', ROOT.parent / 'shared' / 'rosdistro'))
CACHE = Path(os.environ.get('XDG_CACHE_HOME', Path.home() / '.cache')) / 'dhc_ros'


def _rosdep_venv() -> Path:
    """bin/ of a venv with rosdep, made once (under a lock: parallel pytest runs share it)."""
    env_dir = CACHE / ROSDEP.replace('==', '-')
    done = env_dir / '.installed'  # written last: a half-made venv is made again
    CACHE.mkdir(parents=True, exist_ok=True)
    with open(CACHE / f'{env_dir.name}.lock', 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            shutil.rmtree(env_dir, ignore_errors=True)
            venv.create(env_dir, with_pip=True)
            pip = [str(env_dir / 'bin' / 'python'), '-m', 'pip', 'install', '--quiet', ROSDEP]
            proc = subprocess.run(pip, capture_output=True, text=True, timeout=300)
            if proc.returncode != 0:
                shutil.rmtree(env_dir, ignore_errors=True)
                pytest.skip(f'cannot install {ROSDEP} from PyPI: {proc.stderr.strip()[-300:]}')
            done.touch()
    return env_dir / 'bin'


@pytest.fixture(scope='module')
def rosdep(tmp_path_factory):
    """A function running rosdep against the snapshot: rosdep(*args) -> CompletedProcess."""
    if not (SNAPSHOT / 'index-v4.yaml').is_file():
        pytest.skip(f'no rosdistro snapshot at {SNAPSHOT} (set DHC_ROSDISTRO_SNAPSHOT)')
    bindir = _rosdep_venv()
    home = tmp_path_factory.mktemp('rosdep')
    sources = home / 'sources.list.d'
    sources.mkdir()
    snap = SNAPSHOT.resolve()
    (sources / '20-default.list').write_text(
        f'yaml file://{snap}/rosdep/base.yaml\nyaml file://{snap}/rosdep/python.yaml\n')
    env = {**os.environ, 'ROSDEP_SOURCE_PATH': str(sources), 'ROSDISTRO_INDEX_URL': f'file://{snap}/index-v4.yaml',
           'ROS_HOME': str(home / 'ros')}

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([str(bindir / 'rosdep'), *args], env=env, capture_output=True, text=True,
                              timeout=300)

    update = run('update', '--rosdistro', 'jazzy')
    assert update.returncode == 0, update.stdout + update.stderr
    return run


def package_keys() -> list[str]:
    import xml.etree.ElementTree as ET

    root = ET.parse(ROOT / 'package.xml').getroot()
    kinds = ('depend', 'build_depend', 'exec_depend', 'test_depend', 'build_export_depend')
    return sorted({e.text.strip() for k in kinds for e in root.findall(k)})


def test_rosdep_lists_the_keys_of_package_xml(rosdep):
    proc = rosdep('keys', '--from-paths', str(ROOT), '--ignore-src', '--rosdistro', 'jazzy')
    assert proc.returncode == 0, proc.stderr
    assert set(proc.stdout.split()) == set(package_keys())


def test_every_key_resolves_for_jazzy_on_noble_and_none_with_pip(rosdep):
    unresolved, by_pip = {}, []
    for key in package_keys():
        proc = rosdep('resolve', key, '--rosdistro', 'jazzy', '--os', 'ubuntu:noble')
        if proc.returncode != 0:
            unresolved[key] = (proc.stderr or proc.stdout).strip().splitlines()[-1:]
        elif '#pip' in proc.stdout.split():
            by_pip.append(key)
    assert not unresolved, f'rosdep cannot resolve: {unresolved}'
    assert not by_pip, f'keys installed with pip (fail under PEP 668 on Noble): {by_pip}'


def test_rosdep_check_finds_no_unresolvable_key(rosdep):
    # What a user runs first; on this Debian machine the apt packages are not installed, so the
    # check may say so, but it must not fail to resolve a key.
    proc = rosdep('check', '--from-paths', str(ROOT), '--ignore-src', '--rosdistro', 'jazzy',
                  '--os', 'ubuntu:noble')
    out = proc.stdout + proc.stderr
    assert 'could not have their rosdep keys resolved' not in out, out
    assert 'Cannot locate rosdep definition' not in out, out


