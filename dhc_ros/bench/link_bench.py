"""The closed loop across a robot-companion link: image rate, a cable cut, resumption (root: netns).

sim_node runs on a "robot" host and tracker_node + controller_node on a "companion" host,
two network namespaces joined by a veth link, each with the profile and firewall of `dhc
link-profile` (two_hosts.run_over_link). Colour images (bgr8, 640x480 at 30 Hz) cross the
link. The figures: the rate at which images reach the tracker, how soon the base stands still
after the link is cut mid-path (the robot's own command timeout, 0.5 s), whether it moves
during the cut, how soon servoing resumes when the link returns, and the time to the goal.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `dhc bench link`."""
    parser.add_argument('--cut', type=float, default=5.0, help='seconds the link stays cut (default 5)')
    parser.add_argument('--runs', type=int, default=1, help='runs (default 1)')


def run(args: argparse.Namespace) -> dict:
    """Run the loop across the link `runs` times; the figures of each run and their range."""
    from dhc_ros.harness import netns, two_hosts

    if not 0.5 <= args.cut <= 60.0:
        raise ValueError(f'--cut must be within 0.5..60 s, got {args.cut}')
    if args.runs < 1:
        raise ValueError(f'--runs must be >= 1, got {args.runs}')
    reason = netns.unavailable_reason()
    if reason is not None:
        raise OSError(f'cannot make the two hosts: {reason}')
    runs = []
    for _ in range(args.runs):
        r = two_hosts.run_over_link(cut_s=args.cut)
        runs.append({k: v for k, v in r.items() if k not in ('tracker_status', 'controller_status')})
    keys = ('image_rate_hz', 'stop_after_cut_s', 'moved_while_cut_m', 'resumed_after_s', 'time_s')
    return {'runs': runs,
            'range': {k: [min(r[k] for r in runs), max(r[k] for r in runs)] for k in keys
                      if all(r[k] is not None for r in runs)},
            'all_reached': all(r['reached'] for r in runs)}
