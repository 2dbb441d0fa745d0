<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for a host whose DDS must talk only over one link: the robot, or its
  companion computer, on the cable between them (dhc_ros, docs/two-hosts.md). Written by
  `dhc link-profile` for this host at 192.168.50.1 and its peers 192.168.50.2 (XML comments
  cannot hold the command line: it has double hyphens).

  - UDP only on this host's address on the link, 192.168.50.1 (interfaceWhiteList): DDS sends
    nothing on, and binds no socket to, any other interface (Wi-Fi, a lab network).
  - No multicast discovery: the participant announces itself to the static peers alone (this
    host, for its own processes, and 192.168.50.2) and listens for discovery on 192.168.50.1
    only, so that a participant on another network never learns of it.
  - Shared memory between processes of this host (16 MiB segments: colour images fit).
  - 4 MiB socket buffers: a 640x480 bgr8 image (900 KiB) travels in fragments,
    and best effort loses an image whole when one fragment is lost.

  Use it in every dhc_ros process (and every ROS process that must reach the other host) of
  this host, with the ROS discovery variables out of the way:

      export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
      export FASTRTPS_DEFAULT_PROFILES_FILE=/path/to/this.xml

  This is not authentication (the PyPI Fast DDS has no security plugins). Linux accepts a
  packet for 192.168.50.1 on any interface: load the firewall rule that `dhc link-profile
  (with nftables)` writes, or another host that routes to 192.168.50.1 can still publish.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>dhc_shm</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>dhc_link</transport_id>
      <type>UDPv4</type>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
      <interfaceWhiteList>
        <address>192.168.50.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="dhc_ros_link" is_default_profile="true">
    <rtps>
      <builtin>
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>192.168.50.1</address></udpv4></locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>192.168.50.1</address></udpv4></locator>
          <locator><udpv4><address>192.168.50.2</address></udpv4></locator>
        </initialPeersList>
      </builtin>
      <defaultUnicastLocatorList>
        <locator><udpv4><address>192.168.50.1</address></udpv4></locator>
      </defaultUnicastLocatorList>
      <userTransports>
        <transport_id>dhc_shm</transport_id>
        <transport_id>dhc_link</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
