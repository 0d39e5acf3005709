"""Multi-LiDAR logs in MCAP: a streaming writer and a tolerant streaming reader.

What `LidarMcapWriter` writes, so that Foxglove, rerun and ROS 2 tools open it as is:

- `/lidar/<sensor>/points`: ROS 2 `sensor_msgs/msg/PointCloud2` (CDR), one message a sweep, fields
  x, y, z, intensity (FLOAT32), t (UINT32, ns after header.stamp, Ouster's convention) and
  ring (UINT16), packed in 22 bytes a point; header.frame_id is the sensor name, header.stamp the
  sweep's stamp; points are in the SENSOR frame.
- `/lidar/<sensor>/labels` (simulated logs only): PointCloud2 with fields player and part (INT16),
  one row per point of the points message with the same stamp.
- `/tf`: `foxglove.FrameTransform` (JSON) venue -> sensor for every sensor, at the first frame and
  again every 10 s of log time, so a viewer that seeks still finds the poses.
- Metadata records "sportcap.sensors" (a JSON pose per sensor) and "sportcap.session" (the
  caller's key/values), written at the start so a streaming reader finds them early.

Log time = publish time = the scan stamp. Chunks are zstd (default) or lz4 compressed on worker
threads.

`read` streams any MCAP with ROS 2 PointCloud2 or foxglove.PointCloud topics one chunk at a time,
in log-time order, checks chunk and data-section CRCs, and reports damage through `on_error` as
`Problem`s (or raises `LidarLogError`) instead of stopping silently.

The modules, by concern:

- `schema`: frame names, topics, the PointCloud2 definition and FrameTransform JSON schema, the
  point layouts.
- `pointcloud`: PointCloud2 CDR encoding and decoding, foxglove.PointCloud decoding (why the CDR is
  not mcap_ros2's is said there, with its measurement).
- `writer`: `LidarMcapWriter` over `_ChunkedWriter` (why not mcap's Writer is said there).
- `stream`: the MCAP record stream that survives damage (why not mcap's readers is said there).
- `reader`: `read`, `read_poses`, `sweep_count`: channels classified, sweeps joined with their
  labels, problems reported.
"""

from sportcap.formats.lidar_mcap.reader import (
    LidarLogError,
    read,
    read_poses,
    sweep_count,
)
from sportcap.formats.lidar_mcap.schema import (
    _LIBRARY as _LIBRARY,  # formats.recognise knows our logs by it
)
from sportcap.formats.lidar_mcap.schema import (
    FRAME_TRANSFORM_JSON_SCHEMA,
    PARENT_FRAME,
    POINTCLOUD2_DEFINITION,
    TF_PERIOD_NS,
    TF_TOPIC,
)
from sportcap.formats.lidar_mcap.writer import LidarMcapWriter

__all__ = [
    "FRAME_TRANSFORM_JSON_SCHEMA",
    "PARENT_FRAME",
    "POINTCLOUD2_DEFINITION",
    "TF_PERIOD_NS",
    "TF_TOPIC",
    "LidarLogError",
    "LidarMcapWriter",
    "read",
    "read_poses",
    "sweep_count",
]
