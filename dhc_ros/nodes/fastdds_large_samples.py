"""The Fast DDS large-sample rule: when best-effort samples are too big for the default transport.

Fast DDS (the rmw of this package) passes a sample between processes on one machine through
shared memory only if it fits the default segment; a larger one goes over UDP in fragments,
and a best-effort subscriber loses the whole sample with any fragment. config/
fastdds_large_images.xml is the profile that fixes it for colour images.
"""

from __future__ import annotations

import os

from dhc_ros.params.package_files import config_file

__all__ = ['FASTDDS_DEFAULT_SHM_SEGMENT', 'LARGE_IMAGES_PROFILE', 'large_sample_warning']


# config/ file of the Fast DDS profile for processes that publish colour images (see the file).
LARGE_IMAGES_PROFILE = 'fastdds_large_images.xml'
# Fast DDS's default shared-memory segment (bytes): a larger sample goes over UDP in fragments,
# and best effort loses it whole if one fragment is lost.
FASTDDS_DEFAULT_SHM_SEGMENT = 512 * 1024


def large_sample_warning(what: str, size: int, environ=os.environ) -> str | None:
    """Why best-effort samples of `size` bytes may be lost between processes, or None.

    None when they fit Fast DDS's default shared-memory segment, or when a Fast DDS profile is
    set (FASTRTPS_DEFAULT_PROFILES_FILE): the user has configured the transport.
    """
    if size <= FASTDDS_DEFAULT_SHM_SEGMENT or environ.get('FASTRTPS_DEFAULT_PROFILES_FILE'):
        return None
    try:
        profile = str(config_file(LARGE_IMAGES_PROFILE))
    except FileNotFoundError:  # a warning must not fail: name the file as the sources have it
        profile = f'config/{LARGE_IMAGES_PROFILE}'
    return (f'{what} of {size // 1024} KiB exceed the {FASTDDS_DEFAULT_SHM_SEGMENT // 1024} KiB '
            'default shared-memory segment of Fast DDS and travel over UDP in fragments, where '
            'best-effort subscribers lose many of them; set FASTRTPS_DEFAULT_PROFILES_FILE to '
            f'{profile} for this process (see that file)')
