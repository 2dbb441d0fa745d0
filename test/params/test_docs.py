"""The docs' parameter tables are the generated ones (`make docs` regenerates them)."""

from pathlib import Path

import pytest

from dhc_ros.params.docs import PAGES, TABLES, blocks, render

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize('node', TABLES)
def test_each_node_page_holds_its_generated_table_up_to_date(node):
    text = (ROOT / PAGES[node]).read_text()
    assert node in blocks(text), f'{PAGES[node]} has no generated parameter block for {node}'
    assert render(text) == text, f'{PAGES[node]} is out of date: run make docs'


def test_render_replaces_only_what_is_between_the_markers():
    text = ('intro\n<!-- BEGIN GENERATED PARAMETERS sim_node -->\nstale\n'
            '<!-- END GENERATED PARAMETERS sim_node -->\noutro\n')
    out = render(text)
    assert out.startswith('intro\n') and out.endswith('outro\n') and 'stale' not in out
    assert '| `camera_rate` | double | `30.0` | [0.1, 1000.0] | no |' in out
