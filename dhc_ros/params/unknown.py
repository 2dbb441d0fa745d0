"""Parameters given to a dhc_ros node that no dhc_ros node declares: named, with the nearest name.

A misspelt key in a YAML file (`c_1: -0.3`) or on the command line (`-p c_1:=-0.3`) is ignored
by rcl; the user then runs with the default and never learns why. The nodes and `dhc bag
process` warn instead. Names another dhc_ros node declares stay silent: the shipped files are
meant to be given together, and their `/**` sections reach every node.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable

from dhc_ros.params import controller_params, sim_params, tracker_params

__all__ = ['KNOWN', 'unknown_parameter_warnings']

# Every name a dhc_ros node declares.
KNOWN = frozenset(n for t in (controller_params.TABLE, tracker_params.TABLE, sim_params.TABLE)
                  for n in t.names)
# What rclpy itself declares or reads on every node.
_ROS_OWN = ('use_sim_time', 'start_type_description_service')
_ROS_PREFIXES = ('qos_overrides.',)


def unknown_parameter_warnings(node: str, names: Iterable[str]) -> list[str]:
    """One warning for each name no dhc_ros node declares, with the nearest declared names."""
    out = []
    for name in sorted(set(names)):
        if name in KNOWN or name in _ROS_OWN or name.startswith(_ROS_PREFIXES):
            continue
        near = difflib.get_close_matches(name, sorted(KNOWN), n=2, cutoff=0.6)
        hint = f'; did you mean {" or ".join(near)}?' if near else ''
        out.append(f'{node}: unknown parameter {name!r}, ignored (no dhc_ros node declares it){hint}')
    return out
