"""`session.rrd`: the pipeline's results as a Rerun recording with its own viewer layout.

Written with `rr.RecordingStream(...).save(...)`: no viewer is started and nothing goes over the
network. Open it with `rerun session.rrd` (and `rerun session.rrd analytics.rrd` for the team
layer of sportcap.export.rerun_teams: files with the same recording id open as one recording).
Entities (venue frame, z up; `scene` is sportcap.export.scene):

- `venue/outline` (static): the venue's lines (a football pitch's markings: scene.pitch_lines);
- `venue/background` (static): the static scene once, a voxel-thinned cloud (scene.StaticBackground);
- `moving_points`: the frame's foreground points coloured by track (grey: no track), thinned to
  at most `max_moving_points` (default 2,000). Size, not time, is why: a point costs about 16 bytes
  a frame in the file, so 5,000 points would take a 90-minute match at 10 Hz from 2 GB to 4 GB;
- `tracks/boxes`: one thin wireframe box per confirmed track, a fixed colour per id;
- `tracks/labels`: the player's one label, "#<id>", on a marker above his head (the box's top);
- `tracks/trails`: the last `trail_s` seconds of each current track's ground position;
- `players/<id>/skeleton`: SMPL's 24 joints as keypoints, bones drawn from the static
  AnnotationContext on `players`; the joint names show on hover only (`show_labels` false);
  cleared when the track has no skeleton (or a NaN one). Rerun keeps about 8 kB of memory for
  every entity ever logged, so this grows with the number of distinct track ids;
- `players/<id>/mesh` (only with a `body_model`): the body mesh posed by the frame's SMPL
  parameters, its own entity so the viewer's blueprint panel shows or hides it per player. About
  160 kB a body a frame in the file (13k vertices): for short sessions;
- `analytics/speed/<id>`, `analytics/distance/<id>`: the track's speed (m/s) and the distance
  it has covered (m) as time series (sportcap.export.motion: the tracker's filtered velocity,
  integrated), in the player's colour, named "#<id>";
- `analytics/table/<id>`: the same two numbers to the centimetre as `speed_mps` and
  `distance_m` (AnyValues), the rows of the layout's table;
- `stats/num_tracks`: the number of confirmed tracks.

Timelines: `frame` (the frame index) and `time`, a timestamp when stamps are Unix-epoch
nanoseconds, else (stamps counted from the session start, as the simulator writes) a duration.
The layout, and what the two files share, is sportcap.export.rerun_layout's.
"""

from __future__ import annotations

import uuid
from collections import deque
from collections.abc import Sequence

import numpy as np
import rerun as rr
from rerun_bindings import check_for_rrd_footer  # rerun's own test of a finished .rrd

from sportcap.body.skeleton import JOINT_NAMES
from sportcap.errors import OutputError
from sportcap.export import NUM_JOINTS, SKELETON_PAIRS, AtomicFileWriter, track_colors
from sportcap.export.motion import TrackMotion
from sportcap.export.rerun_layout import (
    EPOCH_FROM_NS,
    FLUSH_EVERY_FRAMES,
    LABEL_LIFT_M,
    SERIES,
    default_blueprint,
    rgba32,
    set_time,
)
from sportcap.export.sinks import RrdPipe
from sportcap.records import FrameResult

_TRAIL_Z = 0.02  # just above the ground grid
_KEYPOINT_IDS = np.arange(NUM_JOINTS, dtype=np.uint16)
_SKELETON_CLASS = 0


def _bounds(strips: list[np.ndarray]) -> tuple[float, float, float, float] | None:
    if not strips:
        return None
    xy = np.vstack([s[:, :2] for s in strips])
    return float(xy[:, 0].min()), float(xy[:, 0].max()), float(xy[:, 1].min()), float(xy[:, 1].max())


class RerunWriter(AtomicFileWriter):
    """Streams FrameResults into an .rrd file (entities and layout in the module docstring).

    static_points: (N, 3) background cloud, logged once; pass it thinned (a few 10k points), or
        later with `write_static` (`StaticBackground` picks it from the first frames).
    venue_outline: (N, 2 | 3) polyline, or a sequence of them, of the venue's lines (z = 0 for 2D);
        their extent places the layout's camera.
    body_model: a sportcap BodyModel to draw each frame's `bodies` as meshes with (None: no meshes).
    max_moving_points: per-frame cap; more moving points are thinned by a regular stride (None:
        keep all). trail_s: trail length in seconds. recording_id: default a random UUID (files
        meant to open together, as analytics.rrd with this one, share it: `recording_id`).
    write_footer: end the file with rerun's footer, the manifest of every chunk, which readers
        use for random access (`RrdReader.store()` needs it; without it rerun reads the file as
        its legacy format, front to back). The sink keeps the manifest in memory until the file
        closes, which is what this writer's memory grows by; False keeps it flat, and
        `rerun rrd optimize FILE -o OUT` writes a copy with a footer later.

        with RerunWriter("out/session.rrd", background, outline) as w:
            for result in results:
                w.write(result)
    """

    def __init__(
        self,
        path,
        static_points: np.ndarray | None = None,
        venue_outline: np.ndarray | Sequence[np.ndarray] | None = None,
        app_id: str = "sportcap",
        *,
        recording_id: str | None = None,
        max_moving_points: int | None = 2000,
        trail_s: float = 2.0,
        body_model=None,
        write_footer: bool = True,
    ):
        if max_moving_points is not None and max_moving_points < 1:
            raise ValueError(f"max_moving_points must be positive or None, not {max_moving_points}")
        super().__init__(path)
        self._max_points = max_moving_points
        self._body = body_model
        self._faces = body_model.faces.numpy().astype(np.uint32) if body_model is not None else None
        self._trail_ns = int(trail_s * 1e9)
        self._trails: dict[int, deque] = {}  # track id -> (stamp_ns, x, y), oldest first
        self._skeletons: set[int] = set()    # players whose skeleton entity currently shows
        self._styled: set[int] = set()       # players with a static skeleton style, forgotten with their trail
        self._motion = TrackMotion()
        self._series: dict[int, list] = {}   # track id -> (frame, stamp_ns, speed, distance) since the last flush
        self._epoch: bool | None = None       # decided by the first frame
        self.recording_id = recording_id or str(uuid.uuid4())
        self._rec = rr.RecordingStream(app_id, recording_id=self.recording_id,
                                       batcher_config=rr.ChunkBatcherConfig.NEVER())
        self._frames = 0
        # Wall-clock log_time would only add a meaningless timeline to the file.
        self._rec.set_log_time_enabled(False)
        strips = []
        if venue_outline is not None:
            one = isinstance(venue_outline, np.ndarray) and venue_outline.ndim == 2
            strips = [venue_outline] if one else list(venue_outline)
            strips = [np.pad(np.asarray(s, np.float32), ((0, 0), (0, 3 - np.shape(s)[1]))) for s in strips]
        self._footer, self._pipe = write_footer, None
        try:
            self._pipe = RrdPipe(self._tmp, self.path)  # rerun's file sink hangs after a failed write
            self._rec.save(self._pipe.fifo, default_blueprint=default_blueprint(_bounds(strips)),
                           write_footer=write_footer)
            self._log_static(strips)
            if static_points is not None:
                self.write_static(static_points)
        except BaseException:
            self.abort()
            raise

    def _log_static(self, strips: list[np.ndarray]) -> None:
        rec = self._rec
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if strips:
            rec.log("venue/outline", rr.LineStrips3D(strips, colors=(225, 225, 225), radii=rr.Radius.ui_points(1.0)),
                    static=True)
        # The joint names stay in the context for the hover text; the skeletons' show_labels is false.
        rec.log("players", rr.AnnotationContext([rr.ClassDescription(
            info=rr.AnnotationInfo(id=_SKELETON_CLASS, label="SMPL"),
            keypoint_annotations=[rr.AnnotationInfo(id=j, label=n) for j, n in enumerate(JOINT_NAMES)],
            keypoint_connections=[tuple(p) for p in SKELETON_PAIRS.tolist()],
        )]), static=True)
        rec.log("stats/num_tracks", rr.SeriesLines(names="confirmed tracks", widths=2.0), static=True)
        # What never changes goes once, static, and the per-frame rows carry only what does:
        # half the logging cost (a skeleton: 50 us instead of 200 us).
        rec.log("moving_points", rr.Points3D.from_fields(radii=0.03), static=True)
        rec.log("tracks/boxes", rr.Boxes3D.from_fields(radii=rr.Radius.ui_points(0.5), fill_mode="MajorWireframe"),
                static=True)
        rec.log("tracks/labels", rr.Points3D.from_fields(radii=rr.Radius.ui_points(3.0), show_labels=True), static=True)
        rec.log("tracks/trails", rr.LineStrips3D.from_fields(radii=rr.Radius.ui_points(1.5)), static=True)

    def write_static(self, points: np.ndarray) -> None:
        """Log (or replace) the static background cloud, (N, 3) venue frame."""
        self._check_open()
        pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        self._rec.log("venue/background", rr.Points3D(pts, colors=(80, 90, 84), radii=rr.Radius.ui_points(1.0)),
                      static=True)

    def _set_time(self, result: FrameResult) -> None:
        if self._epoch is None:
            self._epoch = int(result.stamp_ns) >= EPOCH_FROM_NS
        set_time(self._rec, int(result.frame), int(result.stamp_ns), self._epoch)

    def write(self, result: FrameResult) -> None:
        """Log one frame."""
        self._check_open()
        rec = self._rec
        self._set_time(result)

        pts = np.asarray(result.moving_points, dtype=np.float32).reshape(-1, 3)
        owner = np.asarray(result.point_track).reshape(-1)
        if self._max_points is not None and len(pts) > self._max_points:
            keep = np.arange(self._max_points) * len(pts) // self._max_points
            pts, owner = pts[keep], owner[keep]
        rec.log("moving_points", rr.Points3D.from_fields(positions=pts, colors=rgba32(track_colors(owner))))

        ids = np.asarray(result.track_ids, dtype=np.int64).reshape(-1)
        colors = rgba32(track_colors(ids))
        pos = np.asarray(result.position, dtype=np.float32).reshape(-1, 3)
        half = np.asarray(result.size, dtype=np.float32).reshape(-1, 3) / 2
        centers = np.column_stack([pos[:, :2], half[:, 2]])  # boxes stand on the ground
        rec.log("tracks/boxes", rr.Boxes3D.from_fields(centers=centers, half_sizes=half, colors=colors))
        heads = np.column_stack([pos[:, :2], pos[:, 2] + LABEL_LIFT_M])
        rec.log("tracks/labels", rr.Points3D.from_fields(positions=heads, colors=colors,
                                                         labels=[f"#{i}" for i in ids.tolist()]))
        rec.log("tracks/trails", rr.LineStrips3D.from_fields(
            strips=self._trail_strips(int(result.stamp_ns), ids, pos), colors=colors))
        rec.log("stats/num_tracks", rr.Scalars(len(ids)))
        self._log_players(ids, colors, result)
        self._log_motion(int(result.stamp_ns), int(result.frame), ids, result.velocity)
        self._frames += 1
        if self._frames % FLUSH_EVERY_FRAMES == 0:
            self._send_series()
            rec.flush(timeout_sec=0)  # start the flush, don't wait for it

    def _log_motion(self, stamp_ns: int, frame: int, ids: np.ndarray, velocity: np.ndarray) -> None:
        """Each track's speed and distance so far (sportcap.export.motion), held for `_send_series`."""
        speed, distance = self._motion.update(stamp_ns, ids, velocity)
        for tid, s, d in zip(ids.tolist(), speed.tolist(), distance.tolist()):
            if not np.isnan(d):  # NaN: no finite velocity this frame
                self._series.setdefault(tid, []).append((frame, stamp_ns, s, d))

    def _send_series(self) -> None:
        """The held speed and distance as columns, a call per track and series instead of one per
        frame (a third of this writer's time at 22 players when logged a frame at a time); the
        table's copy to the centimetre, what it shows, without 15 digits."""
        for tid, held in self._series.items():
            frame, stamp, speed, dist = (np.array(c) for c in zip(*held))
            when = (rr.TimeColumn("time", timestamp=stamp.astype("datetime64[ns]")) if self._epoch
                    else rr.TimeColumn("time", duration=stamp.astype("timedelta64[ns]")))
            index = [rr.TimeColumn("frame", sequence=frame), when]
            self._rec.send_columns(f"analytics/speed/{tid}", index, rr.Scalars.columns(scalars=speed))
            self._rec.send_columns(f"analytics/distance/{tid}", index, rr.Scalars.columns(scalars=dist))
            self._rec.send_columns(f"analytics/table/{tid}", index,
                                   rr.AnyValues.columns(speed_mps=speed.round(2), distance_m=dist.round(2)))
        self._series = {}

    def _trail_strips(self, stamp_ns: int, ids: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """(K, T, 3) float32 trails of the K current tracks, the last T frames at most; shorter
        ones repeat their newest point (a zero-length tail draws nothing), because one array
        converts several times faster than K strips. Forgets tracks unseen for trail_s, which
        keeps this state flat over a match."""
        for tid, xy in zip(ids.tolist(), pos[:, :2].tolist()):
            self._trails.setdefault(tid, deque()).append((stamp_ns, *xy))
        oldest = stamp_ns - self._trail_ns
        for tid in list(self._trails):
            trail = self._trails[tid]
            while trail and trail[0][0] < oldest:
                trail.popleft()
            if not trail:
                del self._trails[tid]
                self._styled.discard(tid)
        trails = [np.array(self._trails[tid], dtype=np.float64)[:, 1:] for tid in ids.tolist()]
        out = np.full((len(trails), max(map(len, trails), default=0), 3), _TRAIL_Z, dtype=np.float32)
        for strip, t in zip(out, trails):
            strip[:len(t), :2] = t
            strip[len(t):, :2] = t[-1]
        return out

    def _style(self, tid: int, color: int) -> None:
        """A new (or returning) player's static style: skeleton, mesh and series colour."""
        rec = self._rec
        path = f"players/{tid}"
        rec.log(f"{path}/skeleton", rr.Points3D.from_fields(
            keypoint_ids=_KEYPOINT_IDS, class_ids=_SKELETON_CLASS, colors=np.uint32(color), radii=0.05,
            show_labels=False), static=True)
        if self._faces is not None:
            rec.log(f"{path}/mesh", rr.Mesh3D.from_fields(triangle_indices=self._faces, albedo_factor=np.uint32(color)),
                    static=True)
        for series in SERIES:
            rec.log(f"analytics/{series}/{tid}", rr.SeriesLines(names=f"#{tid}", colors=np.uint32(color), widths=1.5),
                    static=True)
        self._styled.add(tid)

    def _log_players(self, ids: np.ndarray, colors: np.ndarray, result: FrameResult) -> None:
        """Skeletons (and meshes) of the tracks that have finite joints; the others are cleared."""
        rec = self._rec
        for tid, color in zip(ids.tolist(), colors.tolist()):
            if tid not in self._styled:
                self._style(tid, color)
        shown = set()
        if result.skeletons is not None:
            joints = np.asarray(result.skeletons, dtype=np.float32).reshape(-1, NUM_JOINTS, 3)
            ok = np.isfinite(joints).all(axis=(1, 2))
            verts = self._meshes(result, ok)
            for tid, j, v in zip(ids[ok].tolist(), joints[ok], verts):
                rec.log(f"players/{tid}/skeleton", rr.Points3D.from_fields(positions=j))
                if v is not None:
                    rec.log(f"players/{tid}/mesh", rr.Mesh3D.from_fields(vertex_positions=v))
                shown.add(tid)
        # Latest-at semantics would keep a vanished player's last pose on screen.
        for tid in self._skeletons - shown:
            rec.log(f"players/{tid}/skeleton", rr.Clear(recursive=False))
            if self._faces is not None:
                rec.log(f"players/{tid}/mesh", rr.Clear(recursive=False))
        self._skeletons = shown

    def _meshes(self, result: FrameResult, ok: np.ndarray) -> list:
        """(V, 3) float32 posed vertices of the rows `ok` with finite bodies (None per row without)."""
        n = int(ok.sum())
        if self._body is None or result.bodies is None or not n:
            return [None] * n
        import torch

        b = result.bodies
        params = [np.asarray(a, np.float32)[ok] for a in (b.global_orient, b.body_pose, b.betas, b.transl)]
        good = np.all([np.isfinite(a).all(axis=1) for a in params], axis=0)
        out: list = [None] * n
        if good.any():
            with torch.no_grad():
                v = self._body(*(torch.from_numpy(a[good]) for a in params)).vertices.numpy()
            for i, vi in zip(np.flatnonzero(good), v):
                out[i] = vi
        return out

    def _finish(self) -> None:
        self._send_series()
        self._rec.flush()
        self._rec.disconnect()
        self._pipe.finish()  # OutputError naming the file for a write that failed
        if self._footer and not check_for_rrd_footer(self._tmp):
            raise OutputError(f"{self.path}: rerun closed the file without its footer")

    def _discard(self) -> None:
        try:
            self._rec.disconnect()
        except Exception:  # already failing: the temporary file is removed next
            pass
        if self._pipe is not None:
            self._pipe.abort()
