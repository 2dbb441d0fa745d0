"""Direct homography control: tracker_node and controller_node, and sim_node with sim:=true.

    ros2 launch dhc_ros dhc.launch.py sim:=true                      # the simulated vehicle
    ros2 launch dhc_ros dhc.launch.py sim:=false camera_ns:=/cam cmd_vel:=dhc/cmd_vel

Arguments (dhc.launch.xml takes the same):
    namespace   the nodes' namespace ('': none), e.g. /robot1
    sim         true: also start sim_node (the kinematic simulator with its camera); false: the
                two vision nodes for a real vehicle
    params_dir  folder of tracker.yaml, controller.yaml (and sim.yaml); default: the installed
                config/ with sim:=true, config/robot/ (the real-robot set) with sim:=false
    camera_ns   where camera/image_raw, camera/camera_info and camera/goal_image live: they
                are remapped to <camera_ns>/image_raw, ... (default: camera, in the namespace)
    cmd_vel     the velocity topic, remapped at both ends (controller output, sim_node input)
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

ARGUMENTS = (
    ('namespace', '', "the nodes' namespace ('': none)"),
    ('sim', 'true', 'true: also start sim_node; false: the two vision nodes for a real vehicle'),
    ('params_dir', '', 'folder of the parameter files (default: config/ with sim:=true, config/robot/ '
                       'with sim:=false)'),
    ('camera_ns', 'camera', 'camera/image_raw, camera/camera_info and camera/goal_image are remapped '
                            'to <camera_ns>/image_raw, ...'),
    ('cmd_vel', 'cmd_vel', 'the velocity topic (controller output and sim_node input)'),
)


def _truth(text: str) -> bool:
    value = text.strip().lower()
    if value not in ('true', 'false'):
        raise ValueError(f"sim must be true or false, got '{text}'")
    return value == 'true'


def _nodes(context):
    arg = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    sim = _truth(arg['sim'])
    share = get_package_share_directory('dhc_ros')
    default_dir = os.path.join(share, 'config') if sim else os.path.join(share, 'config', 'robot')
    params_dir = arg['params_dir'] or default_dir
    camera = arg['camera_ns']
    cameras = [(f'camera/{t}', f'{camera}/{t}') for t in ('image_raw', 'camera_info', 'goal_image')]

    def node(executable, params_file, remappings):
        path = os.path.join(params_dir, params_file)
        if not os.path.isfile(path):
            raise FileNotFoundError(f'{executable}: no parameter file {path} (params_dir)')
        return Node(package='dhc_ros', executable=executable, namespace=arg['namespace'],
                    parameters=[path], remappings=remappings, output='screen')

    nodes = [node('tracker_node', 'tracker.yaml', cameras),
             node('controller_node', 'controller.yaml', [('cmd_vel', arg['cmd_vel'])])]
    if sim:
        # sim_node also publishes camera/image_raw/compressed: remapped with its raw topic.
        sim_cameras = cameras + [('camera/image_raw/compressed', f'{camera}/image_raw/compressed')]
        nodes.append(node('sim_node', 'sim.yaml', sim_cameras + [('cmd_vel', arg['cmd_vel'])]))
    return nodes


def generate_launch_description():
    return LaunchDescription([DeclareLaunchArgument(name, default_value=default, description=text)
                              for name, default, text in ARGUMENTS] + [OpaqueFunction(function=_nodes)])
