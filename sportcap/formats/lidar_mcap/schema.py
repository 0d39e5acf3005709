"""What a sportcap LiDAR log holds: frame names, topics, message schemas and point layouts."""

from __future__ import annotations

import numpy as np

PARENT_FRAME = "venue"
TF_TOPIC = "/tf"
TF_PERIOD_NS = 10_000_000_000
_MAGIC = b"\x89MCAP0\r\n"
_MAX_CHUNK = 1 << 31  # larger "uncompressed sizes" are corruption, not data
_LIBRARY = "sportcap.formats.lidar_mcap"  # the Header's library field: how open_log recognises our logs


def _quat_from_matrix(r: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix, w >= 0; branches on the largest term for stability."""
    t = np.trace(r)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = ((r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s)
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        v = [0.0, 0.0, 0.0]
        v[i] = 0.25 * s
        v[j] = (r[j, i] + r[i, j]) / s
        v[k] = (r[k, i] + r[i, k]) / s
        q = (*v, (r[k, j] - r[j, k]) / s)
    q = np.asarray(q) * (1.0 if q[3] >= 0 else -1.0)
    return tuple(float(c) for c in q / np.linalg.norm(q))


def _matrix_from_quat(x: float, y: float, z: float, w: float) -> np.ndarray:
    """(3, 3) rotation of a quaternion; a zero quaternion (an unset protobuf field) is identity."""
    q = np.array([x, y, z, w], dtype=np.float64)
    n = np.linalg.norm(q)
    if n == 0:
        return np.eye(3)
    x, y, z, w = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


# mcap_ros2 and Foxglove need the whole definition: the message, then every nested type. mcap_ros2
# ships no definitions; rosbags' typestore generates an equivalent one (generate_msgdef) in another
# spelling (qualified nested names, no blank lines), which would change every log's bytes.
POINTCLOUD2_DEFINITION = """\
std_msgs/Header header
uint32 height
uint32 width
PointField[] fields
bool is_bigendian
uint32 point_step
uint32 row_step
uint8[] data
bool is_dense

================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id

================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec

================================================================================
MSG: sensor_msgs/PointField
uint8 INT8    = 1
uint8 UINT8   = 2
uint8 INT16   = 3
uint8 UINT16  = 4
uint8 INT32   = 5
uint8 UINT32  = 6
uint8 FLOAT32 = 7
uint8 FLOAT64 = 8
string name
uint32 offset
uint8  datatype
uint32 count
"""


def _vector_schema(title: str, keys: str) -> dict:
    return {
        "title": title,
        "type": "object",
        "properties": {k: {"type": "number"} for k in keys},
        "required": list(keys),
    }


# Foxglove's published JSON schema for foxglove.FrameTransform (descriptions shortened).
FRAME_TRANSFORM_JSON_SCHEMA = {
    "title": "foxglove.FrameTransform",
    "description": "A transform between two reference frames in 3D space",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
            },
            "description": "Timestamp of transform",
        },
        "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
        "child_frame_id": {"type": "string", "description": "Name of the child frame"},
        "translation": _vector_schema("foxglove.Vector3", "xyz"),
        "rotation": _vector_schema("foxglove.Quaternion", "xyzw"),
    },
    "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
}

# PointField datatypes (ROS) and foxglove.NumericType, as little-endian numpy codes.
_ROS_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
_FOXGLOVE_TYPES = {1: "u1", 2: "i1", 3: "u2", 4: "i2", 5: "u4", 6: "i4", 7: "f4", 8: "f8"}
_FOXGLOVE_TYPE_NAMES = {"UINT8": 1, "INT8": 2, "UINT16": 3, "INT16": 4, "UINT32": 5, "INT32": 6,
                        "FLOAT32": 7, "FLOAT64": 8}

_POINT_FIELDS = (("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 12, 7), ("t", 16, 6), ("ring", 20, 4))
_POINT_DTYPE = np.dtype(
    {
        "names": [f[0] for f in _POINT_FIELDS],
        "formats": ["<" + _ROS_TYPES[f[2]] for f in _POINT_FIELDS],
        "offsets": [f[1] for f in _POINT_FIELDS],
        "itemsize": 22,
    }
)
_LABEL_FIELDS = (("player", 0, 3), ("part", 2, 3))
_LABEL_STEP = 4
