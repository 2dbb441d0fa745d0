"""tracker_params: the tracker's real-robot set, and intrinsics that are none unless set."""

from pathlib import Path

from dhc_ros.params.files import load_parameter_files, overrides_for
from dhc_ros.params.tracker_params import TABLE, TrackerSettings

CONFIG = Path(__file__).resolve().parents[2] / 'config'


def shipped(*names: str) -> TrackerSettings:
    sections = load_parameter_files([CONFIG / n for n in names])
    return TrackerSettings.from_parameters(TABLE.resolve(overrides_for('/tracker_node', sections)))


def test_the_real_robot_set_takes_its_goal_by_capture_and_no_made_up_intrinsics():
    s = shipped('robot/tracker.yaml')
    assert s.goal_source == 'capture' and s.intrinsics is None
    # A robot's computer: tracker/status at 1 Hz and on a change, not per frame.
    assert s.status_every_frame is False and shipped('tracker.yaml').status_every_frame is True


def test_no_shipped_file_sets_the_tracker_intrinsics_even_combined():
    # sim.yaml's `/**` section reaches tracker_node too: its camera is custom_intrinsics.
    assert shipped('tracker.yaml', 'sim.yaml', 'controller.yaml').intrinsics is None
    assert TrackerSettings.from_parameters(TABLE.defaults()).intrinsics is None
