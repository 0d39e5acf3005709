"""`result.mcap`: the pipeline's results for Foxglove, written with foxglove-sdk (protobuf and JSON channels).

Topics, all in frame "venue", log time = message time = the frame's stamp_ns:

- `/moving_points` foxglove.PointCloud: packed little-endian float32 x, y, z and int32 track_id
  (-1: no track), 16 bytes a point;
- `/tracks` foxglove.SceneUpdate: one SceneEntity per confirmed track, id "<track id>", with a
  box standing on the ground, a "#<id>" label above it and, when the frame has skeletons, a
  LINE_LIST of SMPL's 23 bones (none for a NaN skeleton); a fixed colour per id; entities expire after `lifetime_s`, so a
  lost track's box goes without an explicit deletion;
- `/tf` foxglove.FrameTransform: venue -> sensor for each sensor, once, at the first frame's stamp;
- `/venue` foxglove.SceneUpdate (with `venue_outline`): the venue's lines as LINE_STRIPs of one
  entity "venue", once at the first frame's stamp, never expiring;
- `/analytics/players` JSON (schema `sportcap.PlayerMotion`): per frame `{"timestamp": {"sec",
  "nsec"}, "players": [{"track_id", "speed_mps", "distance_m", "x", "y"}, ...]}`, each confirmed
  track's speed and distance so far (sportcap.export.motion) and ground position, what
  Foxglove's Plot panel draws with a path such as
  `/analytics/players.players[:]{track_id==7}.speed_mps`.

With `layout_path`, closing the file also writes a Foxglove layout there (`foxglove_layout`): a 3D
panel on the venue frame beside plots of speed and distance of the most-seen tracks and a table
of `/analytics/players`. Meshes stay out of this file: Foxglove triangle lists cost about 250 ms
a frame for 25 bodies.
"""

from __future__ import annotations

import json

import foxglove
import numpy as np
from foxglove import messages as fm
from foxglove.channels import (
    FrameTransformChannel,
    PointCloudChannel,
    SceneUpdateChannel,
)
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from scipy.spatial.transform import Rotation

from sportcap.atomic import atomic_path
from sportcap.errors import InputError
from sportcap.export import NUM_JOINTS, SKELETON_PAIRS, AtomicFileWriter, track_colors
from sportcap.export.motion import TrackMotion
from sportcap.export.sinks import GuardedFile
from sportcap.records import FrameResult

FRAME_ID = "venue"
_NUM = fm.PackedElementFieldNumericType
_FIELDS = [
    fm.PackedElementField(name="x", offset=0, type=_NUM.Float32),
    fm.PackedElementField(name="y", offset=4, type=_NUM.Float32),
    fm.PackedElementField(name="z", offset=8, type=_NUM.Float32),
    fm.PackedElementField(name="track_id", offset=12, type=_NUM.Int32),
]
_POINT = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("track_id", "<i4")])
_COMPRESSIONS = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, "none": None}
_BONE_INDICES = SKELETON_PAIRS.reshape(-1).tolist()
_LABEL_LIFT_M = 0.3  # label this far above the box top
PLAYERS_TOPIC = "/analytics/players"
_PLAYER_FIELDS = {"track_id": "integer", "speed_mps": "number", "distance_m": "number", "x": "number", "y": "number"}
_PLAYERS_SCHEMA = {
    "title": "sportcap.PlayerMotion", "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "players": {"type": "array", "items": {"type": "object", "properties": {
            k: {"type": t} for k, t in _PLAYER_FIELDS.items()}}},
    },
}
LAYOUT_PLAYERS = 30  # plotted tracks in the layout: the most-seen ones


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=x, y=y, z=z), orientation=fm.Quaternion(w=1.0))


def _plot(title: str, field: str, track_ids: list[int]) -> dict:
    return {
        "title": title, "xAxisVal": "timestamp", "isSynced": True, "showLegend": True, "legendDisplay": "floating",
        "showXAxisLabels": True, "showYAxisLabels": True,
        "paths": [{"value": f"{PLAYERS_TOPIC}.players[:]{{track_id=={t}}}.{field}", "enabled": True,
                   "timestampMethod": "receiveTime", "label": f"#{t}",
                   "color": "#{:02x}{:02x}{:02x}".format(*track_colors(np.array([t]))[0].tolist())}
                  for t in track_ids],
    }


def foxglove_layout(track_ids: list[int]) -> dict:
    """A Foxglove layout for result.mcap: the 3D panel on the venue frame (moving points coloured
    by track id, the tracks, the venue's lines), a high camera behind one touchline, beside plots
    of `track_ids`' speed and distance (each in its track's colour) over a table of
    `/analytics/players`."""
    panels = {
        "3D!pitch": {
            "followTf": FRAME_ID, "followMode": "follow-none",
            "cameraState": {"perspective": True, "distance": 120.0, "phi": 50.0, "thetaOffset": 0.0,
                            "target": [0.0, 0.0, 0.0], "targetOffset": [0.0, 0.0, 0.0],
                            "targetOrientation": [0.0, 0.0, 0.0, 1.0], "fovy": 45.0, "near": 0.5, "far": 5000.0},
            "scene": {"backgroundColor": "#262c28"},
            "topics": {"/moving_points": {"visible": True, "colorField": "track_id", "colorMode": "colormap",
                                          "pointSize": 3},
                       "/tracks": {"visible": True}, "/venue": {"visible": True}},
        },
        "Plot!speed": _plot("Speed (m/s)", "speed_mps", track_ids),
        "Plot!distance": _plot("Distance (m)", "distance_m", track_ids),
        "Table!players": {"topicPath": f"{PLAYERS_TOPIC}.players"},
    }
    column = {"direction": "column", "first": "Plot!speed", "splitPercentage": 34,
              "second": {"direction": "column", "first": "Plot!distance", "second": "Table!players",
                         "splitPercentage": 50}}
    return {"configById": panels, "globalVariables": {}, "userNodes": {}, "playbackConfig": {"speed": 1.0},
            "layout": {"direction": "row", "first": "3D!pitch", "second": column, "splitPercentage": 62}}


def _stamp(ns: int) -> fm.Timestamp:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return fm.Timestamp(sec, nsec)


class FoxgloveWriter(AtomicFileWriter):
    """Streams FrameResults into an MCAP file (topics in the module docstring).

    sensor_poses: {sensor name: (translation (3,), rotation (3, 3))}, each sensor's pose in the
        venue frame, for `/tf`; None: no `/tf` (foxglove-sdk records a channel only with its
        first message).
    compression: "zstd" (default), "lz4" (faster, larger) or "none". lifetime_s: how long a
        track's entity stays without an update (a little over one frame period).
    venue_outline: (N, 2 | 3) polylines of the venue's lines for `/venue` (None: no `/venue`).
    layout_path: where closing the file writes its Foxglove layout (None: no layout). The
        writer counts each track id's frames for it: a few bytes per id of the session.

    Uses its own foxglove.Context, so it neither sees nor feeds other foxglove sinks (a live
    WebSocket server, another writer) in the same process.

        with FoxgloveWriter("out/result.mcap", {"lidar_1": (t, R)}) as w:
            for result in results:
                w.write(result)
    """

    def __init__(
        self,
        path,
        sensor_poses: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
        *,
        compression: str = "zstd",
        lifetime_s: float = 0.2,
        venue_outline=None,
        layout_path=None,
    ):
        if compression not in _COMPRESSIONS:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSIONS)}, got {compression!r}")
        self._tf = []
        for name, (t, r) in (sensor_poses or {}).items():
            t, r = np.asarray(t, dtype=np.float64).reshape(3), np.asarray(r, dtype=np.float64).reshape(3, 3)
            if name == FRAME_ID:
                raise InputError(f"a sensor cannot be named {FRAME_ID!r}, the frame it is placed in")
            if not (np.allclose(r.T @ r, np.eye(3), atol=1e-6) and np.linalg.det(r) > 0):
                raise InputError(f"rotation of sensor {name!r} is not a rotation matrix")
            qx, qy, qz, qw = Rotation.from_matrix(r).as_quat().tolist()
            self._tf.append((name, t.tolist(), (qx, qy, qz, qw)))
        super().__init__(path)
        self._lifetime = fm.Duration(*divmod(int(lifetime_s * 1e9), 1_000_000_000))
        self._tf_written = False
        strips = [] if venue_outline is None else venue_outline
        self._outline = [np.asarray(s, np.float64).reshape(len(s), -1) for s in strips]
        self._layout_path = layout_path
        self._motion = TrackMotion()
        self._seen: dict[int, int] = {}  # track id -> frames, for the layout's plots
        self._ctx = foxglove.Context()
        self._mcap, self._channels, self._file = None, [], None
        try:
            self._file = GuardedFile(self._tmp, self.path)  # foxglove-sdk would not say which OS error it met
            self._mcap = foxglove.open_mcap(
                self._file, context=self._ctx,
                writer_options=MCAPWriteOptions(compression=_COMPRESSIONS[compression]),
            )
            self._points = PointCloudChannel("/moving_points", context=self._ctx)
            self._scene = SceneUpdateChannel("/tracks", context=self._ctx)
            self._tf_channel = FrameTransformChannel("/tf", context=self._ctx)
            self._venue = SceneUpdateChannel("/venue", context=self._ctx)
            self._players = foxglove.Channel(PLAYERS_TOPIC, schema=_PLAYERS_SCHEMA, context=self._ctx)
            self._channels = [self._points, self._scene, self._tf_channel, self._venue, self._players]
        except BaseException:
            self.abort()
            raise

    def _write_once(self, stamp_ns: int) -> None:
        """The file's messages that never change, at `stamp_ns`: the sensor poses and the venue's lines."""
        ts = _stamp(stamp_ns)
        if self._outline:
            white = fm.Color(r=0.9, g=0.9, b=0.9, a=1.0)
            self._venue.log(fm.SceneUpdate(entities=[fm.SceneEntity(
                timestamp=ts, frame_id=FRAME_ID, id="venue", frame_locked=True,
                lines=[fm.LinePrimitive(
                    type=fm.LinePrimitiveLineType.LineStrip, pose=_pose(), thickness=2.0, scale_invariant=True,
                    points=[fm.Point3(x=p[0], y=p[1], z=p[2] if len(p) > 2 else 0.0) for p in strip.tolist()],
                    color=white) for strip in self._outline],
            )]), log_time=stamp_ns)
        for name, (x, y, z), (qx, qy, qz, qw) in self._tf:
            self._tf_channel.log(fm.FrameTransform(
                timestamp=ts, parent_frame_id=FRAME_ID, child_frame_id=name,
                translation=fm.Vector3(x=x, y=y, z=z), rotation=fm.Quaternion(x=qx, y=qy, z=qz, w=qw),
            ), log_time=stamp_ns)
        self._tf_written = True

    def write(self, result: FrameResult) -> None:
        """Write one frame: its point cloud and scene update (and, first, the sensor poses)."""
        self._check_open()
        stamp = int(result.stamp_ns)
        if not self._tf_written:
            self._write_once(stamp)
        ts = _stamp(stamp)

        pts = np.asarray(result.moving_points).reshape(-1, 3)
        rec = np.empty(len(pts), _POINT)
        rec["x"], rec["y"], rec["z"] = pts.T
        rec["track_id"] = np.asarray(result.point_track).reshape(-1)
        self._points.log(fm.PointCloud(timestamp=ts, frame_id=FRAME_ID, pose=_pose(), point_stride=_POINT.itemsize,
                                       fields=_FIELDS, data=rec.tobytes()), log_time=stamp)
        self._scene.log(fm.SceneUpdate(entities=self._entities(result, ts)), log_time=stamp)
        self._log_players(result, ts, stamp)

    def _log_players(self, result: FrameResult, ts: fm.Timestamp, stamp: int) -> None:
        ids = np.asarray(result.track_ids, dtype=np.int64).reshape(-1)
        speed, distance = self._motion.update(stamp, ids, result.velocity)
        xy = np.asarray(result.position, dtype=np.float64).reshape(-1, 3)[:, :2]
        players = []
        for tid, s, d, (x, y) in zip(ids.tolist(), speed.tolist(), distance.tolist(), xy.tolist()):
            if np.isnan(d):  # no finite velocity this frame
                continue
            players.append({"track_id": tid, "speed_mps": round(s, 4), "distance_m": round(d, 4),
                            "x": round(x, 4), "y": round(y, 4)})
            self._seen[tid] = self._seen.get(tid, 0) + 1
        self._players.log({"timestamp": {"sec": ts.sec, "nsec": ts.nsec}, "players": players}, log_time=stamp)

    def _entities(self, result: FrameResult, ts: fm.Timestamp) -> list[fm.SceneEntity]:
        ids = np.asarray(result.track_ids, dtype=np.int64).reshape(-1)
        rgb = (track_colors(ids) / 255.0).tolist()
        pos = np.asarray(result.position, dtype=np.float64).reshape(-1, 3).tolist()
        size = np.asarray(result.size, dtype=np.float64).reshape(-1, 3).tolist()
        bones = [None] * len(ids)
        if result.skeletons is not None:
            joints = np.asarray(result.skeletons, dtype=np.float64).reshape(-1, NUM_JOINTS, 3)
            bones = [j.tolist() if np.isfinite(j).all() else None for j in joints]
        out = []
        for tid, (r, g, b), (x, y, _), (ln, wd, ht), joints in zip(ids.tolist(), rgb, pos, size, bones):
            lines = None
            if joints is not None:
                lines = [fm.LinePrimitive(
                    type=fm.LinePrimitiveLineType.LineList, pose=_pose(), thickness=3.0, scale_invariant=True,
                    points=[fm.Point3(x=jx, y=jy, z=jz) for jx, jy, jz in joints],
                    color=fm.Color(r=r, g=g, b=b, a=1.0), indices=_BONE_INDICES,
                )]
            out.append(fm.SceneEntity(
                timestamp=ts, frame_id=FRAME_ID, id=str(tid), lifetime=self._lifetime,
                cubes=[fm.CubePrimitive(pose=_pose(x, y, ht / 2), size=fm.Vector3(x=ln, y=wd, z=ht),
                                        color=fm.Color(r=r, g=g, b=b, a=0.4))],
                texts=[fm.TextPrimitive(pose=_pose(x, y, ht + _LABEL_LIFT_M), billboard=True, font_size=14.0,
                                        scale_invariant=True, color=fm.Color(r=r, g=g, b=b, a=1.0),
                                        text=f"#{tid}")],
                lines=lines,
            ))
        return out

    def _finish(self) -> None:
        if not self._tf_written:  # no frames: still record the sensor poses
            self._write_once(0)
        self._close_sdk()
        self._file.close()  # OutputError naming the file for the first write that failed
        if self._layout_path is not None:
            most_seen = sorted(self._seen, key=lambda t: (-self._seen[t], t))[:LAYOUT_PLAYERS]
            with atomic_path(self._layout_path) as tmp:
                tmp.write_text(json.dumps(foxglove_layout(sorted(most_seen)), indent=1))

    def _discard(self) -> None:
        try:
            self._close_sdk()
        except Exception:  # already failing: the temporary file is removed next
            pass
        if self._file is not None:
            self._file.discard()

    def _close_sdk(self) -> None:
        for channel in self._channels:
            channel.close()
        if self._mcap is not None:
            self._mcap.close()
