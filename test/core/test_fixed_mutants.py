"""The seeded bugs of issue 24 stay caught: each FIXED mutant of tools/mutation.py, applied to a copy of
its module, makes that module's quick tests fail.

`make mutation` (tools/mutation.py) runs every mutant of the control and vision core against the
module's whole tests; this is its fast guard in `make test` for the four bugs that once slipped
through: the yaw-rate command taking c1 instead of c2, keep_direction scaling a small command up to
the limit, c1 = 0 accepted, and a tied positive-depth vote flipping the sign of H.
"""

import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location('dhc_mutation_tool', ROOT / 'tools' / 'mutation.py')
mutation = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = mutation  # its dataclasses look their module up there
_spec.loader.exec_module(mutation)
SOURCES = {t.name: t.source for t in mutation.TARGETS}
KEYS = [fx['key'] for fx in mutation.FIXED]


def _copy_package(dest: Path, source: str | None = None, old: str = '', new: str = '') -> Path:
    shutil.copytree(ROOT / 'dhc_ros', dest / 'dhc_ros', ignore=shutil.ignore_patterns('__pycache__'))
    if source is not None:
        path = dest / source
        text = path.read_text()
        assert text.count(old) == 1, f'the FIXED patch no longer applies to {source}: see tools/mutation.py'
        path.write_text(text.replace(old, new))
    return dest


def _start(copy: Path, tests) -> subprocess.Popen:
    # Run from the copy: `python -m` puts the working directory first on sys.path, so `import dhc_ros`
    # finds the copy (and not this checkout's editable install).
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE='1', PYTEST_DISABLE_PLUGIN_AUTOLOAD='1')
    args = [sys.executable, '-m', 'pytest', '-q', '-x', '-p', 'pytest_timeout', '-p', 'no:cacheprovider',
            '--rootdir', str(ROOT), '-c', str(ROOT / 'pytest.ini'), *(str(ROOT / t) for t in tests)]
    return subprocess.Popen(args, cwd=copy, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """key -> (exit status, output) of the quick tests on a patched copy; 'clean': on an unpatched one.

    All run at once (each is a pytest process of a second or two).
    """
    base = tmp_path_factory.mktemp('fixed_mutants')
    quick = [t for fx in mutation.FIXED for t in fx['tests']]
    procs = {'clean': _start(_copy_package(base / 'clean'), quick)}
    for i, fx in enumerate(mutation.FIXED):
        copy = _copy_package(base / f'patched{i}', SOURCES[fx['target']], fx['old'], fx['new'])
        procs[fx['key']] = _start(copy, fx['tests'])
    out = {}
    for key, proc in procs.items():
        stdout, _ = proc.communicate(timeout=300)
        out[key] = (proc.returncode, stdout)
    where = subprocess.run([sys.executable, '-c', 'import dhc_ros.core.control as m; print(m.__file__)'],
                           cwd=base / 'clean', capture_output=True, text=True, timeout=60)
    out['where'] = (where.stdout.strip(), str(base / 'clean' / 'dhc_ros' / 'core' / 'control.py'))
    return out


def test_the_copy_is_what_the_tests_import_and_it_passes_them(runs):
    imported, copied = runs['where']
    assert imported == copied
    status, output = runs['clean']
    assert status == 0, output[-3000:]


@pytest.mark.parametrize('key', KEYS)
def test_each_fixed_mutant_is_killed(runs, key):
    status, output = runs[key]
    assert status == 1 and ' failed' in output, f'FIXED mutant {key!r} survived:\n{output[-3000:]}'
