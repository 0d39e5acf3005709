"""Point clouds in and out of messages: ROS 2 sensor_msgs/msg/PointCloud2 in CDR (encoded and
decoded) and foxglove.PointCloud in JSON or protobuf (decoded), all read into `_Packed` points.

The CDR code is this module's, not mcap_ros2's serializer and deserializer (the ones its writer and
DecoderFactory use), because on one 60k-point message (1.32 MB) those take 47-67x as long to encode
(150-220 us against 2-5 us: they need the points as one bytes object and copy them twice more, where
`_CloudEncoder` hands the writer the points array itself; 3.0-3.7x against ours joined into one
bytes object) and 3.5-4.7x as long to decode (140-200 us against 30-57 us: they take bytes only, so
the view into the decompressed chunk is copied, then the points again); one thread, medians of 200
interleaved repeats, four runs of `python tools/bench_mcap.py --only codec`. On damage, mcap_ros2's
deserializer raises a bare struct.error for a message cut inside its points and reads an XCDR2
encapsulation as plain CDR, where `_CdrIn` says what is wrong ("sequence of 16 bytes runs past the
message's end", "not plain CDR (encapsulation 0007)"); it reads no ros2idl schemas either.
PointCloud2's layout is fixed by ROS, so the decoder needs no schema text: a log whose schema record
is incomplete still reads. tests/test_lidar_mcap.py checks the encoder byte for byte against
mcap_ros2's serializer, and bench_mcap.py checks both ways agree before it times them.
"""

from __future__ import annotations

import base64
import json
import struct
from dataclasses import dataclass

import numpy as np

from sportcap.formats.lidar_mcap.schema import (
    _FOXGLOVE_TYPE_NAMES,
    _FOXGLOVE_TYPES,
    _ROS_TYPES,
)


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


class _NoXyz(_Undecodable):
    """A point cloud without one of x, y, z: refused, since reading it as 0 would be a guess."""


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
    packed = _Packed(str(frame_id), int(sec) * 1_000_000_000 + int(nsec), types, offsets, memoryview(data),
                     1, n, stride, n * stride)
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
