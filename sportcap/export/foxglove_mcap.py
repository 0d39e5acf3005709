"""`result.mcap`: the pipeline's results for Foxglove, written with foxglove-sdk (protobuf).

Topics, all in frame "venue", log time = message time = the frame's stamp_ns:

- `/moving_points` foxglove.PointCloud: packed little-endian float32 x, y, z and int32 track_id
  (-1: no track), 16 bytes a point;
- `/tracks` foxglove.SceneUpdate: one SceneEntity per confirmed track, id "<track id>", with a
  box standing on the ground, a "#<id>" label above it and, when the frame has skeletons, a
  LINE_LIST of SMPL's 23 bones (none for a NaN skeleton); a fixed colour per id; entities expire after `lifetime_s`, so a
  lost track's box goes without an explicit deletion;
- `/tf` foxglove.FrameTransform: venue -> sensor for each sensor, once, at the first frame's stamp.

Meshes stay out of this file: Foxglove triangle lists cost about 250 ms a frame for 25 bodies.
"""

from __future__ import annotations

import foxglove
import numpy as np
from foxglove import messages as fm
from foxglove.channels import FrameTransformChannel, PointCloudChannel, SceneUpdateChannel
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from scipy.spatial.transform import Rotation

from sportcap.export import NUM_JOINTS, SKELETON_PAIRS, AtomicFileWriter, track_colors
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


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=x, y=y, z=z), orientation=fm.Quaternion(w=1.0))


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
    ):
        if compression not in _COMPRESSIONS:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSIONS)}, got {compression!r}")
        self._tf = []
        for name, (t, r) in (sensor_poses or {}).items():
            t, r = np.asarray(t, dtype=np.float64).reshape(3), np.asarray(r, dtype=np.float64).reshape(3, 3)
            if name == FRAME_ID:
                raise ValueError(f"a sensor cannot be named {FRAME_ID!r}, the frame it is placed in")
            if not (np.allclose(r.T @ r, np.eye(3), atol=1e-6) and np.linalg.det(r) > 0):
                raise ValueError(f"rotation of sensor {name!r} is not a rotation matrix")
            qx, qy, qz, qw = Rotation.from_matrix(r).as_quat().tolist()
            self._tf.append((name, t.tolist(), (qx, qy, qz, qw)))
        super().__init__(path)
        self._lifetime = fm.Duration(*divmod(int(lifetime_s * 1e9), 1_000_000_000))
        self._tf_written = False
        self._ctx = foxglove.Context()
        self._mcap, self._channels = None, []
        try:
            self._mcap = foxglove.open_mcap(
                self._tmp, context=self._ctx,
                writer_options=MCAPWriteOptions(compression=_COMPRESSIONS[compression]),
            )
            self._points = PointCloudChannel("/moving_points", context=self._ctx)
            self._scene = SceneUpdateChannel("/tracks", context=self._ctx)
            self._tf_channel = FrameTransformChannel("/tf", context=self._ctx)
            self._channels = [self._points, self._scene, self._tf_channel]
        except BaseException:
            self.abort()
            raise

    def _write_tf(self, stamp_ns: int) -> None:
        ts = _stamp(stamp_ns)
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
            self._write_tf(stamp)
        ts = _stamp(stamp)

        pts = np.asarray(result.moving_points).reshape(-1, 3)
        rec = np.empty(len(pts), _POINT)
        rec["x"], rec["y"], rec["z"] = pts.T
        rec["track_id"] = np.asarray(result.point_track).reshape(-1)
        self._points.log(fm.PointCloud(timestamp=ts, frame_id=FRAME_ID, pose=_pose(), point_stride=_POINT.itemsize,
                                       fields=_FIELDS, data=rec.tobytes()), log_time=stamp)
        self._scene.log(fm.SceneUpdate(entities=self._entities(result, ts)), log_time=stamp)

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
            self._write_tf(0)
        self._close_sdk()

    def _discard(self) -> None:
        try:
            self._close_sdk()
        except Exception:  # already failing: the temporary file is removed next
            pass

    def _close_sdk(self) -> None:
        for channel in self._channels:
            channel.close()
        if self._mcap is not None:
            self._mcap.close()
