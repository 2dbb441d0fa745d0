"""Thin rclpy shells around dhc_ros.core."""
