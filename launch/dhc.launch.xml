<!-- Direct homography control: tracker_node and controller_node, and sim_node with sim:=true.
     The same nodes, arguments and parameters as dhc.launch.py (see its docstring):
       ros2 launch dhc_ros dhc.launch.xml sim:=true
       ros2 launch dhc_ros dhc.launch.xml sim:=false camera_ns:=/cam cmd_vel:=dhc/cmd_vel -->
<launch>
  <arg name="namespace" default="" description="the nodes' namespace ('': none)"/>
  <arg name="sim" default="true" description="true: also start sim_node; false: the two vision nodes for a real vehicle"/>
  <arg name="params_dir" default="" description="folder of the parameter files (default: config/ with sim:=true, config/robot/ with sim:=false)"/>
  <arg name="camera_ns" default="camera" description="camera/image_raw, camera/camera_info and camera/goal_image are remapped to &lt;camera_ns&gt;/image_raw, ..."/>
  <arg name="cmd_vel" default="cmd_vel" description="the velocity topic (controller output and sim_node input)"/>

  <let name="dhc_params_dir" value="$(if $(var sim) $(find-pkg-share dhc_ros)/config $(find-pkg-share dhc_ros)/config/robot)"/>
  <!-- (equals with an empty string is always false in Jazzy's substitution parser: eval.) -->
  <let name="dhc_params_dir" value="$(var params_dir)" unless="$(eval &quot;'$(var params_dir)' == ''&quot;)"/>

  <node pkg="dhc_ros" exec="tracker_node" namespace="$(var namespace)" output="screen">
    <param from="$(var dhc_params_dir)/tracker.yaml"/>
    <remap from="camera/image_raw" to="$(var camera_ns)/image_raw"/>
    <remap from="camera/camera_info" to="$(var camera_ns)/camera_info"/>
    <remap from="camera/goal_image" to="$(var camera_ns)/goal_image"/>
  </node>
  <node pkg="dhc_ros" exec="controller_node" namespace="$(var namespace)" output="screen">
    <param from="$(var dhc_params_dir)/controller.yaml"/>
    <remap from="cmd_vel" to="$(var cmd_vel)"/>
  </node>
  <node pkg="dhc_ros" exec="sim_node" namespace="$(var namespace)" output="screen" if="$(var sim)">
    <param from="$(var dhc_params_dir)/sim.yaml"/>
    <remap from="camera/image_raw" to="$(var camera_ns)/image_raw"/>
    <remap from="camera/image_raw/compressed" to="$(var camera_ns)/image_raw/compressed"/>
    <remap from="camera/camera_info" to="$(var camera_ns)/camera_info"/>
    <remap from="camera/goal_image" to="$(var camera_ns)/goal_image"/>
    <remap from="cmd_vel" to="$(var cmd_vel)"/>
  </node>
</launch>
