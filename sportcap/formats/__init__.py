"""File formats sportcap reads and writes.

- `sportcap.formats.lidar_mcap`: multi-LiDAR logs in MCAP (ROS 2 PointCloud2 per sensor, sensor
  poses on /tf), a streaming writer and a tolerant streaming reader: the project's own log.
- Recordings of real sensors, read into the same SensorFrames: `ouster` (pcap + metadata JSON,
  OSF), `velodyne` (pcap), `rosbag` (ROS 1 bags, ROS 2 bags, MCAP of ROS messages), `pcd` (a
  .pcd file or a folder of them). `open_log` recognises which by content, not by name.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

from sportcap.errors import InputError
from sportcap.formats.source import LogSource

__all__ = ["LogSource", "open_log", "recognise"]

_PCAP = (b"\xd4\xc3\xb2\xa1", b"\xa1\xb2\xc3\xd4", b"\x4d\x3c\xb2\xa1", b"\xa1\xb2\x3c\x4d")
_PCAPNG = b"\x0a\x0d\x0d\x0a"
_MCAP = b"\x89MCAP0\r\n"
_SQLITE = b"SQLite format 3\x00"
_ROSBAG1 = b"#ROSBAG V2.0\n"
_OSF = b"OSF$"  # the FlatBuffers file identifier after OSF's size prefix and root offset
_PCD_KEYS = (b"VERSION", b"FIELDS")
READS = "pcap / pcapng (Ouster with its JSON, Velodyne), OSF, MCAP, ROS 1 and ROS 2 bags, PCD"


def recognise(path: str | os.PathLike) -> str:
    """What a file or folder is, by its content: 'pcap', 'mcap', 'sqlite', 'ros1', 'osf', 'pcd',
    'rosbag2' (a folder with metadata.yaml), 'pcd-folder', or InputError naming what it is."""
    p = Path(path)
    if p.is_dir():
        if (p / "metadata.yaml").is_file():
            return "rosbag2"
        if any(f.suffix.lower() == ".pcd" for f in p.iterdir()):
            return "pcd-folder"
        raise InputError(
            f"{p}: a folder that is neither a ROS 2 bag (no metadata.yaml) nor a PCD sequence (no .pcd files)"
        )
    try:
        with open(p, "rb") as f:
            head = f.read(4096)
    except OSError as e:
        raise InputError(f"{p}: cannot be read ({e.strerror or e})") from None
    if head[:4] in _PCAP or head[:4] == _PCAPNG:
        return "pcap"
    if head.startswith(_MCAP):
        return "mcap"
    if head.startswith(_SQLITE):
        return "sqlite"
    if head.startswith(_ROSBAG1):
        return "ros1"
    if head[8:12] == _OSF:
        return "osf"
    lines = [ln.strip() for ln in head.splitlines() if ln.strip() and not ln.startswith(b"#")]
    if lines and lines[0].split(b" ")[0] in _PCD_KEYS:
        return "pcd"
    raise InputError(f"{p}: not a recording sportcap reads ({_describe(head)}); it reads {READS}")


def _describe(head: bytes) -> str:
    if not head:
        return "an empty file"
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        return f"binary data starting {head[:8].hex(' ')}"
    first = text.strip().splitlines()[0][:40] if text.strip() else ""
    if text.lstrip().startswith("{"):
        return (
            "a JSON file; an Ouster pcap's metadata JSON goes with --metadata, or beside the pcap under its name"
        )
    return f"text starting {first!r}"


def _bag_folder(file: Path) -> Path | None:
    """The rosbag2 folder a storage file (.db3, .mcap) belongs to, when its metadata.yaml is beside it."""
    meta = file.parent / "metadata.yaml"
    return file.parent if meta.is_file() and file.name in meta.read_text(errors="replace") else None


def _ros_mcap(path: Path) -> bool:
    """Whether an MCAP file holds ROS messages written by other tools (else: sportcap's own log,
    or Foxglove messages, both lidar_mcap's)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    from sportcap.formats import lidar_mcap

    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            header = reader.get_header()
            if header.library.startswith(lidar_mcap._LIBRARY):
                return False
            summary = reader.get_summary()
    except (McapError, OSError, ValueError, EOFError, struct.error):
        return False  # a damaged file: lidar_mcap's tolerant reader says what is wrong
    if summary is None:
        return header.profile in ("ros1", "ros2")
    return bool({c.message_encoding for c in summary.channels.values()} & {"cdr", "ros1"})


def _lidar_mcap(path: str) -> LogSource:
    from sportcap.formats import lidar_mcap

    return LogSource(
        path,
        "MCAP",
        lambda on_error: lidar_mcap.read(path, on_error=on_error),
        (),
        lidar_mcap.read_poses(path),
        None,
        lidar_mcap.sweep_count(path),
    )


def open_log(
    path: str | os.PathLike, metadata: list[str] | None = None, period_ns: int | None = None
) -> LogSource:
    """Open any recording sportcap reads, recognised by content (see `recognise`).

    metadata: an Ouster pcap's JSON file(s) (default: the JSON beside it), or a PCD sequence's
    poses file; period_ns: a PCD sequence's frame period where its files carry no times.
    """
    from sportcap.formats import ouster, pcd, rosbag, velodyne

    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file or folder")
    kind = recognise(p)
    if kind == "pcap":
        if metadata or ouster.metadata_beside(p):
            return ouster.open_log(p, metadata)
        if velodyne.is_velodyne(os.fspath(p)):
            return velodyne.open_log(p)
        raise InputError(
            f"{p}: a capture with no Velodyne data packets; an Ouster capture needs its metadata JSON "
            f"({p.with_suffix('.json').name} beside it, or --metadata PATH)"
        )
    if kind == "osf":
        return ouster.open_log(p, osf=True)
    if kind in ("pcd", "pcd-folder"):
        return pcd.open_log(p, metadata, period_ns)
    if kind == "ros1":
        return rosbag.open_log(p, "ros1")
    if kind == "rosbag2":
        return rosbag.open_log(p, "rosbag2")
    folder = _bag_folder(p)
    if folder is not None:
        return rosbag.open_log(folder, "rosbag2")
    if kind == "sqlite":
        raise InputError(f"{p}: a rosbag2 sqlite3 file without its metadata.yaml beside it; pass the bag's folder")
    if _ros_mcap(p):
        return rosbag.open_log(p, "mcap")
    return _lidar_mcap(os.fspath(p))
