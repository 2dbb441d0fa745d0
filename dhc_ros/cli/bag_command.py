"""Record, play, process offline and inspect rosbag2 bags (rosbags; no ros2 CLI needed)."""

from __future__ import annotations

import argparse
import json
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Subcommands of `dhc bag`."""
    sub = parser.add_subparsers(dest='bag_command', metavar='ACTION', required=True)

    p = sub.add_parser('record', help='record topics of the running graph into a bag',
                       description='Record topics (all by default) as serialized messages, with '
                                   'their types and offered QoS, until Ctrl-C, SIGTERM or --duration.')
    p.add_argument('out', metavar='OUT', help='bag folder to create (must not exist)')
    p.add_argument('--topics', nargs='+', metavar='T',
                   help='topics to record (default: all but hidden topics, /rosout, /parameter_events)')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap', help='storage format')
    p.add_argument('--duration', type=float, metavar='S', help='stop after S seconds')
    p.set_defaults(_bag=_record)

    p = sub.add_parser('play', help='publish a bag with its recorded timing and QoS',
                       description='Publish the recorded messages with their recorded timing, '
                                   'scaled by --rate, and with the QoS of the recording.')
    p.add_argument('bag', metavar='BAG', help='bag folder, .mcap or .db3 file')
    p.add_argument('--rate', type=float, default=1.0, metavar='R', help='speed factor (default 1)')
    p.add_argument('--loop', action='store_true', help='play again from the start at the end')
    p.add_argument('--topics', nargs='+', metavar='T', help='topics to play (default: all)')
    p.add_argument('--start', type=float, default=0.0, metavar='OFFSET',
                   help='start OFFSET seconds into the bag (latched topics are sent first)')
    p.add_argument('--delay', type=float, default=0.0, metavar='S',
                   help='wait S seconds after creating the publishers, for discovery')
    p.add_argument('--wait-for-subscribers', type=float, default=0.0, metavar='S',
                   help='wait up to S seconds until every played topic has a subscriber')
    p.set_defaults(_bag=_play)

    p = sub.add_parser('process', help='run tracker and controller offline on the recorded images',
                       description='Without DDS, run the tracker core and the controller core on '
                                   'the recorded images; write a results bag, a CSV and plots.')
    p.add_argument('bag', metavar='BAG', help='bag folder, .mcap or .db3 file')
    p.add_argument('--out', required=True, metavar='DIR', help='output folder (must not exist, or be empty)')
    p.add_argument('--params', nargs='+', default=[], metavar='FILE',
                   help='ROS parameter files of the nodes (config/tracker.yaml, config/controller.yaml)')
    p.add_argument('--goal-image', metavar='FILE', help='goal image file (default: the recorded one)')
    p.add_argument('--camera-info', metavar='FILE',
                   help='camera calibration YAML (camera_calibration format; default: recorded)')
    p.add_argument('--image-topic', default='/camera/image_raw', metavar='T', help='camera images')
    p.add_argument('--camera-info-topic', default='/camera/camera_info', metavar='T', help='calibration')
    p.add_argument('--goal-topic', default='/camera/goal_image', metavar='T', help='goal image')
    p.add_argument('--odom-topic', default='/odom', metavar='T',
                   help="the base's odometry, read with n_source estimate and use_odom")
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap', help='results bag storage')
    p.add_argument('--no-plots', action='store_true', help='skip the PNG plot (plots.png)')
    p.set_defaults(_bag=_process)

    p = sub.add_parser('info', help='topics, types, counts and duration of a bag',
                       description='Print the topics, types, message counts, QoS and duration of a bag.')
    p.add_argument('bag', metavar='BAG', help='bag folder, .mcap or .db3 file')
    p.add_argument('--json', action='store_true', help='print JSON instead of text')
    p.set_defaults(_bag=_info)


def run(args: argparse.Namespace) -> int:
    """Run one bag action; errors (BagError is a ValueError) are reported by the dhc command."""
    return args._bag(args)


def _record(args) -> int:
    from dhc_ros.bag.record import record

    if args.duration is not None and not args.duration > 0:
        raise ValueError(f'--duration must be > 0 s, got {args.duration}')
    result = record(args.out, args.topics, args.storage, args.duration, log=_log)
    total = sum(result['topics'].values())
    _log(f'wrote {result["path"]}: {total} messages on {len(result["topics"])} topics')
    for t, n in sorted(result['topics'].items()):
        _log(f'  {t}: {n}')
    return 0


def _play(args) -> int:
    from dhc_ros.bag.play import play

    result = play(args.bag, args.rate, args.loop, args.topics, args.start, args.delay,
                  args.wait_for_subscribers, log=_log)
    _log(f'published {sum(result["topics"].values())} messages')
    return 0


def _process(args) -> int:
    from dhc_ros.bag.offline import ProcessOptions, process_bag

    opts = ProcessOptions(image_topic=args.image_topic, camera_info_topic=args.camera_info_topic,
                          goal_topic=args.goal_topic, odom_topic=args.odom_topic,
                          params_files=tuple(args.params),
                          goal_image_file=args.goal_image, camera_info_file=args.camera_info,
                          storage=args.storage, plots=not args.no_plots)
    result = process_bag(args.bag, args.out, opts)
    for w in result['warnings']:
        _log(f'warning: {w}')
    _log(f'processed {result["frames"]} frames ({result["tracked"]} tracked) in '
         f'{result["seconds"]:.2f} s: {result["fps"]:.1f} frames/s; results in {args.out}')
    return 0


def _info(args) -> int:
    from dhc_ros.bag.info import format_info, summary

    s = summary(args.bag)
    print(json.dumps(s, indent=2) if args.json else format_info(s))
    return 0


def _log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)
