"""The docs' parameter tables, generated from the nodes' ParamTables.

A docs page holds, for each node it documents,

    <!-- BEGIN GENERATED PARAMETERS tracker_node -->
    ...
    <!-- END GENERATED PARAMETERS tracker_node -->

`python -m dhc_ros.params.docs` (or `make docs`) rewrites what is between the markers;
test/params/test_docs.py fails when a page is out of date.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from dhc_ros.params import controller_params, sim_params, tracker_params
from dhc_ros.params.table import ParamTable

__all__ = ['PAGES', 'TABLES', 'render', 'update']

TABLES: dict[str, ParamTable] = {t.node: t for t in (controller_params.TABLE, tracker_params.TABLE,
                                                     sim_params.TABLE)}
PAGES = {'controller_node': 'docs/controller.md', 'tracker_node': 'docs/tracker.md',
         'sim_node': 'docs/simulator.md'}
_BLOCK = re.compile(r'(<!-- BEGIN GENERATED PARAMETERS (\w+) -->\n)(.*?)'
                    r'(<!-- END GENERATED PARAMETERS \2 -->)', re.DOTALL)


def render(text: str) -> str:
    """`text` with every generated block replaced by its table's current markdown."""
    def block(m):
        return m.group(1) + TABLES[m.group(2)].markdown() + '\n' + m.group(4)

    return _BLOCK.sub(block, text)


def blocks(text: str) -> list[str]:
    """Names of the nodes whose generated block `text` holds."""
    return [m.group(2) for m in _BLOCK.finditer(text)]


def update(root: Path) -> list[Path]:
    """Rewrite the pages under `root` whose blocks are out of date; returns those changed."""
    changed = []
    for rel in sorted(set(PAGES.values())):
        path = root / rel
        text = path.read_text()
        new = render(text)
        if new != text:
            path.write_text(new)
            changed.append(path)
    return changed


if __name__ == '__main__':
    for p in update(Path(sys.argv[1] if len(sys.argv) > 1 else '.')):
        print(f'updated {p}')
