"""fastdds: the rule that warns of samples too big for Fast DDS's default shared memory."""

from dhc_ros.nodes import fastdds_large_samples as fastdds
from dhc_ros.nodes.fastdds_large_samples import (
    FASTDDS_DEFAULT_SHM_SEGMENT,
    LARGE_IMAGES_PROFILE,
    large_sample_warning,
)
from dhc_ros.params.package_files import config_file


def test_samples_that_fit_the_default_segment_need_no_warning():
    assert large_sample_warning('mono8 frames', 640 * 480, environ={}) is None
    assert large_sample_warning('x', FASTDDS_DEFAULT_SHM_SEGMENT, environ={}) is None


def test_a_colour_frame_is_warned_of_with_the_installed_profile_named():
    why = large_sample_warning('bgr8 frames', 640 * 480 * 3, environ={})
    assert why.startswith('bgr8 frames of 900 KiB exceed the 512 KiB')
    assert str(config_file(LARGE_IMAGES_PROFILE)) in why


def test_no_warning_once_a_fast_dds_profile_is_set():
    env = {'FASTRTPS_DEFAULT_PROFILES_FILE': '/etc/my_profile.xml'}
    assert large_sample_warning('bgr8 frames', 640 * 480 * 3, environ=env) is None


def test_a_missing_profile_file_still_gives_the_warning(monkeypatch):
    def missing(name):
        raise FileNotFoundError(name)

    monkeypatch.setattr(fastdds, 'config_file', missing)
    why = large_sample_warning('bgr8 frames', 640 * 480 * 3, environ={})
    assert f'config/{LARGE_IMAGES_PROFILE}' in why
