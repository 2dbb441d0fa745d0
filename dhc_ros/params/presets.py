"""Parameter presets of `dhc demo`: a realistic base and camera, as sim/tracker/controller overrides.

One preset is a dict {'sim': {...}, 'tracker': {...}, 'controller': {...}} of parameter
overrides (names of the nodes' tables, params/*.py). `dhc demo --realistic-base` and
`--realistic` apply them; `dhc bench sim --realistic` and the tests use the same values.
"""

from __future__ import annotations

__all__ = ['REALISTIC', 'REALISTIC_BASE', 'REALISTIC_CAMERA', 'REALISTIC_MOUNT', 'apply_preset',
           'combine_presets']

# sim_node overrides for a base with the dynamics of a small omnidirectional base (assumed,
# typical values; docs/simulator.md, "The base", says why each): 80 ms from command to wheels,
# a 0.15 s velocity loop, nav2-style acceleration limits below nav2's defaults, and speed
# ripple of a few % of the 0.5 m/s saturation. `--realistic-base` applies them; a switch for
# more realism can combine them with others in one line ({**REALISTIC_BASE, **OTHER}).
REALISTIC_BASE = {
    'actuation_delay': 0.08,  # s
    'velocity_time_constant': [0.15, 0.15, 0.15],  # s
    'max_accel': [1.0, 1.0, 2.0],  # m/s^2, m/s^2, rad/s^2
    'velocity_noise_std': [0.01, 0.01, 0.02],  # m/s, m/s, rad/s
}

# The camera of --realistic: 0.2 m ahead of and 0.3 m above the rotation centre, pitched
# 0.12 rad (6.9 degrees) down. One value, given to the three nodes (their camera_mount).
REALISTIC_MOUNT = [0.2, 0.0, 0.3, 0.0, 0.12, 0.0]

# Every camera realism feature at once, as sim/tracker/controller parameter overrides.
REALISTIC_CAMERA = {
    'sim': {
        'camera_mount': REALISTIC_MOUNT,
        # Barrel distortion of a wide webcam lens (k1 = -0.28, the example).
        'distortion_model': 'plumb_bob',
        'distortion': [-0.28, 0.07, 0.0005, -0.0003, 0.0],
        'resolution': '1280x720',
        'blur_sigma': 0.7,
        'vignetting': 0.3,
        'exposure_gain': 0.15,
        'exposure_offset': 8.0,
        'exposure_period': 12.0,
        'noise_std': 2.0,
        'publish_compressed': True,
        'compressed_codec': 'jpeg',
        'jpeg_quality': 90,
    },
    'tracker': {
        'camera_mount': REALISTIC_MOUNT,
        # The simulated camera publishes JPEG: the tracker subscribes to .../compressed.
        'image_transport': 'compressed',
    },
    'controller': {
        'camera_mount': REALISTIC_MOUNT,
        # n and d of the paper's wall in the level goal camera's frame (core/camera_mount.py):
        # its optical centre is 0.2 m ahead of the goal (2.2, 2.0), heading 0, so n is the
        # paper's and d = (10 - 2.2 - 2.0) / sqrt(2) (test/params/test_presets.py checks both).
        'n': [-0.7071067811865476, 0.0, 0.7071067811865476],
        'd': 4.101219330881975,
    },
}


def combine_presets(*presets: dict) -> dict:
    """One preset of sim/tracker/controller overrides from several; later ones win per name."""
    out: dict = {'sim': {}, 'tracker': {}, 'controller': {}}
    for preset in presets:
        unknown = set(preset) - set(out)
        if unknown:
            raise ValueError(f'a preset holds sim, tracker and controller overrides, not {sorted(unknown)}')
        for node, overrides in preset.items():
            out[node].update(overrides)
    return out


# What --realistic turns on: the real camera and the base with dynamics.
REALISTIC = combine_presets(REALISTIC_CAMERA, {'sim': REALISTIC_BASE})


def apply_preset(opts, preset: dict) -> None:
    """Add a preset's overrides to LoopOptions (sim, tracker, controller dicts)."""
    for node, overrides in combine_presets(preset).items():
        getattr(opts, node).update(overrides)
