"""Parameter files: matched to nodes as rcl matches them; the shipped ones hold each table."""

from pathlib import Path

import pytest
import yaml

from dhc_ros.params.docs import TABLES
from dhc_ros.params.files import ParameterFileError, load_parameter_files, overrides_for, pattern_matches
from dhc_ros.params.table import type_name

CONFIG = Path(__file__).resolve().parents[2] / 'config'
FILES = {'controller_node': 'controller.yaml', 'tracker_node': 'tracker.yaml', 'sim_node': 'sim.yaml'}


@pytest.mark.parametrize('pattern, fqn, ok', [
    ('/**', '/tracker_node', True),
    ('/**', '/robot1/front/tracker_node', True),
    ('tracker_node', '/tracker_node', True),
    ('tracker_node', '/robot1/tracker_node', False),
    ('/**/tracker_node', '/robot1/tracker_node', True),
    ('/**/tracker_node', '/tracker_node', True),
    ('/*/tracker_node', '/robot1/tracker_node', True),
    ('/*/tracker_node', '/a/b/tracker_node', False),
    ('/robot1/*', '/robot1/front', True),
    ('/robot1/tracker_*', '/robot1/tracker_left', True),
    ('/robot2/**', '/robot1/tracker_node', False),
])
def test_patterns_match_as_rcl_matches_them(pattern, fqn, ok):
    assert pattern_matches(pattern, fqn) is ok


def test_later_sections_win_and_only_matching_ones_apply(tmp_path):
    a = tmp_path / 'a.yaml'
    a.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'x': 1.0, 'y': 1.0}},
                                 'other_node': {'ros__parameters': {'x': 5.0}}}))
    b = tmp_path / 'b.yaml'
    b.write_text(yaml.safe_dump({'/**/my_node': {'ros__parameters': {'y': 2.0, 'group': {'z': 3}}}}))
    sections = load_parameter_files([a, b])
    assert overrides_for('/ns/my_node', sections) == {'x': 1.0, 'y': 2.0, 'group.z': 3}
    assert overrides_for('/other_node', sections) == {'x': 5.0, 'y': 1.0}


@pytest.mark.parametrize('text, message', [
    (None, 'does not exist'), (':\n  - [', 'not valid YAML'), ('[1, 2]', 'not a ROS parameter file'),
    ('n:\n  parameters: {}\n', 'no ros__parameters'),
])
def test_bad_files_are_named(tmp_path, text, message):
    f = tmp_path / 'p.yaml'
    if text is not None:
        f.write_text(text)
    with pytest.raises(ParameterFileError, match=message) as exc:
        load_parameter_files([f])
    assert str(f) in str(exc.value)


@pytest.mark.parametrize('node', FILES)
def test_shipped_file_holds_exactly_the_table_with_its_defaults(node):
    doc = yaml.safe_load((CONFIG / FILES[node]).read_text())
    assert list(doc) == ['/**']
    values = doc['/**']['ros__parameters']
    table = TABLES[node]
    assert sorted(values) == sorted(table.names)
    for name, default in table.defaults().items():
        # The YAML type too: rclpy refuses 1 for a double parameter.
        assert type_name(values[name]) == type_name(default), name
        assert values[name] == default, name
