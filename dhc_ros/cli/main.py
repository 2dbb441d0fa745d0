"""The `dhc` command: demo, experiments, bag tools and benchmarks of dhc_ros."""

from __future__ import annotations

import argparse
import importlib
import sys

from dhc_ros.cli.args import first_paragraph

# name -> (module, one-line help). Each module has add_arguments(parser) and run(args) -> int,
# and imports its heavy dependencies inside run(), so `dhc --help` stays fast.
COMMANDS = {
    'demo': ('dhc_ros.cli.demo', 'run the main job: drive the vehicle to the goal image'),
    'bench': ('dhc_ros.cli.bench_command', 'measure speed and memory, write JSON'),
    'experiments': ('dhc_ros.cli.experiments_command',
                    "reproduce the paper's Section IV: tables, JSON, figures"),
    'bag': ('dhc_ros.cli.bag_command', 'rosbag2 tools: record, play, process offline, info'),
    'link-profile': ('dhc_ros.cli.link_command',
                     'DDS only over the robot-companion link: Fast DDS profile, firewall'),
}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog='dhc',
        description='Direct homography control (ROS 2 Jazzy): demo, paper experiments, '
                    'rosbag tools and benchmarks.')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    for name, (module, help_text) in COMMANDS.items():
        mod = importlib.import_module(module)
        p = sub.add_parser(name, help=help_text, description=first_paragraph(mod.__doc__))
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of `dhc`; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except (ValueError, OSError) as exc:
        print(f'dhc {args.command}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
