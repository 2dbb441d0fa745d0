"""package_files: config/ files from the installed share directory, else the source tree."""

from pathlib import Path

import pytest

from dhc_ros.params import package_files
from dhc_ros.params.package_files import config_file, share_dir

ROOT = Path(__file__).resolve().parents[2]


def test_without_an_ament_prefix_config_files_come_from_the_source_tree(monkeypatch):
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    assert share_dir() is None
    assert config_file('sim.yaml') == ROOT / 'config' / 'sim.yaml'


def test_the_installed_share_dir_wins(monkeypatch, tmp_path):
    (tmp_path / 'config').mkdir()
    (tmp_path / 'config' / 'sim.yaml').write_text('{}\n')
    monkeypatch.setattr(package_files, 'share_dir', lambda: tmp_path)
    assert config_file('sim.yaml') == tmp_path / 'config' / 'sim.yaml'
    # A file the share dir lacks still comes from the source tree.
    assert config_file('tracker.yaml') == ROOT / 'config' / 'tracker.yaml'


def test_a_missing_config_file_names_where_it_was_sought():
    with pytest.raises(FileNotFoundError, match="'no_such.yaml' not found in: .*config"):
        config_file('no_such.yaml')
