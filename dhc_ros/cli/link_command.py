"""`dhc link-profile`: write the robot-companion link's Fast DDS profile and firewall rule.

What the two files say is system/link_profile.py's; this module only parses the options and
writes each file whole or not at all.
"""

from __future__ import annotations

import os
import sys
import tempfile

from dhc_ros.system.link_profile import link_firewall, link_profile


def add_arguments(parser) -> None:
    """Options of `dhc link-profile`."""
    parser.add_argument('--address', required=True,
                        help="this host's IPv4 address on the robot-companion link")
    parser.add_argument('--peer', action='append', required=True, metavar='ADDRESS',
                        help="the other host's address on the link (repeat for more hosts)")
    parser.add_argument('--out', default='-', help='file to write (default -: standard output)')
    parser.add_argument('--nftables', metavar='FILE', default=None,
                        help='also write the nftables ruleset that completes the profile (needs --interface)')
    parser.add_argument('--interface', default=None,
                        help="this host's interface on the link (for --nftables), e.g. eth1")


def run(args) -> int:
    """Write the link profile (and the firewall rule) for this host; each file whole or not at all."""
    if (args.nftables is None) != (args.interface is None):
        raise ValueError('--nftables and --interface go together (the rule names the link interface)')
    profile = link_profile(args.address, args.peer)
    rules = None if args.nftables is None else link_firewall(args.address, args.interface)
    if args.out == '-':
        sys.stdout.write(profile)
    else:
        _write_whole(args.out, profile)
        print(f'wrote {args.out}: export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT '
              f'FASTRTPS_DEFAULT_PROFILES_FILE={os.path.abspath(args.out)}', file=sys.stderr)
    if rules is not None:
        _write_whole(args.nftables, rules)
        print(f'wrote {args.nftables}: load it with `nft -f {args.nftables}`', file=sys.stderr)
    return 0


def _write_whole(path: str, text: str) -> None:
    """Write text to path through a temporary file beside it, so a reader never sees half."""
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(path)), prefix='.dhc-link-')
    try:
        with os.fdopen(fd, 'w') as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
