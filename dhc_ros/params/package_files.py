"""Where the package's files are: its installed share directory, else the source tree.

The nodes, the process group and the Fast DDS rule all look up config/ files here, so none
of them has to import another for it.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ['PACKAGE', 'config_file', 'share_dir']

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


def config_file(name: str) -> Path:
    """Path of config/NAME (e.g. 'sim.yaml'): the installed share dir, else the source tree."""
    candidates = []
    share = share_dir()
    if share is not None:
        candidates.append(share / 'config' / name)
    candidates.append(Path(__file__).resolve().parents[2] / 'config' / name)
    for c in candidates:
        if c.is_file():
            return c
    raise FileNotFoundError(f'config file {name!r} not found in: {", ".join(map(str, candidates))}')
