"""ROS recordings: ROS 1 bags, ROS 2 bags (sqlite3 or MCAP storage), and MCAP files of ROS 1
(`ros1msg`) or ROS 2 (`cdr`) messages.

rosbags reads the bags and deserialises every message (bags and MCAP alike), with the types the
file embeds, else ROS 2 Humble's / ROS 1 Noetic's plus velodyne_msgs; the mcap library reads a
bare MCAP file's records. What is read:

- `sensor_msgs/PointCloud2`, as the drivers publish it, organised (height > 1, row padding
  allowed) or not, any byte order: x y z (FLOAT32 or FLOAT64); intensity (else reflectivity);
  per-point time from `t` (UINT32 ns after header.stamp: ouster-ros's padded 48-byte points),
  `time` (FLOAT32 s after header.stamp: ros-drivers/velodyne's 22-byte points, negative times
  allowed), `time_stamp` (UINT32 ns: nebula / Autoware), `offset_time` (UINT32 ns: Livox) or
  `timestamp` (FLOAT64 absolute, s or ns: Hesai's and RoboSense's drivers); the beam from `ring`,
  `channel` (nebula) or `line` (Livox). Returns at exactly (0, 0, 0) (the drivers' "no return"
  in an organised cloud) and non-finite ones are dropped.
- `velodyne_msgs/VelodyneScan` (the Velodyne driver's raw packets), decoded by velodyne-decoder
  as sportcap.formats.velodyne decodes pcaps, stamped on the packets' ROS clock.
- `tf2_msgs/TFMessage` on /tf_static (all of it) and /tf (the first second: a moving platform's
  later motion is not followed), and foxglove.FrameTransform(s) in JSON in MCAP files: the chain
  from each sensor's frame up to the root of its tree is composed into the sensor's pose in that
  root frame. A frame with no parent in tf has no pose.

A sensor is named after its clouds' header.frame_id (made a valid topic component: '/velodyne'
-> 'velodyne'), or after the topic where two topics share a frame id. stamp_ns is header.stamp,
moved back to the earliest point where relative times are negative; time_offset_ns each point's
time after it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sportcap.errors import InputError
from sportcap.formats import velodyne
from sportcap.formats.source import (
    LogSource,
    Report,
    columns_frame,
    reporter,
    sensor_name,
)
from sportcap.records import SensorFrame, SensorPose

CLOUD = "sensor_msgs/msg/PointCloud2"
VELODYNE_SCAN = "velodyne_msgs/msg/VelodyneScan"
TF = "tf2_msgs/msg/TFMessage"
_FOXGLOVE_TF = ("foxglove.FrameTransform", "foxglove.FrameTransforms")
_SWEEP_TYPES = (CLOUD, VELODYNE_SCAN)
_TF_WINDOW_NS = 1_000_000_000  # how much of /tf poses are taken from
_MAX_CHAIN = 64

# velodyne_msgs is in no rosbags store; a bag recorded without type definitions (rosbag2 before
# Iron) needs it from here. The definition is the driver's interface, not code.
VELODYNE_MSGS = """std_msgs/Header header
VelodynePacket[] packets
================================================================================
MSG: velodyne_msgs/VelodynePacket
builtin_interfaces/Time stamp
uint8[1206] data
"""

# PointField datatypes -> numpy
_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def _ros2_name(name: str) -> str:
    """'sensor_msgs/PointCloud2' (ROS 1, MCAP ros1msg) -> 'sensor_msgs/msg/PointCloud2'."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def _typestore(ros1: bool, definitions: list[tuple[str, str, str]]):
    """A typestore of the types the file embeds ((type, 'msg' | 'idl', text) each), else of its
    ROS version's default store; velodyne_msgs added when missing (bags that embed no types)."""
    from rosbags.typesys import (
        Stores,
        TypesysError,
        get_types_from_idl,
        get_types_from_msg,
        get_typestore,
    )

    types: dict = {}
    for name, fmt, text in definitions:
        try:
            types.update(get_types_from_idl(text) if fmt == "idl" else get_types_from_msg(text, name))
        except TypesysError:
            continue  # a definition rosbags cannot parse: its messages are skipped as undecodable
    store = get_typestore(Stores.EMPTY if types else Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if types:
        store.register(types)
    if VELODYNE_SCAN not in store.fielddefs:
        store.register(get_types_from_msg(VELODYNE_MSGS, VELODYNE_SCAN))
    return store


@dataclass
class _Topic:
    name: str
    msgtype: str  # ROS 2 form, or a foxglove schema name
    count: int | None


class _Bag:
    """A recording's message access: topics, and decoded messages of chosen topics in file order."""

    kind: str
    topics: dict[str, _Topic]

    def messages(self, topics: set[str]) -> Iterator[tuple[str, int, object]]:
        raise NotImplementedError

    def close(self) -> None:
        pass


def _storage(folder: Path) -> str:
    import yaml

    try:
        doc = yaml.safe_load((folder / "metadata.yaml").read_text())
        return str(doc["rosbag2_bagfile_information"]["storage_identifier"])
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return "unknown"


class _RosbagsBag(_Bag):
    """A ROS 1 bag or a rosbag2 folder through rosbags' own readers (sqlite3 and MCAP storage).

    rosbags' AnyReader tells ROS 1 from ROS 2 by the '.bag' suffix; the readers under it are used
    instead so a file is taken for what its content says it is.
    """

    def __init__(self, path: Path, ros1: bool):
        from rosbags.interfaces import MessageDefinitionFormat
        from rosbags.rosbag1 import Reader as Reader1
        from rosbags.rosbag2 import Reader as Reader2

        self.ros1 = ros1
        self.reader = Reader1(path) if ros1 else Reader2(path)
        self.reader.open()
        self.kind = "ROS 1 bag" if ros1 else f"ROS 2 bag ({_storage(path)} storage)"
        defs = []
        for c in self.reader.connections:
            fmt = c.msgdef.format
            if fmt != MessageDefinitionFormat.NONE and c.msgdef.data:
                defs.append((c.msgtype, "idl" if fmt == MessageDefinitionFormat.IDL else "msg", c.msgdef.data))
        self.store = _typestore(ros1, defs)
        self.topics = {}
        for c in self.reader.connections:
            t = self.topics.get(c.topic)
            self.topics[c.topic] = _Topic(c.topic, c.msgtype, (t.count if t else 0) + c.msgcount)
        self._decode = self.store.deserialize_ros1 if ros1 else self.store.deserialize_cdr

    def messages(self, topics: set[str]) -> Iterator[tuple[str, int, object]]:
        conns = [c for c in self.reader.connections if c.topic in topics]
        if not conns:
            return
        for conn, stamp, raw in self.reader.messages(connections=conns):
            yield conn.topic, stamp, self._decode(raw, conn.msgtype)

    def close(self) -> None:
        self.reader.close()


class _McapBag(_Bag):
    """An MCAP file of ROS 1 or ROS 2 messages (no metadata.yaml): the mcap library's records,
    rosbags' deserialisers."""

    def __init__(self, path: Path):
        from mcap.reader import make_reader

        self.file = open(path, "rb")  # noqa: SIM115 - open for the reader's life; close() closes it
        self.reader = make_reader(self.file)
        summary = self.reader.get_summary()
        if summary is None:
            raise InputError(f"{path}: an MCAP file without a summary (cut off?); `mcap recover` rewrites it")
        self.schemas, self.channels = summary.schemas, summary.channels
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        encodings = {c.message_encoding for c in self.channels.values()}
        self.ros1 = "ros1" in encodings
        self.kind = f"MCAP ({', '.join(sorted(encodings))} messages)"
        defs = []
        for s in self.schemas.values():
            if s.encoding in ("ros1msg", "ros2msg", "ros2idl"):
                defs.append(
                    (
                        _ros2_name(s.name),
                        "idl" if s.encoding == "ros2idl" else "msg",
                        s.data.decode(errors="replace"),
                    )
                )
        self.store = _typestore(self.ros1, defs)
        self.topics = {}
        for c in self.channels.values():
            s = self.schemas.get(c.schema_id)
            name = s.name if s is not None else ""
            msgtype = name if name in _FOXGLOVE_TF else _ros2_name(name)
            self.topics[c.topic] = _Topic(c.topic, msgtype, counts.get(c.id))

    def messages(self, topics: set[str]) -> Iterator[tuple[str, int, object]]:
        for schema, channel, message in self.reader.iter_messages(topics=sorted(topics), log_time_order=False):
            if channel.message_encoding == "json":
                yield channel.topic, message.log_time, json.loads(message.data)
            elif channel.message_encoding in ("cdr", "ros1"):
                decode = (
                    self.store.deserialize_ros1
                    if channel.message_encoding == "ros1"
                    else self.store.deserialize_cdr
                )
                yield channel.topic, message.log_time, decode(message.data, _ros2_name(schema.name))

    def close(self) -> None:
        self.file.close()


def _open(path: Path, kind: str) -> _Bag:
    """kind: 'ros1', 'rosbag2' (a folder with metadata.yaml) or 'mcap'."""
    try:
        if kind == "mcap":
            return _McapBag(path)
        return _RosbagsBag(path, kind == "ros1")
    except InputError:
        raise
    except (*_damage_errors(), KeyError, ValueError) as e:
        raise InputError(
            f"{path}: not a readable {'ROS 1 bag' if kind == 'ros1' else 'ROS 2 bag'} ({e})"
        ) from None


# --------------------------------------------------------------------------------------------
# PointCloud2


def cloud_columns(msg) -> dict[str, np.ndarray]:
    """A PointCloud2's fields as arrays of its width * height points (fields with count 1)."""
    n = int(msg.width) * int(msg.height)
    step = int(msg.point_step)
    order = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for f in msg.fields:
        if int(f.count) != 1 or int(f.datatype) not in _DTYPES or f.name in names:
            continue
        names.append(f.name)
        formats.append(order + _DTYPES[int(f.datatype)])
        offsets.append(int(f.offset))
    if not names or n == 0:
        return {}
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    data = np.asarray(msg.data, np.uint8)
    row = int(msg.row_step) if int(msg.row_step) else step * int(msg.width)
    if row != step * int(msg.width):  # padded rows
        data = data[: row * int(msg.height)].reshape(int(msg.height), row)[:, : step * int(msg.width)]
    need = n * step
    if data.size < need:
        raise ValueError(f"{data.size} data bytes for {n} points of {step} bytes")
    pts = np.ascontiguousarray(data).reshape(-1)[:need].view(dtype)
    return {k: pts[k] for k in names}


def cloud_frame(sensor: str, msg) -> SensorFrame:
    """A driver's PointCloud2 as a SensorFrame (see the module docstring for the fields read)."""
    stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    return columns_frame(sensor, stamp, cloud_columns(msg))


# --------------------------------------------------------------------------------------------
# tf


def _frame_id(text: str) -> str:
    return text.lstrip("/")


def _transforms(msg) -> Iterator[tuple[str, str, np.ndarray, np.ndarray]]:
    """(parent, child, translation, quaternion xyzw) of a TFMessage or Foxglove FrameTransform(s)."""
    if isinstance(msg, dict):  # foxglove JSON
        for t in msg.get("transforms", [msg]):
            tr, q = t["translation"], t["rotation"]
            yield (
                _frame_id(t["parent_frame_id"]),
                _frame_id(t["child_frame_id"]),
                np.array([tr["x"], tr["y"], tr["z"]], float),
                np.array([q["x"], q["y"], q["z"], q["w"]], float),
            )
        return
    for t in msg.transforms:
        tr, q = t.transform.translation, t.transform.rotation
        yield (
            _frame_id(t.header.frame_id),
            _frame_id(t.child_frame_id),
            np.array([tr.x, tr.y, tr.z], float),
            np.array([q.x, q.y, q.z, q.w], float),
        )


def _matrix(translation, quaternion) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    m = np.eye(4)
    if np.any(quaternion):
        m[:3, :3] = Rotation.from_quat(quaternion).as_matrix()
    m[:3, 3] = translation
    return m


def _tf_tree(bag: _Bag, report: Report) -> dict[str, tuple[str, np.ndarray]]:
    """child frame -> (parent frame, 4 x 4 child-to-parent): /tf_static whole, /tf's first second."""
    tf_topics = {t for t, v in bag.topics.items() if v.msgtype == TF or v.msgtype in _FOXGLOVE_TF}
    tree: dict[str, tuple[str, np.ndarray]] = {}
    static: set[str] = set()
    first = None
    bad = 0
    for topic, stamp, msg in bag.messages(tf_topics):
        is_static = topic.endswith("tf_static")
        if not is_static:
            first = stamp if first is None else first
            if stamp - first > _TF_WINDOW_NS:
                continue
        try:
            for parent, child, tr, q in _transforms(msg):
                if is_static or child not in tree:
                    if not is_static and child in static:
                        continue
                    tree[child] = (parent, _matrix(tr, q))
                    if is_static:
                        static.add(child)
        except (KeyError, TypeError, ValueError, AttributeError):
            bad += 1
    if bad:
        report("bad_transform", f"{bad} undecodable transform messages skipped")
    return tree


def resolve(tree: dict[str, tuple[str, np.ndarray]], frame: str) -> tuple[str, np.ndarray] | None:
    """(root frame, 4 x 4 frame-to-root) by composing the chain up from `frame`; None when the
    frame has no parent (or the chain loops)."""
    frame = _frame_id(frame)
    if frame not in tree:
        return None
    m = np.eye(4)
    seen = {frame}
    while frame in tree:
        parent, t = tree[frame]
        m = t @ m
        if parent in seen or len(seen) > _MAX_CHAIN:
            return None
        seen.add(parent)
        frame = parent
    return frame, m


# --------------------------------------------------------------------------------------------
# Reading


@dataclass
class _Sensor:
    topic: str
    kind: str  # CLOUD or VELODYNE_SCAN
    frame_id: str
    name: str


def _sensors(bag: _Bag) -> list[_Sensor]:
    """One sensor per sweep topic, named by its first message's frame id."""
    found = []
    for topic, t in sorted(bag.topics.items()):
        if t.msgtype in _SWEEP_TYPES and t.count != 0:
            first = next(bag.messages({topic}), None)
            if first is not None:
                found.append(_Sensor(topic, t.msgtype, _frame_id(first[2].header.frame_id), ""))
    ids = [s.frame_id for s in found]
    for s in found:
        s.name = sensor_name(s.frame_id if s.frame_id and ids.count(s.frame_id) == 1 else s.topic)
    return found


class _PacketScans:
    """velodyne_msgs/VelodyneScan messages of one topic through velodyne-decoder's ScanDecoder."""

    def __init__(self, name: str, report: Report):
        self.vd = velodyne._vd()
        self.name, self.report, self.decoder, self.fix = name, report, None, None

    def frame(self, msg) -> SensorFrame | None:
        vd = self.vd
        datas = [np.asarray(p.data, np.uint8).tobytes() for p in msg.packets]
        datas = [d for d in datas if velodyne.known_packet(d)]
        if not datas:
            return None
        if self.decoder is None:
            f = datas[0][velodyne._FACTORY_BYTE]
            period = velodyne.packet_period_s([velodyne.device_us(d) for d in datas])
            model, _, self.fix = velodyne.classify(f, period, datas[0][velodyne._RETURN_BYTE] == velodyne._DUAL)
            if self.fix is not None:
                self.report("model_fixed", velodyne.fix_message(self.name, period))
            self.decoder = vd.ScanDecoder(velodyne.config(vd, model))
        packets = vd.PacketVector()
        for p, d in zip(msg.packets, datas):
            packets.append(
                vd.VelodynePacket(
                    int(p.stamp.sec) + int(p.stamp.nanosec) * 1e-9, velodyne.with_factory(d, self.fix)
                )
            )
        return velodyne.to_frame(self.name, self.decoder.decode(packets, True), clock="host")


def _damage_errors() -> tuple[type[BaseException], ...]:
    """What the readers raise on a damaged or cut file."""
    from mcap.exceptions import McapError
    from rosbags.rosbag1 import ReaderError as Error1
    from rosbags.rosbag2 import ReaderError as Error2
    from rosbags.serde import SerdeError

    return Error1, Error2, SerdeError, McapError, EOFError, OSError


def sweeps(path: Path, kind: str, on_error: Report | None = None) -> Iterator[SensorFrame]:
    """Stream the sweeps of a ROS recording's point cloud and Velodyne packet topics in file order."""
    report = reporter(os.fspath(path), on_error)
    bag = _open(path, kind)
    try:
        sensors = {s.topic: s for s in _sensors(bag)}
        packets = {s.topic: _PacketScans(s.name, report) for s in sensors.values() if s.kind == VELODYNE_SCAN}
        bad: dict[str, int] = {}
        for topic, _stamp, msg in bag.messages(set(sensors)):
            s = sensors[topic]
            try:
                frame = packets[topic].frame(msg) if topic in packets else cloud_frame(s.name, msg)
            except (ValueError, KeyError, TypeError, AttributeError, RuntimeError) as e:
                if topic not in bad:
                    report("undecodable", f"{topic}: undecodable message skipped ({type(e).__name__}: {e})")
                bad[topic] = bad.get(topic, 0) + 1
                continue
            if frame is not None:
                yield frame
        for topic, n in bad.items():
            if n > 1:
                report("undecodable", f"{topic}: {n - 1} more undecodable messages skipped")
    except _damage_errors() as e:
        report("truncated", f"truncated or damaged ({type(e).__name__}: {e})")
    finally:
        bag.close()


def open_log(path: str | os.PathLike, kind: str) -> LogSource:
    """A ROS recording; kind 'ros1' (a ROS 1 bag), 'rosbag2' (a bag folder) or 'mcap' (a file)."""
    path = Path(path)
    bag = _open(path, kind)
    try:
        sensors = _sensors(bag)
        if not sensors:
            types = sorted({t.msgtype for t in bag.topics.values()})
            raise InputError(
                f"{path}: a {bag.kind} with no point cloud or Velodyne packet topic "
                f"(has {', '.join(types) or 'no topics'})"
            )
        tree = _tf_tree(
            bag, lambda kind, text: None
        )  # a frame whose transforms do not decode stays unplaced: place() says so
        poses: dict[str, SensorPose] = {}
        roots = {}
        for s in sensors:
            r = resolve(tree, s.frame_id)
            if r is not None:
                roots[s.name] = r[0]
                poses[s.name] = SensorPose(s.name, r[1][:3, 3], r[1][:3, :3])
        if len(set(roots.values())) > 1:
            raise InputError(
                f"{path}: the sensors' tf chains end in different root frames "
                f"({', '.join(f'{k}: {v}' for k, v in sorted(roots.items()))}); give --calibration"
            )
        counts = [bag.topics[s.topic].count for s in sensors]
        count = max(counts) if all(c is not None for c in counts) else None
        kind_text = bag.kind
    finally:
        bag.close()
    reader: Callable = lambda on_error: sweeps(path, kind, on_error)
    return LogSource(os.fspath(path), kind_text, reader, tuple(s.name for s in sensors), poses, None, count)
