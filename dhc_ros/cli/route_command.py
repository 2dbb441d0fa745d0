"""Teach a route in a simulated world, and check a route folder (docs/route.md).

`dhc route teach OUT` drives a world's `route` polyline in the simulator's camera, lets the
route teacher (behavior/route_teach.py) choose the keys, and writes them as a route folder;
each key's plane (n, d, region) is the world's ground truth (core/route_geometry.py).
`dhc route check FOLDER` loads a route folder and lists its keys, or names what is wrong.
"""

from __future__ import annotations

import argparse
import math
import sys

# --key-* option -> TeachConfig field. Their defaults are TeachConfig's, read in run(): importing
# it (OpenCV) here would slow every `dhc --help`.
_TEACH_FIELDS = ('key_error', 'min_inlier_fraction', 'key_distance', 'key_angle')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Subcommands of `dhc route`."""
    sub = parser.add_subparsers(dest='route_command', metavar='ACTION', required=True)

    p = sub.add_parser('teach', help='teach a route along a world\'s route in the simulator',
                       description='Drive the route poses of a world file in the simulated camera, '
                                   'choose the keys and write them as a route folder (docs/route.md).')
    p.add_argument('out', metavar='OUT', help='route folder to create (must not exist)')
    p.add_argument('--world', default='l_route',
                   help="a world file or a shipped world's name, with a route (default l_route)")
    p.add_argument('--speed', type=float, default=0.5, metavar='M_S',
                   help='speed along each segment of the route (m/s, default 0.5)')
    p.add_argument('--turn-rate', type=float, default=0.5, metavar='RAD_S',
                   help='yaw rate of the turns in place (rad/s, default 0.5)')
    p.add_argument('--rate', type=float, default=10.0, metavar='HZ',
                   help='camera frames per second of the drive (default 10)')
    p.add_argument('--key-error', type=float, metavar='E',
                   help="||H - I||_F against the last key at which a frame becomes a key "
                        "(default: TeachConfig's, docs/route.md)")
    p.add_argument('--min-inlier-fraction', type=float, metavar='F',
                   help='a key when the inliers fall below this fraction of those just after the last key')
    p.add_argument('--key-distance', type=float, metavar='M', help='most odometry travel between keys (m)')
    p.add_argument('--key-angle', type=float, metavar='RAD', help='most odometry yaw between keys (rad)')
    p.add_argument('--json', metavar='FILE', default=None, help='also write the summary as JSON')
    p.set_defaults(_route=_teach)

    p = sub.add_parser('check', help='load a route folder and list its keys',
                       description='Load a route folder (route.yaml and its key images), list the keys, '
                                   'or name the file, key and field that is wrong (exit 1).')
    p.add_argument('folder', metavar='FOLDER', help='the route folder')
    p.set_defaults(_route=_check)


def run(args: argparse.Namespace) -> int:
    """Run one route action; bad arguments and files are reported by the dhc command (exit 2)."""
    return args._route(args)


def _teach(args) -> int:
    from dhc_ros.behavior.route_teach import TeachConfig, teach_world
    from dhc_ros.cli.bench_command import write_json_atomic

    cfg = TeachConfig(**{f: getattr(args, f) for f in _TEACH_FIELDS if getattr(args, f) is not None})
    for flag, value in (('--speed', args.speed), ('--turn-rate', args.turn_rate), ('--rate', args.rate)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f'{flag} must be > 0, got {value:g}')
    summary = teach_world(args.out, args.world, args.speed, args.turn_rate, args.rate, cfg)
    per_m = '' if summary['keys_per_m'] is None else f' ({summary["keys_per_m"]:.2f} keys/m)'
    print(f'wrote {summary["route"]}: {summary["keys"]} keys over {summary["length_m"]:g} m{per_m} and '
          f'{summary["turn_rad"]:g} rad of turns, from {summary["frames"]} frames of {summary["world"]} '
          f'in {summary["seconds"]:.1f} s; {summary["gaps"]} gaps')
    if args.json is not None:
        write_json_atomic(args.json, summary)
    return 0


def _check(args) -> int:
    from dhc_ros.behavior.route import load_route

    try:
        route = load_route(args.folder)
    except ValueError as exc:
        print(f'dhc route check: error: {exc}', file=sys.stderr)
        return 1
    print(f'{route.folder}: {len(route.keys)} keys, poses in {route.frame_id}')
    for i, k in enumerate(route.keys):
        region = 'whole image' if k.region is None else (
            f'{len(k.region)} points ' + str([[round(u, 1), round(v, 1)] for u, v in k.region]))
        print(f'  {i}: {k.image} pose [{k.pose[0]:.3f}, {k.pose[1]:.3f}, {k.pose[2]:.4f}] '
              f'n [{k.n[0]:.4f}, {k.n[1]:.4f}, {k.n[2]:.4f}] d {k.d:.3f} region {region}')
    return 0
