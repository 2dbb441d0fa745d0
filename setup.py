"""Setup for the dhc_ros ament_python package."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'dhc_ros'


def _requirements(name: str) -> list[str]:
    with open(name) as f:
        return [line.split('#')[0].strip() for line in f if line.split('#')[0].strip()]


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        # requirements-tools.txt: what `dhc` names when a tool's package is missing.
        ('share/' + package_name, ['package.xml', 'requirements-tools.txt']),
        ('share/' + package_name + '/config',
         glob('config/*.yaml') + glob('config/*.xml') + glob('config/*.rviz')),
        # The real-robot parameter set: dhc.launch.py's default with sim:=false.
        ('share/' + package_name + '/config/robot', glob('config/robot/*.yaml')),
        # sim_node's world files (world_file: l_route finds config/worlds/l_route.yaml).
        ('share/' + package_name + '/config/worlds', glob('config/worlds/*.yaml')),
        # `dhc experiments convergence --vehicle NAME=FILE` inputs that docs/convergence.md measures.
        ('share/' + package_name + '/config/experiments', glob('config/experiments/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py') + glob('launch/*.launch.xml')),
    ],
    install_requires=['setuptools'],
    # pip install .[tools]: the same packages as requirements-tools.txt (colcon ignores extras).
    extras_require={'tools': _requirements('requirements-tools.txt')},
    zip_safe=True,
    maintainer='dhc_ros maintainers',
    maintainer_email='maintainers@dhc-ros.dev',
    description='Direct homography control for holonomic vehicles (ROS 2 Jazzy).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller_node = dhc_ros.nodes.controller_node:main',
            'sim_node = dhc_ros.nodes.sim_node:main',
            'tracker_node = dhc_ros.nodes.tracker_node:main',
            'dhc = dhc_ros.cli.main:main',
        ],
    },
)
