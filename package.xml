<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dhc_ros</name>
  <version>0.1.0</version>
  <description>Direct homography control for highly maneuverable (holonomic) vehicles: feature tracker, direct homography controller and a kinematic camera simulator.</description>
  <maintainer email="maintainers@dhc-ros.dev">dhc_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every third-party import of dhc_ros/ (runtime) and test/ (tests) has its rosdep key
       here; test/test_packaging.py checks it. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rmw_fastrtps_cpp</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- rosbags is on PyPI only: the rosdep key installs it with pip. -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-skimage</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- The Dask cluster of dhc experiments (scheduler option); python3-dask brings the
       `dask scheduler` and `dask worker` commands. -->
  <exec_depend>python3-dask</exec_depend>
  <exec_depend>python3-distributed</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- PyPI only (pip keys): the tests read MCAP bags back with the reference reader. -->
  <test_depend>python3-mcap-pip</test_depend>
  <test_depend>python3-mcap-ros2-support-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
