"""File formats sportcap reads and writes.

- `sportcap.formats.lidar_mcap`: multi-LiDAR logs in MCAP (ROS 2 PointCloud2 per sensor, sensor
  poses on /tf), a streaming writer and a tolerant streaming reader.
"""
