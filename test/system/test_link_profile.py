"""link: the Fast DDS profile and firewall rule of a host on the robot-companion link."""

import xml.etree.ElementTree as ET

import pytest

from dhc_ros.cli.main import main
from dhc_ros.params.package_files import config_file
from dhc_ros.system.link_profile import LINK_EXAMPLE, LINK_PROFILE, link_firewall, link_profile

NS = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def addresses(root, path):
    return [e.text for e in root.findall(path + '/f:locator/f:udpv4/f:address', NS)]


def test_the_profile_keeps_dds_on_the_link_address_with_static_peers_and_no_multicast():
    root = ET.fromstring(link_profile('10.1.2.3', ['10.1.2.4', '10.1.2.5']))
    udp = root.find("f:transport_descriptors/f:transport_descriptor[f:type='UDPv4']", NS)
    assert [a.text for a in udp.findall('f:interfaceWhiteList/f:address', NS)] == ['10.1.2.3']
    rtps = root.find('f:participant/f:rtps', NS)
    assert rtps.find('f:useBuiltinTransports', NS).text == 'false'
    assert addresses(rtps, 'f:builtin/f:metatrafficUnicastLocatorList') == ['10.1.2.3']
    assert addresses(rtps, 'f:defaultUnicastLocatorList') == ['10.1.2.3']
    # Its own address too: the host's own processes discover each other through it.
    assert addresses(rtps, 'f:builtin/f:initialPeersList') == ['10.1.2.3', '10.1.2.4', '10.1.2.5']
    assert rtps.find('f:builtin/f:metatrafficMulticastLocatorList', NS) is None
    assert root.find('f:participant', NS).get('is_default_profile') == 'true'


def test_the_shipped_profile_is_the_one_link_profile_writes_for_the_example_addresses():
    assert config_file(LINK_PROFILE).read_text() == link_profile(**LINK_EXAMPLE)


@pytest.mark.parametrize('address, peers, words', [
    ('10.0.0.300', ['10.0.0.2'], "address '10.0.0.300' is not an IPv4 address"),
    ('10.0.0.1', ['robot.local'], "peer 'robot.local' is not an IPv4 address"),
    ('10.0.0.1', [], 'at least one peer'),
    ('10.0.0.1', ['10.0.0.1'], "own address, not a peer"),
    ('10.0.0.1</address><x>', ['10.0.0.2'], 'is not an IPv4 address'),
])
def test_bad_addresses_are_refused_by_name(address, peers, words):
    with pytest.raises(ValueError, match=words):
        link_profile(address, peers)


def test_the_firewall_drops_packets_for_the_link_address_from_other_interfaces_but_not_lo():
    rules = link_firewall('10.1.2.3', 'eth1')
    assert 'ip daddr 10.1.2.3 iifname != { "eth1", "lo" } drop' in rules
    # Loading it twice replaces the table instead of adding a second rule.
    assert rules.index('delete table inet dhc_ros_link') < rules.index('chain input')
    with pytest.raises(ValueError, match="'eth1; drop' is not an interface name"):
        link_firewall('10.1.2.3', 'eth1; drop')


def test_the_command_writes_both_files_or_refuses_with_a_reason(tmp_path, capsys):
    profile, rules = tmp_path / 'robot.xml', tmp_path / 'robot.nft'
    assert main(['link-profile', '--address', '10.1.2.3', '--peer', '10.1.2.4', '--out', str(profile),
                 '--nftables', str(rules), '--interface', 'eth1']) == 0
    assert profile.read_text() == link_profile('10.1.2.3', ['10.1.2.4'])
    assert rules.read_text() == link_firewall('10.1.2.3', 'eth1')
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE=' in capsys.readouterr().err
    assert main(['link-profile', '--address', '10.1.2.3', '--peer', '10.1.2.4', '--nftables', 'x.nft']) == 2
    assert '--nftables and --interface go together' in capsys.readouterr().err
    bad = tmp_path / 'n.xml'
    assert main(['link-profile', '--address', 'nope', '--peer', '10.1.2.4', '--out', str(bad)]) == 2
    assert not bad.exists()
