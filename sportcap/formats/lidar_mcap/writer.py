"""Writing sportcap LiDAR logs: `LidarMcapWriter` over a chunked writer that compresses in parallel."""

from __future__ import annotations

import json
import os
import re
import secrets
import struct
import zlib
from collections import deque
from concurrent.futures import ThreadPoolExecutor

import lz4.frame
import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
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
from mcap.well_known import MessageEncoding, SchemaEncoding

from sportcap.formats.lidar_mcap.pointcloud import _CloudEncoder
from sportcap.formats.lidar_mcap.schema import (
    _LABEL_FIELDS,
    _LABEL_STEP,
    _LIBRARY,
    _MAGIC,
    _POINT_DTYPE,
    _POINT_FIELDS,
    FRAME_TRANSFORM_JSON_SCHEMA,
    PARENT_FRAME,
    POINTCLOUD2_DEFINITION,
    TF_PERIOD_NS,
    TF_TOPIC,
    _quat_from_matrix,
)
from sportcap.records import SensorFrame, SensorPose

_CHUNK_SIZE = 4 << 20  # a frame of 4 x 60k-point sweeps is about 5.3 MB: one chunk a frame or so
_SENSOR_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")  # a valid ROS 2 topic component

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

    Why not mcap.writer.Writer: it compresses each chunk on the calling thread. Writing frames of 4
    x 60k-point sweeps with zstd (level 3 in both), data-section CRCs and an fsync, it spends 63-72
    CPU ms a frame on the calling thread, which caps it at 14-16 frames/s however many cores are
    free; this writer spends about 10 ms a frame there (66-70 ms in all threads: the same work) and
    hands sealed chunks to up to 4 worker threads (zstd and lz4 release the GIL). With no core free
    (2 CPUs, both busy) the two write at one rate within noise (ours x0.86-1.05 with zstd,
    x0.84-1.15 with lz4, over two runs of `python tools/bench_mcap.py --only files`). Chunks are
    written strictly in order as they finish; at most 2 x workers chunks are in flight, which bounds
    memory. Schema and channel records are written outside chunks, before any message that uses them
    (mcap's Writer puts them in chunks), so a damaged chunk cannot take a channel's definition with
    it. Memory grows only by a ~100-byte chunk index a chunk.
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
    """Streams multi-LiDAR sweeps into an MCAP file (the layout: `sportcap.formats.lidar_mcap`).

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
                raise ValueError(f"sensor name {p.sensor!r} must match {_SENSOR_NAME.pattern} "
                                 f"and not be {PARENT_FRAME!r}")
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
                "sensor_msgs/msg/PointCloud2", SchemaEncoding.ROS2, POINTCLOUD2_DEFINITION.encode()
            )
            tf_schema = self._mcap.add_schema(
                "foxglove.FrameTransform", SchemaEncoding.JSONSchema, json.dumps(FRAME_TRANSFORM_JSON_SCHEMA).encode()
            )
            self._tf_channel = self._mcap.add_channel(TF_TOPIC, MessageEncoding.JSON, tf_schema)
            self._points = {s: self._mcap.add_channel(f"/lidar/{s}/points", MessageEncoding.CDR, self._cloud_schema)
                            for s in self._poses}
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
            self._labels[s] = self._mcap.add_channel(f"/lidar/{s}/labels", MessageEncoding.CDR, self._cloud_schema)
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
