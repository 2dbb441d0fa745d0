"""rosbag2 tools on the pure-Python rosbags library: record, play, offline processing, info.

The bags are ordinary rosbag2 bags (metadata version 9, as rosbag2 on Jazzy writes them) in
MCAP or sqlite3 storage. `storage` holds the reader and writer helpers and no rclpy import, so
`info` and `process` run without DDS; `record` and `play` are thin rclpy shells around them.
"""
