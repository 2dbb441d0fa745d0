"""Setup for the dhc_ros ament_python package."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'dhc_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')),
    ],
    install_requires=['setuptools'],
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
