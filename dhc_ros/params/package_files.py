"""Where the package's files are: its installed share directory, else the source tree.

The nodes, the process group and the Fast DDS rule all look up config/ files here, so none
of them has to import another for it.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ['PACKAGE', 'config_file', 'package_file', 'share_dir']

PACKAGE = 'dhc_ros'


def share_dir() -> Path | None:
    """The installed share/dhc_ros directory (ament index), or None outside an ament prefix."""
    if not os.environ.get('AMENT_PREFIX_PATH'):
        return None
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:
        return None
    try:
        return Path(get_package_share_directory(PACKAGE))
    except PackageNotFoundError:
        return None


def _candidates(relpath: str) -> list[Path]:
    share = share_dir()
    source = Path(__file__).resolve().parents[2] / relpath
    return ([share / relpath] if share is not None else []) + [source]


def _find(relpath: str, what: str) -> Path:
    candidates = _candidates(relpath)
    for c in candidates:
        if c.is_file():
            return c
    raise FileNotFoundError(f'{what} not found in: {", ".join(map(str, candidates))}')


def package_file(relpath: str) -> Path:
    """Path of a file the package installs (e.g. 'requirements-tools.txt'): share dir, else sources."""
    return _find(relpath, repr(relpath))


def config_file(name: str) -> Path:
    """Path of config/NAME (e.g. 'sim.yaml'): the installed share dir, else the source tree."""
    return _find(f'config/{name}', f'config file {name!r}')
