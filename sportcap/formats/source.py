"""What every reader of a recording hands the pipeline: a `LogSource` (sweeps, poses, sensors).

`sportcap.formats.open_log` recognises a file by its content and returns one of these; each
reader module (ouster, velodyne, rosbag, pcd, lidar_mcap) fills it in. Sweeps are streamed: a
source reads its file again each time `read()` is called, one sweep in memory at a time.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from sportcap.errors import InputError
from sportcap.records import Problem, SensorFrame, SensorPose

Report = Callable[[object], None]  # on_error: takes a sportcap.records.Problem

_BAD_CHARS = re.compile(r"[^A-Za-z0-9_]+")


@dataclass
class LogSource:
    """An opened recording.

    kind: what the file is, in words ("Ouster pcap", "ROS 2 bag (sqlite3)", ...); sensors: the
    sensor names known before reading (the names the sweeps carry, and the keys a calibration
    file uses; empty when only reading tells); poses: sensor poses found in the file (tf,
    metadata, a poses file), possibly for only some sensors; period_ns: the sweep period the
    file's metadata states (None: learn it from the stamps); sweep_count: the sweeps of the
    busiest sensor when cheap to know (a progress bar's total), else None.
    """

    path: str
    kind: str
    reader: Callable[[Report | None], Iterator[SensorFrame]]
    sensors: tuple[str, ...] = ()
    poses: dict[str, SensorPose] = field(default_factory=dict)
    period_ns: int | None = None
    sweep_count: int | None = None

    def read(self, on_error: Report | None = None) -> Iterator[SensorFrame]:
        """The file's sweeps in file order. Problems go to on_error as `sportcap.records.Problem`s
        (str(): "<file>: ...") and reading goes on; with on_error None the first problem that
        loses data raises InputError."""
        return self.reader(on_error)


# kinds of report that lose nothing: noted, never raised, a run that met them is not damaged
NOTES = {"model_fixed", "unstamped", "moving_poses", "bad_transform"}


def reporter(path: str, on_error: Callable | None) -> Callable[[str, str], None]:
    """report(kind, text): hands on_error a `Problem` naming the file (damaged unless its kind is
    one of NOTES); with on_error None a damaging problem raises InputError and a note is dropped."""

    def report(kind: str, text: str) -> None:
        problem = Problem(kind, path, text, damaged=kind not in NOTES)
        if on_error is not None:
            on_error(problem)
        elif problem.damaged:
            raise InputError(str(problem))

    return report


def sensor_name(text: str) -> str:
    """A frame id or model name as a sensor name (a ROS topic component, as the MCAP writer
    needs): 'os_sensor' stays, '/lidar/front' becomes 'lidar_front', 'VLP-16' 'VLP_16'."""
    name = _BAD_CHARS.sub("_", text).strip("_")
    if not name:
        return "lidar"
    return name if name[0].isalpha() else f"s{name}"


def pose_from_quaternion(sensor: str, translation, quaternion_xyzw) -> SensorPose:
    """SensorPose of a translation (3,) and a quaternion (x, y, z, w), as tf and Foxglove give them."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(quaternion_xyzw, np.float64)
    rot = np.eye(3) if not np.any(q) else Rotation.from_quat(q).as_matrix()
    return SensorPose(sensor, np.asarray(translation, np.float64), rot)


def pose_from_matrix(sensor: str, m: np.ndarray) -> SensorPose:
    """SensorPose of a (4, 4) homogeneous transform."""
    m = np.asarray(m, np.float64)
    return SensorPose(sensor, m[:3, 3], m[:3, :3])


def is_identity(pose: SensorPose) -> bool:
    return bool(np.allclose(pose.rotation, np.eye(3)) and np.allclose(pose.translation, 0))


_PCAP_MAGIC = {
    b"\xd4\xc3\xb2\xa1": "<",
    b"\x4d\x3c\xb2\xa1": "<",
    b"\xa1\xb2\xc3\xd4": ">",
    b"\xa1\xb2\x3c\x4d": ">",
}
_PCAPNG_MAGIC = b"\x0a\x0d\x0d\x0a"


def capture_damage(path: str) -> str | None:
    """Where a pcap / pcapng capture is cut short, or None when its records are whole.

    dpkt and ouster-sdk stop quietly at a cut record and hand on the half sweep before it; this
    walks the record (block) lengths alone, without reading the packets, to tell a whole file
    from a cut one.
    """
    import os
    import struct

    size = os.path.getsize(path)
    with open(path, "rb") as f:
        magic = f.read(4)
        if magic in _PCAP_MAGIC:
            order, pos, head, skip = _PCAP_MAGIC[magic], 24, struct.Struct(_PCAP_MAGIC[magic] + "IIII"), 16
        elif magic == _PCAPNG_MAGIC:
            f.seek(4)
            order = "<" if f.read(8)[4:8] == b"\x4d\x3c\x2b\x1a" else ">"  # the section header's byte-order magic
            pos, head, skip = 0, struct.Struct(order + "II"), 0
        else:
            return None
        n = 0
        while pos < size:
            f.seek(pos)
            raw = f.read(head.size)
            if len(raw) < head.size:
                return f"truncated after {n} packets (a {len(raw)}-byte record header at byte {pos})"
            length = head.unpack(raw)[2] + skip if skip else head.unpack(raw)[1]
            if length < head.size or pos + length > size:
                return (
                    f"truncated after {n} packets (the record at byte {pos} needs {length} bytes, "
                    f"{size - pos} are left)"
                )
            pos += length
            n += 1
    return None


def _point_times(cols: dict, stamp_ns: int, n: int) -> np.ndarray:
    """Each point's time after stamp_ns in ns (int64, may be negative), from the drivers' fields."""
    for key in ("t", "time_stamp", "offset_time"):
        if key in cols and cols[key].dtype.kind in "ui":
            return cols[key].astype(np.int64)
    if "time" in cols:
        return np.round(cols["time"].astype(np.float64) * 1e9).astype(np.int64)
    if "timestamp" in cols:
        ts = cols["timestamp"].astype(np.float64)
        absolute_ns = ts if len(ts) and np.nanmax(ts) > 1e14 else ts * 1e9
        return np.round(absolute_ns - stamp_ns).astype(np.int64)
    return np.zeros(n, np.int64)


def columns_frame(sensor: str, stamp_ns: int, cols: dict[str, np.ndarray]) -> SensorFrame:
    """A sweep's point fields by name (a PointCloud2's, a PCD's) as a SensorFrame.

    Fields, as the drivers name them: x y z (metres); intensity, else reflectivity, else i; the
    point's time: t, time_stamp or offset_time (integer ns after stamp_ns), time (float s after
    it), timestamp (absolute, s or ns); the beam: ring, channel or line. Points at exactly
    (0, 0, 0) (no return, in an organised cloud) or not finite are dropped. Negative point times
    move the stamp back to the earliest point, so time offsets stay non-negative.
    """
    n = len(next(iter(cols.values()))) if cols else 0
    if n and not {"x", "y", "z"} <= set(cols):  # a cloud without z would be read flat, silently
        raise ValueError(f"no {', '.join(c for c in 'xyz' if c not in cols)} field (has {', '.join(cols)})")
    xyz = np.empty((n, 3), np.float32)
    for i, c in enumerate("xyz" if n else ""):
        xyz[:, i] = cols[c]
    x, y, z = xyz.T  # column by column: reductions along a 3-wide axis are ten times slower
    keep = np.isfinite(x + y + z) & ((x != 0) | (y != 0) | (z != 0))
    sel = slice(None) if keep.all() else np.flatnonzero(keep)  # most clouds drop nothing: no copies then
    intensity = next((cols[k] for k in ("intensity", "reflectivity", "i") if k in cols), np.zeros(n, np.float32))
    ring = next((cols[k] for k in ("ring", "channel", "line") if k in cols), np.zeros(n, np.uint16))
    t = _point_times(cols, stamp_ns, n)[sel]
    t0 = int(t.min()) if len(t) and t.min() < 0 else 0
    # int64 times and the rings as stored: SensorFrame refuses values that do not fit (ValueError)
    return SensorFrame(sensor, stamp_ns + t0, xyz[sel], intensity[sel].astype(np.float32), t - t0, ring[sel])
