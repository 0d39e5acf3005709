"""Reading sportcap LiDAR logs and foreign MCAP point clouds: `read`, `read_poses`, `sweep_count`."""

from __future__ import annotations

import json
import os
import re
import struct
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
from mcap.records import Channel, Schema
from mcap.well_known import MessageEncoding, SchemaEncoding

from sportcap.errors import InputError
from sportcap.formats.lidar_mcap.pointcloud import (
    _decode_foxglove_json,
    _decode_pointcloud2,
    _NoXyz,
    _Packed,
    _protobuf_decoder,
    _Undecodable,
)
from sportcap.formats.lidar_mcap.schema import _matrix_from_quat
from sportcap.formats.lidar_mcap.stream import (
    _Fatal,
    _NotMcap,
    _overlapping_chunks,
    _Records,
)
from sportcap.records import Problem, SensorFrame, SensorPose

_MAX_RANGE_M = 10_000.0  # a point farther from its sensor is corruption (the longest-range LiDARs reach ~1 km)
_LIDAR_TOPIC = re.compile(r"/lidar/([^/]+)/(points|labels)\Z")


class LidarLogError(InputError):
    """A LiDAR log that cannot be read (fully); the message names the file."""


@dataclass
class _Topic:
    topic: str
    kind: str  # "points", "labels", "tf" or "" (ignored)
    decode: Callable | None = None  # data -> (_Packed, pose or None)


_CLOUD2_NAMES = ("sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2")
_WANTED = {"x": np.float32, "y": np.float32, "z": np.float32, "intensity": np.float32,
           "t": np.uint32, "ring": np.uint16}


def _classify(channel: Channel, schema: Schema | None, protobuf) -> tuple[_Topic, tuple[str, str] | None]:
    """How to read a channel, and a problem to report (kind, text), or None."""
    name, enc = (schema.name, schema.encoding) if schema else ("", "")
    menc, topic = channel.message_encoding, channel.topic
    m = _LIDAR_TOPIC.match(topic)
    if name in _CLOUD2_NAMES and enc in (SchemaEncoding.ROS2, SchemaEncoding.ROS2IDL) and menc == MessageEncoding.CDR:
        kind = "labels" if m and m.group(2) == "labels" else "points"
        return _Topic(topic, kind, lambda d: (_decode_pointcloud2(d), None)), None
    if name == "foxglove.PointCloud" and menc == MessageEncoding.JSON:
        return _Topic(topic, "points", _decode_foxglove_json), None
    if name == "foxglove.PointCloud" and menc == MessageEncoding.Protobuf:
        if protobuf is None:
            return _Topic(topic, ""), ("missing_decoder", "protobuf foxglove.PointCloud needs the "
                                       "foxglove-schemas-protobuf package; topic skipped")
        return _Topic(topic, "points", protobuf), None
    if name in ("foxglove.FrameTransform", "foxglove.FrameTransforms") and menc == MessageEncoding.JSON:
        return _Topic(topic, "tf"), None
    if topic.startswith("/lidar/"):
        what = (f"schema {name!r} ({enc or 'no'} encoding, {menc} messages)" if schema
                else f"no schema (id {channel.schema_id})")
        return _Topic(topic, ""), ("unknown_schema", f"unknown {what} on a LiDAR topic; topic skipped")
    return _Topic(topic, ""), None


def _sensor_of(topic: str, frame_id: str) -> str:
    if frame_id:
        return frame_id
    m = _LIDAR_TOPIC.match(topic)
    return m.group(1) if m else topic


# Problems that lose none of the log's points: handled, and only noted (Problem.damaged False).
_NOTES = {"stamps_back", "orphan_labels", "nonfinite_points", "far_points", "no_lidar_topics"}


class _Reporter:
    """Hands problems to on_error as `Problem`s (kind, file, text; damaged unless a note), or
    raises LidarLogError when there is no on_error."""

    def __init__(self, path: str, on_error: Callable[[Problem], None] | None):
        self.path, self.on_error = path, on_error

    def __call__(self, kind: str, text: str) -> None:
        problem = Problem(kind, self.path, text, damaged=kind not in _NOTES)
        if self.on_error is None:
            raise LidarLogError(str(problem))
        self.on_error(problem)

    def all(self, problems: list[tuple[str, str]]) -> None:
        """Several end-of-stream problems (kind, text): one call each, or one exception naming them all."""
        if problems and self.on_error is None:
            raise LidarLogError("\n".join(f"{self.path}: {t}" for _, t in problems))
        for kind, text in problems:
            self(kind, text)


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
        self.far: dict[str, list] = {}  # the same, for points beyond _MAX_RANGE_M
        self.bad: dict[str, list] = {}  # topic -> [kind, messages skipped after the first]
        self.undeclared: set[int] = set()
        self.nonmonotonic: set[str] = set()
        self.lidar_topics = 0  # points channels, readable or not

    def on_channel(self, ch: Channel) -> None:
        if ch.id in self.channels:  # some writers repeat channel records in every chunk
            return
        topic, problem = _classify(ch, self.schemas.get(ch.schema_id), self.protobuf)
        self.channels[ch.id] = topic
        if topic.kind == "labels":
            self.labelled.add(_sensor_of(ch.topic, ""))
        self.lidar_topics += topic.kind == "points" or problem is not None
        if problem:
            self.report(problem[0], f"{ch.topic}: {problem[1]}")

    def on_message(self, channel: int, data) -> None:
        t = self.channels.get(channel)
        if t is None:
            if channel not in self.undeclared:
                self.undeclared.add(channel)
                self.report("undeclared_channel",
                            f"messages on undeclared channel {channel} (its Channel record was lost); skipped")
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
        except _NoXyz as e:
            self._bad(t.topic, "no_z_field", f"{t.topic}: {e}; its sweeps are skipped (detection needs heights)")
            return
        except (_Undecodable, ValueError, KeyError, TypeError, IndexError, AttributeError) as e:  # any malformed input
            why = f"{type(e).__name__}: {e}" if not isinstance(e, _Undecodable) else str(e)
            self._bad(t.topic, "undecodable", f"{t.topic}: undecodable message skipped ({why})")
            return
        sensor = _sensor_of(t.topic, packed.frame_id)
        if t.kind == "labels":
            self._on_labels(sensor, packed.stamp_ns, result, t.topic)
        else:
            self._on_points(sensor, packed.stamp_ns, result, t.topic)

    def _bad(self, topic: str, kind: str, text: str) -> None:
        """A message skipped: reported once per topic, the later ones counted for the end."""
        if topic in self.bad:
            self.bad[topic][1] += 1
        else:
            self.bad[topic] = [kind, 0]
            self.report(kind, text)

    def _points(self, packed: _Packed, pose) -> tuple:
        cols = packed.columns(_WANTED)
        missing = [c for c in "xyz" if c not in cols]
        if missing:  # read as 0 it would put every point on the ground (Foxglove's 2D clouds)
            raise _NoXyz(f"a point cloud without {', '.join(missing)} (fields: {', '.join(packed.fields) or 'none'})")
        n = packed.height * packed.width
        xyz = np.stack([cols[c] for c in "xyz"], axis=1).astype(np.float32, copy=False)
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
        # the largest |coordinate| of each point, NaN where one is NaN: per column, because numpy's
        # reductions along a row of three cost 20 times as much (most of the reading time)
        a = np.abs(xyz)
        m = np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])
        finite = np.isfinite(m)
        far = finite & (m > _MAX_RANGE_M)
        if not finite.all() or far.any():
            keep = finite & ~far
            xyz, intensity, t, ring = xyz[keep], intensity[keep], t[keep], ring[keep]
            for dropped, mask in ((self.nonfinite, ~finite), (self.far, far)):
                if mask.any():
                    c = dropped.setdefault(sensor, [topic, 0, 0])
                    c[1] += int(mask.sum())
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
            self._bad(topic, "undecodable",
                      f"{topic}: undecodable message skipped ({len(labels)} label rows for {expected} points)")
            return frame
        return SensorFrame(frame.sensor, frame.stamp_ns, frame.points, frame.intensity,
                           frame.time_offset_ns, frame.ring, labels if keep is None else labels[keep])

    def _emit(self, frame: SensorFrame) -> None:
        last = self.last_stamp.get(frame.sensor)
        if last is not None and frame.stamp_ns < last and frame.sensor not in self.nonmonotonic:
            self.nonmonotonic.add(frame.sensor)
            self.report("stamps_back", f"sensor {frame.sensor}: stamps go back ({frame.stamp_ns} after {last}); "
                        "frames passed through as logged")
        self.last_stamp[frame.sensor] = frame.stamp_ns
        self.out.append(frame)

    def flush(self) -> list[tuple[str, str]]:
        """Emit frames still waiting for labels; return the end-of-stream problems (kind, text)."""
        for frame, _keep in sorted(self.pending_points.values(), key=lambda p: p[0].stamp_ns):
            self._emit(frame)
        self.pending_points.clear()
        for _stamp, _labels, topic in self.pending_labels.values():
            self._orphan(topic)
        lines = [("orphan_labels", f"{topic}: {n} labels messages had no points message of their sensor and stamp; "
                  "skipped") for topic, n in self.orphans.items()]
        lines += [("nonfinite_points", f"{topic}: dropped {n} non-finite points in {m} messages")
                  for topic, n, m in self.nonfinite.values()]
        lines += [("far_points", f"{topic}: dropped {n} points more than {_MAX_RANGE_M / 1000:g} km from the sensor "
                   f"(not LiDAR returns) in {m} messages") for topic, n, m in self.far.values()]
        what = {"undecodable": "undecodable messages"}
        lines += [(kind, f"{topic}: {n} more {what.get(kind, 'such messages')} skipped")
                  for topic, (kind, n) in self.bad.items() if n]
        return lines

    def no_lidar(self) -> list[tuple[str, str]]:
        """The problem of a whole file read with no LiDAR topic in it, or none."""
        if self.lidar_topics:
            return []
        topics = ", ".join(sorted({t.topic for t in self.channels.values()})) or "none"
        return [("no_lidar_topics", f"no LiDAR topic (ROS 2 PointCloud2 or foxglove.PointCloud); topics: {topics}")]


def read(path, on_error: Callable[[Problem], None] | None = None) -> Iterator[SensorFrame]:
    """Stream the LiDAR sweeps of an MCAP file in log-time order (memory stays flat).

    Reads ROS 2 sensor_msgs/msg/PointCloud2 (any field order, offsets and point_step, extra fields
    ignored, FLOAT64 xyz accepted, missing intensity/t/ring as zeros, height > 1 flattened) and
    foxglove.PointCloud (json, or protobuf with foxglove-schemas-protobuf; its pose is applied, so
    points are in its frame_id). The sensor is header.frame_id (or the topic's <sensor> when empty).
    /lidar/<sensor>/labels messages are attached to the points frame of the same sensor and stamp.
    A cloud without x, y or z is refused, not read with zeros: its topic is reported and skipped.

    Messages come in log-time order: within a chunk always; across chunks, where the file's
    summary shows chunks overlapping in time, by reading them in the order of its chunk index
    (`_Records.events_by_time`); a file without a summary streams in stored order, which ingest's
    grouping tolerates a few periods out of order.

    Problems go to on_error as `sportcap.records.Problem`s, str() "<file>: ...", and reading goes
    on: a chunk failing its CRC or not decompressing (skipped, its topics named), an undecodable
    message (skipped; once per topic, the rest counted at the end), an unknown schema on a /lidar/
    topic, no LiDAR topic at all, stamps going back per sensor (once per sensor; frames are passed
    through), non-finite points and points over 10 km away (dropped; counted per sensor at the end).
    A truncated or unreadable rest of file ends the stream after every good message with "<file>:
    truncated after <n> messages (<reason>)", n counting MCAP messages of all topics. A file that
    is not MCAP is "<file>: not an MCAP file (...)". Problem.damaged is set for each that lost part
    of the log (all but stamps going back, dropped points, orphan labels and no LiDAR topic). With
    on_error None each problem raises LidarLogError instead (end-of-stream ones together in one),
    so a consumer that must not stop early passes on_error.
    """
    path = os.fspath(path)
    report = _Reporter(path, on_error)
    state = _FrameReader(report)
    with open(path, "rb") as f:
        records = _Records(f, report)
        overlap = _overlapping_chunks(f)
        fatal = None
        try:
            for ev in (records.events() if overlap is None else records.events_by_time(*overlap)):
                if ev[0] == "message":
                    state.on_message(ev[1], ev[3])
                elif ev[0] == "schema":
                    state.schemas[ev[1].id] = ev[1]
                elif ev[0] == "channel":
                    state.on_channel(ev[1])
                while state.out:
                    yield state.out.popleft()
        except _NotMcap as e:
            fatal = ("not_mcap", str(e))
        except _Fatal as e:
            fatal = ("truncated", f"truncated after {records.messages} messages ({e})")
        records.close()
        lines = state.flush()
        while state.out:
            yield state.out.popleft()
        report.all(lines + ([fatal] if fatal else state.no_lidar()))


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
    its parent frame ("venue" for our logs), else the "sportcap.sensors" metadata's (for every
    sensor no /tf was met for). Streams from the start and stops at the first other message once
    it has poses (our writer puts metadata and the first /tf before any points), so it reads a
    whole file only when the poses are missing or late. {} when the log has none; LidarLogError
    for a file that is not MCAP or breaks before any pose.
    """
    path = os.fspath(path)
    tf: dict[str, SensorPose] = {}
    meta: dict[str, SensorPose] = {}
    schemas: dict[int, Schema] = {}
    tf_channels: set[int] = set()
    with open(path, "rb") as f:
        records = _Records(f, lambda kind, text: None)  # read() is where damage gets reported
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
    return {**meta, **tf}  # /tf wins; the metadata places a sensor whose /tf was not met before the stop
