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
threads; see `_ChunkedWriter` for why the writer is not mcap's.

`read` streams any MCAP with ROS 2 PointCloud2 or foxglove.PointCloud topics one chunk at a time,
checks chunk and data-section CRCs, and reports damage through `on_error` (or raises
`LidarLogError`) instead of stopping silently.
"""

from __future__ import annotations

import base64
import io
import json
import os
import re
import secrets
import struct
import zlib
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import lz4.frame
import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from sportcap.errors import InputError
from sportcap.records import SensorFrame, SensorPose

__all__ = [
    "LidarLogError",
    "LidarMcapWriter",
    "read",
    "read_poses",
]

PARENT_FRAME = "venue"
TF_TOPIC = "/tf"
TF_PERIOD_NS = 10_000_000_000
_CHUNK_SIZE = 4 << 20  # a frame of 4 x 60k-point sweeps is about 5.3 MB: one chunk a frame or so
_MAGIC = b"\x89MCAP0\r\n"
_MAX_CHUNK = 1 << 31  # larger "uncompressed sizes" are corruption, not data
_SENSOR_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")  # a valid ROS 2 topic component
_LIDAR_TOPIC = re.compile(r"/lidar/([^/]+)/(points|labels)\Z")
_LIBRARY = "sportcap.formats.lidar_mcap"


class LidarLogError(InputError):
    """A LiDAR log that cannot be read (fully); the message names the file."""


# --------------------------------------------------------------------------------------------
# Data model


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


# --------------------------------------------------------------------------------------------
# Schemas

# mcap_ros2 and Foxglove need the whole definition: the message, then every nested type.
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


# --------------------------------------------------------------------------------------------
# CDR (XCDR1, little-endian) for PointCloud2


class _CdrOut:
    """Builds CDR bytes; alignment counts from the end of the 4-byte encapsulation header."""

    def __init__(self):
        self.b = bytearray()

    def _align(self, n: int):
        self.b += bytes(-len(self.b) % n)

    def u8(self, v: int):
        self.b += struct.pack("<B", v)

    def u32(self, v: int):
        self._align(4)
        self.b += struct.pack("<I", v)

    def string(self, s: str):
        raw = s.encode() + b"\0"
        self.u32(len(raw))
        self.b += raw


class _CloudEncoder:
    """Encodes PointCloud2 messages of one frame id and field layout (height 1, dense, LE).

    Everything but stamp, width, row_step and the data is constant, so it is built once.
    """

    def __init__(self, frame_id: str, fields: tuple[tuple[str, int, int], ...], point_step: int):
        c = _CdrOut()
        c.string(frame_id)  # after sec/nanosec (8 bytes, so already aligned)
        c._align(4)
        self._frame = bytes(c.b)
        c = _CdrOut()  # the field list starts 4-aligned, so its bytes do not depend on position
        c.u32(len(fields))
        for name, offset, datatype in fields:
            c.string(name)
            c.u32(offset)
            c.u8(datatype)
            c.u32(1)
        c._align(4)
        self._fields = bytes(c.b)
        self.step = point_step

    def parts(self, stamp_ns: int, n: int, data) -> list:
        """[head bytes, data, tail bytes] of one message with n points; data holds n * step bytes."""
        sec, nsec = divmod(stamp_ns, 1_000_000_000)
        nbytes = n * self.step
        head = b"".join(
            (
                b"\0\x01\0\0",
                struct.pack("<iI", sec, nsec),
                self._frame,
                struct.pack("<II", 1, n),
                self._fields,
                struct.pack("<B3xIII", 0, self.step, nbytes, nbytes),
            )
        )
        return [head, data, b"\x01"]  # is_dense


class _Undecodable(ValueError):
    """One message that cannot be decoded; the reason is the message text."""


class _CdrIn:
    __slots__ = ("buf", "pos", "e")

    def __init__(self, buf):
        if len(buf) < 4 or buf[0] != 0 or buf[1] not in (0, 1):
            raise _Undecodable(f"not plain CDR (encapsulation {bytes(buf[:2]).hex() or 'missing'})")
        self.buf, self.pos, self.e = buf, 4, "<" if buf[1] == 1 else ">"

    def _get(self, fmt: str, size: int):
        p = self.pos + (-(self.pos - 4) % size)
        try:
            (v,) = struct.unpack_from(self.e + fmt, self.buf, p)
        except struct.error:
            raise _Undecodable("message ends early") from None
        self.pos = p + size
        return v

    def u8(self) -> int:
        return self._get("B", 1)

    def u32(self) -> int:
        return self._get("I", 4)

    def i32(self) -> int:
        return self._get("i", 4)

    def blob(self) -> memoryview:
        n = self.u32()
        if self.pos + n > len(self.buf):
            raise _Undecodable(f"sequence of {n} bytes runs past the message's end")
        self.pos += n
        return memoryview(self.buf)[self.pos - n : self.pos]

    def string(self) -> str:
        return bytes(self.blob()).rstrip(b"\0").decode("utf-8", "replace")


@dataclass
class _Packed:
    """Packed points of one message: rows of (height, width) points `step` bytes apart in `data`."""

    frame_id: str
    stamp_ns: int
    fields: dict[str, str]  # name -> numpy dtype code with byte order, e.g. "<f4"
    offsets: dict[str, int]
    data: memoryview
    height: int
    width: int
    step: int
    row_step: int

    def columns(self, wanted: dict[str, np.dtype], required=()) -> dict[str, np.ndarray]:
        """The wanted fields present, each (height * width,) cast to its wanted dtype."""
        names = [n for n in wanted if n in self.fields]
        missing = [n for n in required if n not in self.fields]
        if missing:
            raise _Undecodable(f"no field {', '.join(missing)} (has {', '.join(self.fields) or 'none'})")
        for n in names:
            if self.offsets[n] + np.dtype(self.fields[n]).itemsize > self.step:
                raise _Undecodable(f"field {n} at offset {self.offsets[n]} overruns the {self.step}-byte point")
        if not names or self.height * self.width == 0:
            return {n: np.zeros(0, wanted[n]) for n in names}
        dtype = np.dtype({"names": names, "formats": [self.fields[n] for n in names],
                          "offsets": [self.offsets[n] for n in names], "itemsize": self.step})
        rows = np.ndarray((self.height, self.width), dtype, self.data, 0, (self.row_step, self.step))
        return {n: rows[n].astype(wanted[n]).reshape(-1) for n in names}


def _decode_pointcloud2(data) -> _Packed:
    c = _CdrIn(data)
    sec, nsec = c.i32(), c.u32()
    frame_id = c.string()
    height, width = c.u32(), c.u32()
    fields, offsets = {}, {}
    for _ in range(c.u32()):
        name, offset, datatype, _count = c.string(), c.u32(), c.u8(), c.u32()
        if name not in fields and datatype in _ROS_TYPES:  # unknown datatypes only matter if wanted
            fields[name], offsets[name] = _ROS_TYPES[datatype], offset
    big = c.u8()
    step, row_step = c.u32(), c.u32()
    payload = c.blob()
    order = ">" if big else "<"
    fields = {n: order + t for n, t in fields.items()}
    if height * width and (step == 0 or width * step > row_step or height * row_step > len(payload)):
        raise _Undecodable(
            f"{height}x{width} points of {step} bytes (rows {row_step} bytes) do not fit {len(payload)} data bytes"
        )
    return _Packed(frame_id, sec * 1_000_000_000 + nsec, fields, offsets, payload, height, width, step, row_step)


def _foxglove_packed(frame_id, sec, nsec, stride, fields, data, pose) -> tuple[_Packed, tuple | None]:
    """_Packed for a foxglove.PointCloud (fields: [(name, offset, NumericType)]) and its pose."""
    types, offsets = {}, {}
    for name, offset, t in fields:
        t = _FOXGLOVE_TYPE_NAMES.get(t, t) if isinstance(t, str) else t
        if name not in types and t in _FOXGLOVE_TYPES:
            types[name], offsets[name] = "<" + _FOXGLOVE_TYPES[t], int(offset)
    stride = int(stride)
    if stride <= 0 or len(data) % stride:
        raise _Undecodable(f"{len(data)} data bytes are not a whole number of {stride}-byte points")
    n = len(data) // stride
    packed = _Packed(str(frame_id), int(sec) * 1_000_000_000 + int(nsec), types, offsets, memoryview(data), 1, n, stride, n * stride)
    return packed, pose


def _decode_foxglove_json(data) -> tuple[_Packed, tuple | None]:
    m = json.loads(bytes(data))
    ts = m.get("timestamp") or {}
    fields = [(f["name"], f["offset"], f["type"]) for f in m.get("fields", [])]
    pose = None
    if m.get("pose"):
        p, q = m["pose"].get("position", {}), m["pose"].get("orientation", {})
        pose = (
            [p.get(k, 0.0) for k in "xyz"],
            [q.get(k, 0.0) for k in "xyz"] + [q.get("w", 1.0)],
        )
    raw = base64.b64decode(m.get("data", ""), validate=True)
    return _foxglove_packed(m.get("frame_id", ""), ts.get("sec", 0), ts.get("nsec", 0),
                            m.get("point_stride", 0), fields, raw, pose)


def _protobuf_decoder():
    """A foxglove.PointCloud protobuf decoder, or None without foxglove-schemas-protobuf."""
    try:
        from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
        from google.protobuf.message import DecodeError
    except ImportError:
        return None

    def decode(data) -> tuple[_Packed, tuple | None]:
        m = PointCloud()
        try:
            m.ParseFromString(bytes(data))
        except DecodeError as e:
            raise _Undecodable(f"bad protobuf ({e})") from None
        fields = [(f.name, f.offset, f.type) for f in m.fields]
        pose = None
        if m.HasField("pose"):
            p, q = m.pose.position, m.pose.orientation
            pose = ([p.x, p.y, p.z], [q.x, q.y, q.z, q.w])
        return _foxglove_packed(m.frame_id, m.timestamp.seconds, m.timestamp.nanos,
                                m.point_stride, fields, m.data, pose)

    return decode


# --------------------------------------------------------------------------------------------
# Writing


def _record(rec) -> bytes:
    b = RecordBuilder()
    rec.write(b)
    return b.end()


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log and publish time


def _compress(kind: str, data: bytearray) -> tuple[bytes | bytearray, int]:
    crc = zlib.crc32(data)
    if kind == "zstd":
        return zstandard.compress(data, 3), crc  # level 3 = mcap's default
    if kind == "lz4":
        return lz4.frame.compress(data), crc
    return data, crc


class _ChunkedWriter:
    """A chunked, indexed MCAP writer, the layout mcap's Writer writes (chunks each followed by
    their message indexes; a summary with schemas, channels, statistics, chunk and metadata indexes,
    summary offsets), plus a data-section CRC.

    Why not mcap.writer.Writer: it compresses each chunk on the calling thread, and zstd level 3 on
    LiDAR points runs at about 110 MB/s - 19 frames/s for 4 x 60k points. Here sealed chunks go to
    worker threads (zstd and lz4 release the GIL) and are written strictly in order as they finish;
    at most 2 x workers chunks are in flight, which bounds memory. Schema and channel records are
    written outside chunks, before any message that uses them, so a damaged chunk cannot take a
    channel's definition with it. Memory grows only by a ~100-byte chunk index a chunk.
    """

    def __init__(self, f, compression: str, chunk_size: int = _CHUNK_SIZE):
        self._f = f
        self._pos = 0
        self._crc = 0
        self._compression = compression
        self._chunk_size = chunk_size
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
        workers = max(1, min(4, cpus))
        self._pool = ThreadPoolExecutor(workers, thread_name_prefix="mcap-compress")
        self._max_inflight = 2 * workers
        self._inflight: deque = deque()
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._stats = Statistics(
            attachment_count=0, channel_count=0, channel_message_counts={}, chunk_count=0,
            message_count=0, message_end_time=0, message_start_time=0, metadata_count=0, schema_count=0,
        )
        self._chunk_indexes = bytearray()
        self._metadata_indexes: list[MetadataIndex] = []
        self._new_chunk()
        self._put(_MAGIC)
        self._put(_record(Header(profile="", library=_LIBRARY)))

    def _put(self, b) -> None:
        self._f.write(b)
        self._crc = zlib.crc32(b, self._crc)
        self._pos += len(b)

    def _new_chunk(self):
        self._buf = bytearray()
        self._index: dict[int, list[int]] = {}  # channel -> [log_time, offset, log_time, offset, ...]
        self._t0 = self._t1 = None

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        s = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(s)
        self._put(_record(s))
        return s.id

    def add_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        c = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                    metadata={}, schema_id=schema_id)
        self._channels.append(c)
        self._stats.channel_message_counts[c.id] = 0
        self._put(_record(c))
        return c.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        rec = _record(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=self._pos, length=len(rec), name=name))
        self._put(rec)

    def add_message(self, channel: int, log_time: int, sequence: int, parts: list) -> None:
        """parts: bytes or C-contiguous arrays, concatenated as the message data."""
        views = [memoryview(p).cast("B") for p in parts]
        buf = self._buf
        self._index.setdefault(channel, []).extend((log_time, len(buf)))
        buf += _MESSAGE_HEAD.pack(Opcode.MESSAGE, 22 + sum(map(len, views)), channel, sequence, log_time, log_time)
        for v in views:
            buf += v
        self._t0 = log_time if self._t0 is None else min(self._t0, log_time)
        self._t1 = log_time if self._t1 is None else max(self._t1, log_time)
        st = self._stats
        st.message_start_time = log_time if st.message_count == 0 else min(st.message_start_time, log_time)
        st.message_end_time = max(st.message_end_time, log_time)
        st.message_count += 1
        st.channel_message_counts[channel] += 1
        if len(buf) >= self._chunk_size:
            self._seal()

    def _seal(self):
        if not self._index:
            return
        future = self._pool.submit(_compress, self._compression, self._buf)
        self._inflight.append((future, self._index, self._t0, self._t1, len(self._buf)))
        self._new_chunk()
        while len(self._inflight) > self._max_inflight or (self._inflight and self._inflight[0][0].done()):
            self._write_chunk(*self._inflight.popleft())

    def _write_chunk(self, future, index, t0, t1, size):
        data, crc = future.result()
        start = self._pos
        name = self._compression.encode() if self._compression != "none" else b""
        length = 8 + 8 + 8 + 4 + 4 + len(name) + 8 + len(data)
        self._put(struct.pack("<BQQQQII", Opcode.CHUNK, length, t0, t1, size, crc, len(name)) + name
                  + struct.pack("<Q", len(data)))
        self._put(data)
        chunk_length = self._pos - start
        offsets = {}
        for channel, entries in index.items():
            offsets[channel] = self._pos
            n = len(entries) * 8
            self._put(struct.pack(f"<BQHI{len(entries)}Q", Opcode.MESSAGE_INDEX, 6 + n, channel, n, *entries))
        self._chunk_indexes += _record(
            ChunkIndex(
                message_start_time=t0, message_end_time=t1, chunk_start_offset=start,
                chunk_length=chunk_length, message_index_offsets=offsets,
                message_index_length=self._pos - start - chunk_length, compression=name.decode(),
                compressed_size=len(data), uncompressed_size=size,
            )
        )
        self._stats.chunk_count += 1

    def finish(self) -> None:
        self._seal()
        while self._inflight:
            self._write_chunk(*self._inflight.popleft())
        self._pool.shutdown()
        self._put(_record(DataEnd(data_section_crc=self._crc)))

        st = self._stats
        st.schema_count, st.channel_count = len(self._schemas), len(self._channels)
        st.metadata_count = len(self._metadata_indexes)
        summary_start = self._pos
        summary = bytearray()
        groups = []
        for opcode, records in (
            (Opcode.SCHEMA, [_record(s) for s in self._schemas]),
            (Opcode.CHANNEL, [_record(c) for c in self._channels]),
            (Opcode.STATISTICS, [_record(st)]),
            (Opcode.CHUNK_INDEX, [bytes(self._chunk_indexes)]),
            (Opcode.METADATA_INDEX, [_record(m) for m in self._metadata_indexes]),
        ):
            begin = len(summary)
            for r in records:
                summary += r
            if len(summary) > begin:
                groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                            group_length=len(summary) - begin))
        offsets_start = summary_start + len(summary)
        for g in groups:
            summary += _record(g)
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offsets_start)
        summary_crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._put(summary)
        self._put(_record(Footer(summary_start=summary_start, summary_offset_start=offsets_start,
                                 summary_crc=summary_crc)))
        self._put(_MAGIC)

    def abort(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


_COMPRESSIONS = ("zstd", "lz4", "none")


class LidarMcapWriter:
    """Streams multi-LiDAR sweeps into an MCAP file (layout in the module docstring).

    Memory stays flat with log length. The file is written under a hidden temporary name in the
    same folder and renamed onto `path` only by a clean `close()`; leaving a `with` block on an
    exception removes it. compression: "zstd" (default), "lz4" (faster, larger) or "none".

        with LidarMcapWriter("match.mcap", poses, {"venue": "Camp Nou"}) as w:
            for frame in frames:
                w.write(frame)
    """

    def __init__(
        self,
        path,
        poses: list[SensorPose],
        metadata: dict[str, str] | None = None,
        compression: str = "zstd",
    ):
        if compression not in _COMPRESSIONS:
            raise ValueError(f"compression must be one of {_COMPRESSIONS}, got {compression!r}")
        metadata = dict(metadata or {})
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in metadata.items()):
            raise ValueError("metadata keys and values must be strings")
        self._poses = {}
        for p in poses:
            if not _SENSOR_NAME.match(p.sensor) or p.sensor == PARENT_FRAME:
                raise ValueError(f"sensor name {p.sensor!r} must match {_SENSOR_NAME.pattern} and not be {PARENT_FRAME!r}")
            if p.sensor in self._poses:
                raise ValueError(f"sensor {p.sensor!r} appears twice in poses")
            r = p.rotation
            if not (np.allclose(r.T @ r, np.eye(3), atol=1e-6) and np.linalg.det(r) > 0):
                raise ValueError(f"rotation of sensor {p.sensor!r} is not a rotation matrix")
            self._poses[p.sensor] = p
        if not self._poses:
            raise ValueError("at least one sensor pose is needed")

        self._path = os.fspath(path)
        folder, base = os.path.split(os.path.abspath(self._path))
        self._tmp = os.path.join(folder, f".{base}.{os.getpid()}-{secrets.token_hex(4)}.tmp")
        self._file = open(self._tmp, "xb")
        try:
            self._mcap = _ChunkedWriter(self._file, compression)
            self._cloud_schema = self._mcap.add_schema(
                "sensor_msgs/msg/PointCloud2", "ros2msg", POINTCLOUD2_DEFINITION.encode()
            )
            tf_schema = self._mcap.add_schema(
                "foxglove.FrameTransform", "jsonschema", json.dumps(FRAME_TRANSFORM_JSON_SCHEMA).encode()
            )
            self._tf_channel = self._mcap.add_channel(TF_TOPIC, "json", tf_schema)
            self._points = {s: self._mcap.add_channel(f"/lidar/{s}/points", "cdr", self._cloud_schema) for s in self._poses}
            self._labels: dict[str, int] = {}  # registered with a sensor's first labelled frame
            self._encoders = {s: _CloudEncoder(s, _POINT_FIELDS, _POINT_DTYPE.itemsize) for s in self._poses}
            self._label_encoders = {s: _CloudEncoder(s, _LABEL_FIELDS, _LABEL_STEP) for s in self._poses}
            sensors = {
                s: json.dumps({"parent_frame_id": PARENT_FRAME, "translation": p.translation.tolist(),
                               "rotation": p.rotation.tolist()})
                for s, p in self._poses.items()
            }
            self._mcap.add_metadata("sportcap.sensors", sensors)
            self._mcap.add_metadata("sportcap.session", metadata)
        except BaseException:
            self._abort()
            raise
        self._sequence: dict[int, int] = {}
        self._last_stamp: dict[str, int] = {}
        self._next_tf: int | None = None

    def __enter__(self) -> LidarMcapWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self._abort()

    def _add(self, channel: int, stamp_ns: int, parts: list) -> None:
        seq = self._sequence.get(channel, 0)
        self._sequence[channel] = seq + 1
        self._mcap.add_message(channel, stamp_ns, seq & 0xFFFFFFFF, parts)

    def _write_tf(self, stamp_ns: int) -> None:
        sec, nsec = divmod(stamp_ns, 1_000_000_000)
        for s, p in self._poses.items():
            x, y, z, w = _quat_from_matrix(p.rotation)
            msg = {
                "timestamp": {"sec": sec, "nsec": nsec},
                "parent_frame_id": PARENT_FRAME,
                "child_frame_id": s,
                "translation": dict(zip("xyz", p.translation.tolist())),
                "rotation": {"x": x, "y": y, "z": z, "w": w},
            }
            self._add(self._tf_channel, stamp_ns, [json.dumps(msg).encode()])
        self._next_tf = stamp_ns + TF_PERIOD_NS

    def write(self, frame: SensorFrame) -> None:
        """Append one sweep. Stamps must be >= 0 and must not go back per sensor (ValueError,
        nothing written: the caller may catch it and go on)."""
        if self._mcap is None:
            raise ValueError("the writer is closed")
        s, stamp = frame.sensor, frame.stamp_ns
        if s not in self._poses:
            raise ValueError(f"unknown sensor {s!r} (the writer has poses for {', '.join(self._poses)})")
        if stamp < 0 or stamp < self._last_stamp.get(s, 0):
            raise ValueError(f"{s}: stamp {stamp} is negative or before the previous {self._last_stamp.get(s)}")
        if frame.labels is not None and s not in self._labels:
            # Before the points, so a streaming reader knows to wait for this sweep's labels.
            self._labels[s] = self._mcap.add_channel(f"/lidar/{s}/labels", "cdr", self._cloud_schema)
        if self._next_tf is None or stamp >= self._next_tf:
            self._write_tf(stamp)
        n = len(frame.points)
        rec = np.empty(n, _POINT_DTYPE)
        rec["x"], rec["y"], rec["z"] = frame.points.T
        rec["intensity"], rec["t"], rec["ring"] = frame.intensity, frame.time_offset_ns, frame.ring
        self._add(self._points[s], stamp, self._encoders[s].parts(stamp, n, rec))
        if frame.labels is not None:
            self._add(self._labels[s], stamp, self._label_encoders[s].parts(stamp, n, frame.labels.astype("<i2")))
        self._last_stamp[s] = stamp

    def close(self) -> None:
        """Finish the file and rename it onto `path` (durably: fsync first). Idempotent."""
        if self._mcap is None:
            return
        try:
            if self._next_tf is None:  # no frames: still record the poses
                self._write_tf(0)
            self._mcap.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            os.replace(self._tmp, self._path)
        except BaseException:
            self._abort()
            raise
        self._mcap = None

    def _abort(self) -> None:
        if getattr(self, "_mcap", None) is not None:
            self._mcap.abort()
        self._mcap = None
        self._file.close()
        try:
            os.unlink(self._tmp)
        except FileNotFoundError:
            pass


# --------------------------------------------------------------------------------------------
# Reading


class _Fatal(Exception):
    """The file cannot be read past this point."""


class _NotMcap(_Fatal):
    pass


_OPCODE_NAMES = {int(o): o.name.title().replace("_", "") for o in Opcode}  # Chunk, MessageIndex, ...


class _Records:
    """Streams an MCAP file's schemas, channels, messages and metadata without its summary,
    one chunk in memory at a time, checking chunk and data-section CRCs.

    events() yields ("schema", Schema), ("channel", Channel), ("metadata", Metadata) and
    ("message", channel_id, log_time, data memoryview); it raises _Fatal where the file stops
    being readable. A chunk that fails its CRC or does not decompress is skipped and reported
    through `problem` with the topics its message indexes name.
    """

    def __init__(self, f, problem: Callable[[str], None]):
        self._f = f
        self._problem = problem
        self.messages = 0
        self.topics: dict[int, str] = {}
        self._bad_chunk: tuple[str, dict[int, int]] | None = None
        self._zstd = zstandard.ZstdDecompressor()
        self._bad_chunk_seen = False
        st = os.fstat(f.fileno())
        self._size = st.st_size if st.st_size > 0 else None

    def events(self) -> Iterator[tuple]:
        f = self._f
        magic = f.read(8)
        if magic != _MAGIC:
            raise _NotMcap(f"not an MCAP file ({'empty' if not magic else f'starts with {magic!r}'})")
        crc, pos = zlib.crc32(magic), 8
        in_summary = False  # after DataEnd: repeated schemas/channels and indexes, not needed
        while True:
            head = f.read(9)
            if len(head) < 9:
                raise _Fatal(f"file ends at byte {pos + len(head)} without a footer")
            opcode, length = struct.unpack("<BQ", head)
            if opcode == 0:
                raise _Fatal(f"corrupt record at byte {pos} (opcode 0)")
            left = (self._size - pos - 9) if self._size is not None else _MAX_CHUNK
            if length > left:
                what = _OPCODE_NAMES.get(opcode, f"opcode {opcode:#x}")
                raise _Fatal(f"file ends inside a {what} record at byte {pos}: it needs {length} bytes, {max(left, 0)} are left")
            body = f.read(length)
            if len(body) < length:
                raise _Fatal(f"file ends inside the record at byte {pos}")
            if opcode != Opcode.MESSAGE_INDEX:
                self._report_bad_chunk()
            if opcode == Opcode.DATA_END:
                in_summary = True
                (expected,) = struct.unpack_from("<I", body.ljust(4, b"\0"))
                if expected and expected != crc and not self._bad_chunk_seen:
                    self._problem(f"data section CRC mismatch (expected {expected:#010x}, got {crc:#010x}): the file is corrupt")
            elif opcode == Opcode.FOOTER:
                if f.read(8) != _MAGIC:
                    raise _Fatal("no closing magic after the footer")
                return
            elif not in_summary:
                yield from self._record(opcode, pos, body)
            crc = zlib.crc32(body, zlib.crc32(head, crc))
            pos += 9 + length

    def _record(self, opcode: int, pos: int, body: bytes) -> Iterator[tuple]:
        if opcode == Opcode.CHUNK:
            try:
                inner = self._decompress(body)
            except _Undecodable as e:
                self._bad_chunk = (f"chunk at byte {pos} {e}", {})
                self._bad_chunk_seen = True
                return
            yield from self._chunk_records(pos, inner)
        elif opcode == Opcode.MESSAGE_INDEX:
            if self._bad_chunk is not None and len(body) >= 6:  # name what the bad chunk held
                channel, n = struct.unpack_from("<HI", body)
                self._bad_chunk[1][channel] = n // 16
        else:
            yield from self._plain(opcode, body)

    _KINDS = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.METADATA: Metadata}

    def _plain(self, opcode: int, body) -> Iterator[tuple]:
        try:
            if opcode == Opcode.MESSAGE:
                channel, _seq, log_time, _pub = struct.unpack_from("<HIQQ", body)
                event = ("message", channel, log_time, memoryview(body)[22:])
                self.messages += 1
            elif opcode in self._KINDS:
                rec = self._KINDS[opcode].read(ReadDataStream(io.BytesIO(body)))
                event = (self._KINDS[opcode].__name__.lower(), rec)
                if opcode == Opcode.CHANNEL:
                    self.topics[rec.id] = rec.topic
            else:
                return  # indexes, attachments, unknown opcodes: nothing a stream of frames needs
        except (struct.error, ValueError, EndOfFile) as e:  # a short or garbled record
            self._problem(f"malformed {_OPCODE_NAMES[opcode]} record skipped ({type(e).__name__})")
            return
        yield event

    def _decompress(self, body: bytes):
        try:
            _t0, _t1, size, crc, n = struct.unpack_from("<QQQII", body)
            compression = body[32 : 32 + n].decode()
            (length,) = struct.unpack_from("<Q", body, 32 + n)
        except (struct.error, UnicodeDecodeError):
            raise _Undecodable("has a corrupt header") from None
        data = memoryview(body)[40 + n : 40 + n + length]
        if size > _MAX_CHUNK:
            raise _Undecodable(f"claims {size} uncompressed bytes")
        try:
            if compression == "zstd":
                out = self._zstd.decompress(data, max_output_size=size)
            elif compression == "lz4":
                out = lz4.frame.decompress(data)
            elif compression == "":
                out = data
            else:
                raise _Undecodable(f"uses unknown compression {compression!r}")
        except _Undecodable:
            raise
        except Exception as e:  # zstandard and lz4 raise assorted types on corrupt input
            raise _Undecodable(f"does not decompress ({type(e).__name__}: {e})") from None
        if len(out) != size:
            raise _Undecodable(f"decompresses to {len(out)} bytes, not {size}")
        if crc and zlib.crc32(out) != crc:
            raise _Undecodable("failed its CRC check")
        return out

    def _chunk_records(self, chunk_pos: int, data) -> Iterator[tuple]:
        pos = 0
        while pos < len(data):
            try:
                opcode, length = struct.unpack_from("<BQ", data, pos)
            except struct.error:
                length = len(data)
            if pos + 9 + length > len(data):  # a writer bug, or damage in a chunk without a CRC
                self._problem(f"chunk at byte {chunk_pos}: its records overrun it at offset {pos}; rest of the chunk skipped")
                return
            yield from self._plain(opcode, memoryview(data)[pos + 9 : pos + 9 + length])
            pos += 9 + length

    def _report_bad_chunk(self):
        if self._bad_chunk is None:
            return
        what, counts = self._bad_chunk
        self._bad_chunk = None
        lost = ", ".join(f"{n} on {self.topics.get(c, f'channel {c}')}" for c, n in sorted(counts.items()))
        self._problem(f"{what}: skipped its messages ({lost or 'topics unknown'})")

    def close(self):
        self._report_bad_chunk()


@dataclass
class _Topic:
    topic: str
    kind: str  # "points", "labels", "tf" or "" (ignored)
    decode: Callable | None = None  # data -> (_Packed, pose or None)


_CLOUD2_NAMES = ("sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2")
_WANTED = {"x": np.float32, "y": np.float32, "z": np.float32, "intensity": np.float32,
           "t": np.uint32, "ring": np.uint16}


def _classify(channel: Channel, schema: Schema | None, protobuf) -> tuple[_Topic, str | None]:
    """How to read a channel, and a problem to report (or None)."""
    name, enc = (schema.name, schema.encoding) if schema else ("", "")
    menc, topic = channel.message_encoding, channel.topic
    m = _LIDAR_TOPIC.match(topic)
    if name in _CLOUD2_NAMES and enc in ("ros2msg", "ros2idl") and menc == "cdr":
        kind = "labels" if m and m.group(2) == "labels" else "points"
        return _Topic(topic, kind, lambda d: (_decode_pointcloud2(d), None)), None
    if name == "foxglove.PointCloud" and menc == "json":
        return _Topic(topic, "points", _decode_foxglove_json), None
    if name == "foxglove.PointCloud" and menc == "protobuf":
        if protobuf is None:
            return _Topic(topic, ""), "protobuf foxglove.PointCloud needs the foxglove-schemas-protobuf package; topic skipped"
        return _Topic(topic, "points", protobuf), None
    if name in ("foxglove.FrameTransform", "foxglove.FrameTransforms") and menc == "json":
        return _Topic(topic, "tf"), None
    if topic.startswith("/lidar/"):
        what = f"schema {name!r} ({enc or 'no'} encoding, {menc} messages)" if schema else f"no schema (id {channel.schema_id})"
        return _Topic(topic, ""), f"unknown {what} on a LiDAR topic; topic skipped"
    return _Topic(topic, ""), None


def _sensor_of(topic: str, frame_id: str) -> str:
    if frame_id:
        return frame_id
    m = _LIDAR_TOPIC.match(topic)
    return m.group(1) if m else topic


class _Reporter:
    def __init__(self, path: str, on_error: Callable[[str], None] | None):
        self.path, self.on_error = path, on_error

    def __call__(self, text: str) -> None:
        msg = f"{self.path}: {text}"
        if self.on_error is None:
            raise LidarLogError(msg)
        self.on_error(msg)

    def all(self, texts: list[str]) -> None:
        """Several end-of-stream problems: one call each, or one exception naming them all."""
        if texts and self.on_error is None:
            raise LidarLogError("\n".join(f"{self.path}: {t}" for t in texts))
        for t in texts:
            self(t)


class _FrameReader:
    """The state of one read(): channels, frames waiting for their labels, problem counts."""

    def __init__(self, report: _Reporter):
        self.report = report
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, _Topic] = {}
        self.protobuf = _protobuf_decoder()
        self.labelled: set[str] = set()  # sensors with a labels topic: their frames wait for labels
        self.pending_points: dict[str, tuple[SensorFrame, np.ndarray | None]] = {}
        self.pending_labels: dict[str, tuple[int, np.ndarray, str]] = {}
        self.orphans: dict[str, int] = {}  # labels topic -> labels messages with no points to join
        self.out: deque[SensorFrame] = deque()
        self.last_stamp: dict[str, int] = {}
        self.nonfinite: dict[str, list] = {}  # sensor -> [topic, points, messages]
        self.bad: dict[str, int] = {}  # topic -> undecodable messages after the first
        self.undeclared: set[int] = set()
        self.nonmonotonic: set[str] = set()

    def on_channel(self, ch: Channel) -> None:
        if ch.id in self.channels:  # some writers repeat channel records in every chunk
            return
        topic, problem = _classify(ch, self.schemas.get(ch.schema_id), self.protobuf)
        self.channels[ch.id] = topic
        if topic.kind == "labels":
            self.labelled.add(_sensor_of(ch.topic, ""))
        if problem:
            self.report(f"{ch.topic}: {problem}")

    def on_message(self, channel: int, data) -> None:
        t = self.channels.get(channel)
        if t is None:
            if channel not in self.undeclared:
                self.undeclared.add(channel)
                self.report(f"messages on undeclared channel {channel} (its Channel record was lost); skipped")
            return
        if t.kind not in ("points", "labels"):
            return
        try:
            packed, pose = t.decode(data)
            if t.kind == "labels":
                cols = packed.columns({"player": np.int16, "part": np.int16}, required=("player", "part"))
                result = np.stack([cols["player"], cols["part"]], axis=1)
            else:
                result = self._points(packed, pose)
        except (_Undecodable, ValueError, KeyError, TypeError, IndexError, AttributeError) as e:  # any malformed input
            self._bad(t.topic, f"{type(e).__name__}: {e}" if not isinstance(e, _Undecodable) else str(e))
            return
        sensor = _sensor_of(t.topic, packed.frame_id)
        if t.kind == "labels":
            self._on_labels(sensor, packed.stamp_ns, result, t.topic)
        else:
            self._on_points(sensor, packed.stamp_ns, result, t.topic)

    def _bad(self, topic: str, why: str) -> None:
        if topic in self.bad:
            self.bad[topic] += 1
        else:
            self.bad[topic] = 0
            self.report(f"{topic}: undecodable message skipped ({why})")

    def _points(self, packed: _Packed, pose) -> tuple:
        cols = packed.columns(_WANTED)
        if sum(c in cols for c in "xyz") < 2:  # Foxglove's rule; a missing one reads as 0
            raise _Undecodable(f"needs at least two of x, y, z (has {', '.join(packed.fields) or 'none'})")
        n = packed.height * packed.width
        xyz = np.zeros((n, 3), np.float32)
        for i, c in enumerate("xyz"):
            if c in cols:
                xyz[:, i] = cols[c]
        if pose is not None and (any(pose[1][:3]) or any(pose[0])):
            # foxglove.PointCloud: points are in the pose's frame, placed inside frame_id
            t, q = pose
            xyz = (xyz @ _matrix_from_quat(*q).T + np.asarray(t, np.float64)).astype(np.float32)
        return (
            xyz,
            cols.get("intensity", np.zeros(n, np.float32)),
            cols.get("t", np.zeros(n, np.uint32)),
            cols.get("ring", np.zeros(n, np.uint16)),
        )

    def _on_points(self, sensor: str, stamp: int, cols: tuple, topic: str) -> None:
        xyz, intensity, t, ring = cols
        keep = None
        finite = np.isfinite(xyz)
        if not finite.all():
            keep = finite.all(axis=1)
            xyz, intensity, t, ring = xyz[keep], intensity[keep], t[keep], ring[keep]
            c = self.nonfinite.setdefault(sensor, [topic, 0, 0])
            c[1] += int((~keep).sum())
            c[2] += 1
        frame = SensorFrame(sensor, stamp, xyz, intensity, t, ring)
        if sensor in self.pending_points:  # the previous sweep's labels never came
            self._emit(self.pending_points.pop(sensor)[0])
        labels = self.pending_labels.pop(sensor, None)
        if labels is not None and labels[0] == stamp:
            self._emit(self._attach(frame, keep, labels[1], labels[2]))
            return
        if labels is not None:
            self._orphan(labels[2])
        if sensor in self.labelled:
            self.pending_points[sensor] = (frame, keep)
        else:
            self._emit(frame)

    def _on_labels(self, sensor: str, stamp: int, labels: np.ndarray, topic: str) -> None:
        pending = self.pending_points.pop(sensor, None)
        if pending is not None and pending[0].stamp_ns == stamp:
            self._emit(self._attach(pending[0], pending[1], labels, topic))
            return
        if pending is not None:
            self._emit(pending[0])
        if sensor in self.pending_labels:
            self._orphan(self.pending_labels[sensor][2])
        self.pending_labels[sensor] = (stamp, labels, topic)  # its points may come next

    def _orphan(self, topic: str) -> None:
        self.orphans[topic] = self.orphans.get(topic, 0) + 1

    def _attach(self, frame: SensorFrame, keep, labels: np.ndarray, topic: str) -> SensorFrame:
        expected = len(frame.points) if keep is None else len(keep)
        if len(labels) != expected:
            self._bad(topic, f"{len(labels)} label rows for {expected} points")
            return frame
        return SensorFrame(frame.sensor, frame.stamp_ns, frame.points, frame.intensity,
                           frame.time_offset_ns, frame.ring, labels if keep is None else labels[keep])

    def _emit(self, frame: SensorFrame) -> None:
        last = self.last_stamp.get(frame.sensor)
        if last is not None and frame.stamp_ns < last and frame.sensor not in self.nonmonotonic:
            self.nonmonotonic.add(frame.sensor)
            self.report(f"sensor {frame.sensor}: stamps go back ({frame.stamp_ns} after {last}); frames passed through as logged")
        self.last_stamp[frame.sensor] = frame.stamp_ns
        self.out.append(frame)

    def flush(self) -> list[str]:
        """Emit frames still waiting for labels; return the end-of-stream problem lines."""
        for frame, _keep in sorted(self.pending_points.values(), key=lambda p: p[0].stamp_ns):
            self._emit(frame)
        self.pending_points.clear()
        for _stamp, _labels, topic in self.pending_labels.values():
            self._orphan(topic)
        lines = [f"{topic}: {n} labels messages had no points message of their sensor and stamp; skipped"
                 for topic, n in self.orphans.items()]
        lines += [f"{topic}: dropped {n} non-finite points in {m} messages" for topic, n, m in self.nonfinite.values()]
        lines += [f"{topic}: {n} more undecodable messages skipped" for topic, n in self.bad.items() if n]
        return lines


def read(path, on_error: Callable[[str], None] | None = None) -> Iterator[SensorFrame]:
    """Stream the LiDAR sweeps of an MCAP file in file order (memory stays flat).

    Reads ROS 2 sensor_msgs/msg/PointCloud2 (any field order, offsets and point_step, extra fields
    ignored, FLOAT64 xyz accepted, missing intensity/t/ring as zeros, height > 1 flattened) and
    foxglove.PointCloud (json, or protobuf with foxglove-schemas-protobuf; its pose is applied, so
    points are in its frame_id). The sensor is header.frame_id (or the topic's <sensor> when empty).
    /lidar/<sensor>/labels messages are attached to the points frame of the same sensor and stamp.

    Problems go to on_error as one line each, "<file>: ...", and reading goes on: a chunk failing
    its CRC or not decompressing (skipped, its topics named), an undecodable message (skipped; once
    per topic, the rest counted at the end), an unknown schema on a /lidar/ topic, stamps going back
    per sensor (once per sensor; frames are passed through), non-finite points (dropped; counted per
    sensor at the end). A truncated or unreadable rest of file ends the stream after every good
    message with "<file>: truncated after <n> messages (<reason>)", n counting MCAP messages of
    all topics. A file that is not MCAP is "<file>: not an MCAP file (...)". With on_error None
    each problem raises LidarLogError instead (end-of-stream lines together in one), so a
    consumer that must not stop early passes on_error.
    """
    path = os.fspath(path)
    report = _Reporter(path, on_error)
    state = _FrameReader(report)
    with open(path, "rb") as f:
        records = _Records(f, report)
        fatal = None
        try:
            for ev in records.events():
                if ev[0] == "message":
                    state.on_message(ev[1], ev[3])
                elif ev[0] == "schema":
                    state.schemas[ev[1].id] = ev[1]
                elif ev[0] == "channel":
                    state.on_channel(ev[1])
                while state.out:
                    yield state.out.popleft()
        except _NotMcap as e:
            fatal = str(e)
        except _Fatal as e:
            fatal = f"truncated after {records.messages} messages ({e})"
        records.close()
        lines = state.flush()
        while state.out:
            yield state.out.popleft()
        report.all(lines + ([fatal] if fatal else []))


def sweep_count(path) -> int | None:
    """Messages on the busiest points topic, from the file's summary: about the frames a run over
    the log makes (for a progress bar's time left). None when the file has no readable summary (a
    truncated log, a writer that wrote none), which read() itself tolerates."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except (McapError, OSError, ValueError, EOFError, struct.error):
        return None
    if summary is None or summary.statistics is None:
        return None
    protobuf = _protobuf_decoder()
    counts = [summary.statistics.channel_message_counts.get(c.id, 0) for c in summary.channels.values()
              if _classify(c, summary.schemas.get(c.schema_id), protobuf)[0].kind == "points"]
    return max(counts, default=0) or None


def _pose_from_tf(m: dict) -> SensorPose:
    t, q = m["translation"], m["rotation"]
    return SensorPose(m["child_frame_id"], [t["x"], t["y"], t["z"]], _matrix_from_quat(q["x"], q["y"], q["z"], q["w"]))


def read_poses(path) -> dict[str, SensorPose]:
    """Sensor poses of a log: each /tf (foxglove.FrameTransform(s), JSON) child frame's pose in
    its parent frame ("venue" for our logs), or the "sportcap.sensors" metadata when there is no
    /tf. Streams from the start and stops at the first other message once it has poses (our
    writer puts metadata and the first /tf before any points), so it reads a whole file only when
    the poses are missing or late. {} when the log has none; LidarLogError for a file that is not
    MCAP or breaks before any pose.
    """
    path = os.fspath(path)
    tf: dict[str, SensorPose] = {}
    meta: dict[str, SensorPose] = {}
    schemas: dict[int, Schema] = {}
    tf_channels: set[int] = set()
    with open(path, "rb") as f:
        records = _Records(f, lambda text: None)  # read() is where damage gets reported
        try:
            for ev in records.events():
                if ev[0] == "schema":
                    schemas[ev[1].id] = ev[1]
                elif ev[0] == "channel":
                    if _classify(ev[1], schemas.get(ev[1].schema_id), None)[0].kind == "tf":
                        tf_channels.add(ev[1].id)
                elif ev[0] == "metadata" and ev[1].name == "sportcap.sensors":
                    for s, text in ev[1].metadata.items():
                        p = json.loads(text)
                        meta[s] = SensorPose(s, p["translation"], p["rotation"])
                elif ev[0] == "message":
                    if ev[1] in tf_channels:
                        try:
                            m = json.loads(bytes(ev[3]))
                            for t in m.get("transforms", [m]):
                                tf[t["child_frame_id"]] = _pose_from_tf(t)
                        except (ValueError, KeyError, TypeError):
                            continue  # a bad transform is read()'s business; keep looking
                    elif tf or (meta and not tf_channels):
                        break
        except _Fatal as e:
            if not (tf or meta):
                raise LidarLogError(f"{path}: no sensor poses before the file breaks ({e})") from None
    return tf or meta
