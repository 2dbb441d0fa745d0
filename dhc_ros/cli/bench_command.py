"""Measure speed and memory of dhc_ros parts and write the figures as JSON."""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import sys
import tempfile

from dhc_ros.cli.args import first_paragraph

# name -> module with add_arguments(parser) and run(args) -> dict of figures.
BENCHES = {
    'controller': 'dhc_ros.bench.controller_bench',
    'sim': 'dhc_ros.bench.sim_bench',
    'tracker': 'dhc_ros.bench.tracker_bench',
    'bag': 'dhc_ros.bench.bag_bench',
    'loop': 'dhc_ros.bench.loop_bench',
    'link': 'dhc_ros.bench.link_bench',
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Subcommands of `dhc bench`."""
    sub = parser.add_subparsers(dest='bench', metavar='NAME', required=True)
    for name, module in BENCHES.items():
        mod = importlib.import_module(module)
        text = first_paragraph(mod.__doc__)
        p = sub.add_parser(name, help=text, description=text)
        p.add_argument('--json', metavar='FILE', required=True, help='where to write the figures')
        mod.add_arguments(p)
        p.set_defaults(_bench=mod.run)


def write_json_atomic(path: str, payload: dict) -> None:
    """Write JSON to path through a temporary file, so a reader never sees half a file."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix='.bench-', suffix='.json')
    try:
        with os.fdopen(fd, 'w') as f:
            json.dump(payload, f, indent=2, sort_keys=True)
            f.write('\n')
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def run(args: argparse.Namespace) -> int:
    """Run one benchmark, print and write its figures."""
    figures = args._bench(args)
    figures['machine'] = {'cpus': os.cpu_count(), 'python': sys.version.split()[0],
                          'platform': platform.platform()}
    write_json_atomic(args.json, figures)
    print(json.dumps(figures, indent=2, sort_keys=True))
    return 0
