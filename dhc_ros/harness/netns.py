"""Test hosts on one machine: Linux network namespaces joined by veth links.

A robot and its companion computer are two hosts on a link; in tests (and `dhc bench link`)
each is a network namespace of its own, made here and removed on exit, so that DDS crosses a
real (virtual) network interface, with its own addresses, routes and link state, and nothing
is sent to the machine's real interfaces: a namespace holds only its loopback and the veth
ends given to it.

The addresses come from 198.18.0.0/15, the block reserved for network benchmark tests (RFC
2544), which no real network routes. Every namespace made here carries the creating
process's id and a count (`dhc<pid>n<k><host>`), so that parallel runs and objects do not
meet, and `close()` removes exactly what this object made. Creating namespaces needs root
(CAP_SYS_ADMIN and CAP_NET_ADMIN): `unavailable_reason()` says why they cannot be made, for
tests to skip with that reason.
"""

from __future__ import annotations

import ipaddress
import itertools
import os
import shutil
import signal
import subprocess
from dataclasses import dataclass

__all__ = ['Link', 'TestHosts', 'set_link_state', 'unavailable_reason']

# RFC 2544's benchmark block: one /24 per link, .1 and .2 for its two ends.
_instances = itertools.count()
_BLOCK = ipaddress.ip_network('198.18.0.0/15')


def _ip(*args: str, netns: str | None = None, check: bool = True) -> subprocess.CompletedProcess:
    argv = ['ip'] + (['-n', netns] if netns else []) + list(args)
    proc = subprocess.run(argv, capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise RuntimeError(f'`{" ".join(argv)}` failed: {proc.stderr.strip() or proc.returncode}')
    return proc


def unavailable_reason() -> str | None:
    """Why network namespaces cannot be made here, or None when they can."""
    if shutil.which('ip') is None:
        return 'the ip command (iproute2) is not installed'
    if os.geteuid() != 0:
        return 'network namespaces need root'
    name = f'dhc{os.getpid()}probe'
    made = _ip('netns', 'add', name, check=False)
    if made.returncode != 0:
        return f'cannot create a network namespace: {made.stderr.strip()}'
    _ip('netns', 'del', name, check=False)
    return None


def set_link_state(netns: str, ifname: str, up: bool) -> None:
    """Bring an interface of a namespace down (the cable pulled) or up again."""
    _ip('link', 'set', ifname, 'up' if up else 'down', netns=netns)


@dataclass(frozen=True)
class Link:
    """A veth link between two hosts: each end's interface name and address."""

    a: str
    b: str
    a_if: str
    b_if: str
    a_addr: str
    b_addr: str
    prefix: int = 24

    def address(self, host: str) -> str:
        """The address of `host` on this link."""
        if host == self.a:
            return self.a_addr
        if host == self.b:
            return self.b_addr
        raise KeyError(f'{host} is not on the link {self.a} - {self.b}')

    def interface(self, host: str) -> str:
        """The interface of `host` on this link."""
        self.address(host)  # KeyError for a host not on it
        return self.a_if if host == self.a else self.b_if


class TestHosts:
    """Named hosts (network namespaces) and links between them; all removed on exit.

    `link(a, b)` joins two hosts, `exec_prefix(host)` runs a command on one, `set_link(link,
    up=False)` pulls the cable.
    """

    __test__ = False  # not a pytest test class, whatever its name

    def __init__(self, names: list[str]):
        if len(set(names)) != len(names) or not names:
            raise ValueError(f'host names must be distinct and at least one, got {names}')
        # Namespace names are global: the PID and a count keep runs and instances apart.
        self._tag = f'dhc{os.getpid()}n{next(_instances)}'
        self._names = list(names)
        self._made: list[str] = []
        self.links: list[Link] = []

    def __enter__(self) -> TestHosts:
        try:
            for name in self._names:
                ns = self.netns(name)
                _ip('netns', 'add', ns)
                self._made.append(ns)
                _ip('link', 'set', 'lo', 'up', netns=ns)
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def names(self) -> list[str]:
        """The hosts' names."""
        return list(self._names)

    def netns(self, host: str) -> str:
        """The network namespace of a host."""
        if host not in self._names:
            raise KeyError(f'no host {host!r}; hosts are {self._names}')
        return f'{self._tag}{host}'

    def link(self, a: str, b: str) -> Link:
        """Join hosts a and b with a veth link, addresses .1 (a) and .2 (b) of a /24 of their own."""
        k = len(self.links)
        net = list(_BLOCK.subnets(new_prefix=24))[k]
        hosts = list(net.hosts())
        # Interface names (at most 15 characters) need only be unique in a namespace: both ends
        # are made in a's, which is this object's own.
        link = Link(a, b, f'dhcl{k}a', f'dhcl{k}b', str(hosts[0]), str(hosts[1]))
        # Both ends are made in a's namespace, then b's end moves: no end ever exists in the
        # root namespace, where it could meet the real interfaces.
        _ip('link', 'add', link.a_if, 'type', 'veth', 'peer', 'name', link.b_if, netns=self.netns(a))
        _ip('link', 'set', link.b_if, 'netns', self.netns(b), netns=self.netns(a))
        for host, ifname, addr in ((a, link.a_if, link.a_addr), (b, link.b_if, link.b_addr)):
            _ip('addr', 'add', f'{addr}/{link.prefix}', 'dev', ifname, netns=self.netns(host))
            _ip('link', 'set', ifname, 'up', netns=self.netns(host))
        self.links.append(link)
        return link

    def set_link(self, link: Link, up: bool) -> None:
        """Bring a link's a end down (the cable cut) or up again; the b end stays as it is."""
        set_link_state(self.netns(link.a), link.a_if, up)

    def exec_prefix(self, host: str) -> list[str]:
        """The argv prefix that runs a command on a host (`ip netns exec`, which execs it: same PID)."""
        return ['ip', 'netns', 'exec', self.netns(host)]

    def close(self) -> None:
        """Remove every namespace made here (their veth ends go with them).

        A process still running in one (a node whose parent died before it could stop it) was
        started here, in a namespace made here: it is killed by its PID, so that nothing
        outlives the hosts. Deleting a namespace alone would leave it running, detached.
        """
        while self._made:
            ns = self._made.pop()
            listed = _ip('netns', 'pids', ns, check=False)
            for pid in listed.stdout.split() if listed.returncode == 0 else ():
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
            _ip('netns', 'del', ns, check=False)
