"""DDS only over the robot-companion link: a Fast DDS profile and the firewall rule that completes it.

A robot whose camera and base talk to a companion computer over a cable must not take
`cmd_vel` from any other network it is attached to. Fast DDS as it comes listens and
announces on every interface. `link_profile` keeps a host's DDS on its address on the link
(interface allow-list, discovery with static peers only, no multicast); `link_firewall`
drops what the profile cannot: packets for the link address that arrive on another
interface, which Linux accepts (it takes a packet for any of its addresses on any interface).
`dhc link-profile` (cli/link_profile.py) writes both. docs/two-hosts.md says how to use them;
test/harness/test_two_hosts.py checks them against a publisher on another network.
"""

from __future__ import annotations

import ipaddress
import re

__all__ = ['LINK_EXAMPLE', 'LINK_PROFILE', 'link_firewall', 'link_profile']


# config/ file of the link profile, for the example addresses below.
LINK_PROFILE = 'fastdds_robot_link.xml'
LINK_EXAMPLE = {'address': '192.168.50.1', 'peers': ['192.168.50.2']}


# Linux interface names: 1-15 characters, no slash, no white space (and nft quotes them).
_IFNAME = re.compile(r'[A-Za-z0-9_.:@-]{1,15}')


def _ipv4(what: str, value: str) -> None:
    try:
        ipaddress.IPv4Address(value)
    except ValueError:
        raise ValueError(f'link profile: {what} {value!r} is not an IPv4 address') from None


def link_firewall(address: str, interface: str) -> str:
    """The nftables ruleset that drops packets for `address` arriving on any other interface.

    Load it with `nft -f FILE` on the host (it replaces its own table only). Raises
    ValueError for an address that is not IPv4 or a malformed interface name.
    """
    _ipv4('address', address)
    if not _IFNAME.fullmatch(interface):
        raise ValueError(f'link profile: {interface!r} is not an interface name '
                         '(1-15 of A-Z a-z 0-9 _ . : @ -)')
    return f'''#!/usr/sbin/nft -f
# dhc_ros: this host's DDS only over the link (docs/two-hosts.md), with the Fast DDS profile of
# `dhc link-profile`. The profile binds DDS to {address} alone; Linux still accepts a packet
# for {address} that comes in on another interface (from a host that routes it there), so
# such packets are dropped here (this host's own processes reach it over lo). Load with
# `nft -f THIS_FILE`; `nft delete table inet dhc_ros_link` removes it.
table inet dhc_ros_link
delete table inet dhc_ros_link
table inet dhc_ros_link {{
  chain input {{
    type filter hook input priority filter; policy accept;
    ip daddr {address} iifname != {{ "{interface}", "lo" }} drop
  }}
}}
'''


def link_profile(address: str, peers: list[str], shm_segment: int = 16 * 1024 * 1024,
                 socket_buffer: int = 4 * 1024 * 1024) -> str:
    """A Fast DDS profile for a host whose DDS talks only over one link (see the XML's comment).

    address: this host's IPv4 address on the link; peers: the other hosts' addresses there.
    Raises ValueError for an address that is not IPv4, or for no peers.
    """
    for what, value in [('address', address)] + [('peer', p) for p in peers]:
        _ipv4(what, value)
    if not peers:
        raise ValueError('link profile: give at least one peer (the other end of the link)')
    if address in peers:
        raise ValueError(f'link profile: {address} is this host\'s own address, not a peer')

    def locator(addr: str) -> str:
        return f'<locator><udpv4><address>{addr}</address></udpv4></locator>'

    peer_list = '\n          '.join(locator(p) for p in [address, *peers])
    return f'''<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for a host whose DDS must talk only over one link: the robot, or its
  companion computer, on the cable between them (dhc_ros, docs/two-hosts.md). Written by
  `dhc link-profile` for this host at {address} and its peers {', '.join(peers)} (XML comments
  cannot hold the command line: it has double hyphens).

  - UDP only on this host's address on the link, {address} (interfaceWhiteList): DDS sends
    nothing on, and binds no socket to, any other interface (Wi-Fi, a lab network).
  - No multicast discovery: the participant announces itself to the static peers alone (this
    host, for its own processes, and {', '.join(peers)}) and listens for discovery on {address}
    only, so that a participant on another network never learns of it.
  - Shared memory between processes of this host ({shm_segment // 1048576} MiB segments: colour images fit).
  - {socket_buffer // 1048576} MiB socket buffers: a 640x480 bgr8 image (900 KiB) travels in fragments,
    and best effort loses an image whole when one fragment is lost.

  Use it in every dhc_ros process (and every ROS process that must reach the other host) of
  this host, with the ROS discovery variables out of the way:

      export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
      export FASTRTPS_DEFAULT_PROFILES_FILE=/path/to/this.xml

  This is not authentication (the PyPI Fast DDS has no security plugins). Linux accepts a
  packet for {address} on any interface: load the firewall rule that `dhc link-profile
  (with nftables)` writes, or another host that routes to {address} can still publish.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>dhc_shm</transport_id>
      <type>SHM</type>
      <segment_size>{shm_segment}</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>dhc_link</transport_id>
      <type>UDPv4</type>
      <sendBufferSize>{socket_buffer}</sendBufferSize>
      <receiveBufferSize>{socket_buffer}</receiveBufferSize>
      <interfaceWhiteList>
        <address>{address}</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="dhc_ros_link" is_default_profile="true">
    <rtps>
      <builtin>
        <metatrafficUnicastLocatorList>
          {locator(address)}
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          {peer_list}
        </initialPeersList>
      </builtin>
      <defaultUnicastLocatorList>
        {locator(address)}
      </defaultUnicastLocatorList>
      <userTransports>
        <transport_id>dhc_shm</transport_id>
        <transport_id>dhc_link</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
'''
