"""Test-wide set-up: DDS stays on localhost and this pytest process has its own domain."""

import os

from dhc_ros.system.ros_domain import isolate_dds

# Before any rclpy context exists, so every node and child process of this run uses it.
DOMAIN_ID = isolate_dds(os.environ)
