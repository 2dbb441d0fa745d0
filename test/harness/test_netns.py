"""netns: test hosts in network namespaces, joined by veth links, gone afterwards."""

import subprocess
import sys
import time

import pytest

from dhc_ros.harness import netns
from dhc_ros.harness.netns import TestHosts

REASON = netns.unavailable_reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=f'no test hosts here: {REASON}')

# Sends one UDP datagram and waits for the echo; exit 0 if it came back.
ECHO = '''
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.settimeout(1.0)
try:
    s.sendto(b'ping', (sys.argv[1], 9999))
    sys.exit(0 if s.recvfrom(16)[0] == b'ping' else 1)
except OSError:
    sys.exit(1)
'''
SERVER = '''
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind((sys.argv[1], 9999))
print('ready', flush=True)
while True:
    data, peer = s.recvfrom(16)
    s.sendto(data, peer)
'''


def pids(ns: str) -> list[str]:
    out = subprocess.run(['ip', 'netns', 'pids', ns], capture_output=True, text=True, check=True)
    return out.stdout.split()


def namespaces() -> set[str]:
    out = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True, check=True).stdout
    return {line.split()[0] for line in out.splitlines() if line.strip()}


def test_two_hosts_reach_each_other_over_their_link_until_it_is_cut():
    with TestHosts(['robot', 'companion']) as hosts:
        link = hosts.link('robot', 'companion')
        on = hosts.exec_prefix
        server = subprocess.Popen(on('companion') + [sys.executable, '-c', SERVER, link.b_addr],
                                  stdout=subprocess.PIPE, text=True)
        try:
            assert server.stdout.readline().strip() == 'ready'

            def ping() -> int:
                return subprocess.run(on('robot') + [sys.executable, '-c', ECHO, link.b_addr]).returncode

            assert ping() == 0
            hosts.set_link(link, up=False)
            assert ping() != 0
            hosts.set_link(link, up=True)
            assert ping() == 0
        finally:
            server.kill()
            server.wait()
        made = {hosts.netns('robot'), hosts.netns('companion')}
        assert made <= namespaces()
    assert not made & namespaces()


def test_a_host_sees_only_its_loopback_and_its_link_ends():
    with TestHosts(['a', 'b', 'c']) as hosts:
        ab, ac = hosts.link('a', 'b'), hosts.link('a', 'c')
        assert ab.a_addr.rsplit('.', 1)[0] != ac.a_addr.rsplit('.', 1)[0]  # a /24 of its own per link
        out = subprocess.run(['ip', '-n', hosts.netns('a'), '-o', 'link'], capture_output=True, text=True,
                             check=True).stdout
        names = sorted(line.split(':')[1].strip().split('@')[0] for line in out.splitlines())
        assert names == sorted(['lo', ab.a_if, ac.a_if])
        assert ab.address('b') == ab.b_addr and ab.interface('b') == ab.b_if
        with pytest.raises(KeyError, match="c is not on the link"):
            ab.interface('c')


def test_two_sets_of_hosts_in_one_process_do_not_share_a_namespace():
    with TestHosts(['robot']) as one, TestHosts(['robot']) as two:
        assert one.netns('robot') != two.netns('robot')
        assert {one.netns('robot'), two.netns('robot')} <= namespaces()


def test_host_names_must_be_distinct():
    with pytest.raises(ValueError, match='distinct'):
        TestHosts(['robot', 'robot'])


def test_a_process_left_running_on_a_host_is_stopped_with_it():
    with TestHosts(['robot']) as hosts:
        orphan = subprocess.Popen(hosts.exec_prefix('robot') + ['sleep', '600'], start_new_session=True)
        # `ip netns exec` enters the namespace a moment after it starts (later under load).
        deadline = time.monotonic() + 10.0
        while str(orphan.pid) not in pids(hosts.netns('robot')) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert str(orphan.pid) in pids(hosts.netns('robot'))
    assert orphan.wait(timeout=5) == -9
