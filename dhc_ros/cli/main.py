"""The `dhc` command: demo, experiments, bag tools and benchmarks of dhc_ros."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from dhc_ros.cli.args import first_paragraph
from dhc_ros.params.package_files import package_file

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
    'route': ('dhc_ros.cli.route_command', 'teach a route in the simulator, check a route folder'),
}


# Imported module -> the PyPI package of requirements-tools.txt that provides it: a robot
# installed with rosdep has the nodes' dependencies only (package.xml), not the tools'.
TOOL_PACKAGES = {'rosbags': 'rosbags', 'matplotlib': 'matplotlib', 'psutil': 'psutil', 'tqdm': 'tqdm',
                 'dask': 'dask', 'distributed': 'distributed'}


def missing_tool_message(package: str) -> str:
    """One line: which package is missing, and the command that adds the tools' packages."""
    try:
        requirements = str(package_file('requirements-tools.txt'))
    except FileNotFoundError:  # the message must not fail: name the file as the sources have it
        requirements = 'requirements-tools.txt'
    return (f'this needs the Python package {package}, one of the tools\' packages that a robot '
            f'install (rosdep) leaves out; add them with: python3 -m pip install -r {requirements}')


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
        status = int(args._run(args) or 0)
        sys.stdout.flush()  # here, so that a reader gone away is the BrokenPipeError below
        return status
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader of stdout went away (`dhc route check FOLDER | head`): nothing of dhc's failed.
        # Python's advice (signal module, "Note on SIGPIPE"): point stdout at devnull, so that the
        # flush at exit does not raise again, and exit as a process killed by SIGPIPE would.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 128 + 13
    except ModuleNotFoundError as exc:
        top = (exc.name or '').split('.')[0]
        if top not in TOOL_PACKAGES:
            raise
        print(f'dhc {args.command}: error: {missing_tool_message(TOOL_PACKAGES[top])}', file=sys.stderr)
        return 2
    except (ValueError, OSError) as exc:
        print(f'dhc {args.command}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
