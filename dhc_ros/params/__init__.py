"""The nodes' parameters, defined once per node and read without ROS (see table.py)."""
