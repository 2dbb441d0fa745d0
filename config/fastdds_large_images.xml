<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for processes that publish colour camera images (dhc_ros).

  Fast DDS, the default RMW of Jazzy, carries a sample between processes of one machine in
  shared memory only if it fits the writer's segment, 512 KiB by default. A 640x480 bgr8 image
  is 900 KiB: it goes over UDP in fragments, and with the sensor-data (best-effort) QoS of
  camera topics a sample that loses one fragment is lost whole. On the development machine a
  subscriber in another process received 64-78 of 295 such images at 30 Hz; with this profile
  on the publisher it received all 295 (docs/tracker.md).

  Use it in the process that PUBLISHES the images (the camera driver, or sim_node with
  encoding bgr8): the segment is the writer's, subscribers need nothing.

      export FASTRTPS_DEFAULT_PROFILES_FILE=/path/to/share/dhc_ros/config/fastdds_large_images.xml

  `python -c "from dhc_ros.params.package_files import config_file; print(config_file('fastdds_large_images.xml'))"`
  prints the installed path.

  UDP stays on the loopback interface (127.0.0.1), as for the three nodes on one robot
  computer. To reach other machines (a remote viewer), delete the interfaceWhiteList element.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>dhc_shm_large</transport_id>
      <type>SHM</type>
      <!-- 16 MiB: a few 1920x1080 bgr8 frames (6 MiB each) in flight at once. -->
      <segment_size>16777216</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>dhc_udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="dhc_ros_large_images" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>dhc_shm_large</transport_id>
        <transport_id>dhc_udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
