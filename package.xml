<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dhc_ros</name>
  <version>0.1.0</version>
  <description>Direct homography control for highly maneuverable (holonomic) vehicles: feature tracker, direct homography controller and a kinematic camera simulator.</description>
  <maintainer email="maintainers@dhc-ros.dev">dhc_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- What the robot's nodes and launch files need, all apt packages on Ubuntu Noble:
       rosdep install (README, "Install") installs them. test/test_packaging.py
       checks that every third-party import of the nodes' layers (core, msgs, params, behavior,
       nodes) and of launch/ has its key here, and test/test_rosdep.py that every key resolves
       for jazzy on ubuntu:noble without pip (pip keys fail under PEP 668 there).
       The tools (dhc demo, bag, experiments, bench: rosbags, matplotlib, Dask, ...) are not
       robot dependencies: requirements-tools.txt, installed with pip in a virtual environment
       (README, "Install"). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rmw_fastrtps_cpp</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <!-- rclpy.lifecycle: the managed controller_node and tracker_node. -->
  <exec_depend>lifecycle_msgs</exec_depend>
  <!-- sim_node publishes /tf and /tf_static where tf2_msgs is importable (not in the PyPI wheels). -->
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- sim_node's texture photographs (skimage.data). -->
  <exec_depend>python3-skimage</exec_depend>
  <!-- launch/dhc.launch.py and dhc.launch.xml, and the `ros2 launch` verb. -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>launch_xml</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <!-- The tests' apt packages; the PyPI-only ones (rosbags, mcap, Dask) are in
       requirements-dev.txt and requirements-tools.txt. -->
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-matplotlib</test_depend>
  <test_depend>python3-psutil</test_depend>
  <test_depend>python3-tqdm</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
