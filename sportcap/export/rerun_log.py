"""`session.rrd`: the pipeline's results as a Rerun recording with its own viewer layout.

Written with `rr.RecordingStream(...).save(...)`: no viewer is started and nothing goes over the
network. Open it with `rerun session.rrd`. Entities (venue frame, z up):

- `venue/background` (static): the background point cloud, logged once;
- `venue/outline` (static): the venue's lines as line strips;
- `moving_points`: the frame's foreground points coloured by track (grey: no track), thinned to
  at most `max_moving_points` (default 2,000). Size, not time, is why: a point costs about 16 bytes
  a frame in the file, so 5,000 points would take a 90-minute match at 10 Hz from 2 GB to 4 GB;
- `tracks/boxes`: one box per confirmed track, labelled "#<id>", a fixed colour per id;
- `tracks/trails`: the last `trail_s` seconds of each current track's ground position;
- `players/<id>/skeleton`: SMPL's 24 joints as keypoints, bones drawn from the static
  AnnotationContext on `players`; cleared when the track has no skeleton (or a NaN one). Rerun
  keeps about 8 kB of memory for every entity ever logged, so this grows with the number of
  distinct track ids;
- `players/<id>/mesh` (only with a `body_model`): the body mesh posed by the frame's SMPL
  parameters, its own entity so the viewer's blueprint panel shows or hides it per player. About
  160 kB a body a frame in the file (13k vertices): for short sessions;
- `stats/num_tracks`: the number of confirmed tracks, plotted in the time-series view.

Timelines: `frame` (the frame index) and `time`, a timestamp when stamps are Unix-epoch
nanoseconds, else (stamps counted from the session start, as the simulator writes) a duration.
"""

from __future__ import annotations

import uuid
from collections import deque

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from sportcap.body.skeleton import JOINT_NAMES
from sportcap.export import NUM_JOINTS, SKELETON_PAIRS, AtomicFileWriter, track_colors
from sportcap.records import FrameResult

# Stamps from 2000-01-01 on are read as Unix-epoch time, earlier ones as time since the start.
_EPOCH_FROM_NS = 946_684_800 * 1_000_000_000
_TRAIL_Z = 0.02  # just above the ground grid
_KEYPOINT_IDS = np.arange(NUM_JOINTS, dtype=np.uint16)
_SKELETON_CLASS = 0

# A file sink with a footer keeps every chunk's entry of the footer's manifest in memory until the
# file closes (up to about 10 kB for a player's skeleton chunk), and each chunk costs file space.
# The default batcher (a 0.2 s tick) makes a chunk per entity every few frames at pipeline rates,
# about 1 GB of each over a match; flushing every 100 frames ourselves makes one chunk per entity
# per flush, which leaves the footer's entries as what this writer's memory grows by (up to about
# 2 kB a frame with 22 players, tools/bench_rrd_memory.py; nothing with write_footer=False). Flushing less often trades fewer
# entries for larger batches held in memory (300 frames: less than half the growth, 30 MB more
# to start with), so it was left at 100.
_FLUSH_EVERY_FRAMES = 100


def _rgba32(rgb: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 -> (N,) uint32 0xRRGGBBAA, opaque: the form rerun takes without converting."""
    c = rgb.astype(np.uint32)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | np.uint32(0xFF)


def default_blueprint() -> rrb.Blueprint:
    """The layout saved in the file: the 3D venue over a plot of the track count, timeline panel open."""
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Spatial3DView(name="Venue", origin="/", contents=["+ /**", "- /stats/**"]),
            rrb.TimeSeriesView(name="Confirmed tracks", origin="/stats"),
            row_shares=[4, 1],
        ),
        rrb.TimePanel(state="expanded", timeline="frame"),
    )


class RerunWriter(AtomicFileWriter):
    """Streams FrameResults into an .rrd file (entities in the module docstring).

    static_points: (N, 3) background cloud, logged once; pass it downsampled (a few 10k points).
    venue_outline: (N, 2 | 3) polyline, or a sequence of them, of the venue's lines (z = 0 for 2D).
    body_model: a sportcap BodyModel to draw each frame's `bodies` as meshes with (None: no meshes).
    max_moving_points: per-frame cap; more moving points are thinned by a regular stride (None:
        keep all). trail_s: trail length in seconds. recording_id: default a random UUID.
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
        venue_outline: np.ndarray | None = None,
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
        self._epoch: bool | None = None       # decided by the first frame
        self._rec = rr.RecordingStream(app_id, recording_id=recording_id or str(uuid.uuid4()),
                                       batcher_config=rr.ChunkBatcherConfig.NEVER())
        self._frames = 0
        # Wall-clock log_time would only add a meaningless timeline to the file.
        self._rec.set_log_time_enabled(False)
        try:
            self._rec.save(self._tmp, default_blueprint=default_blueprint(), write_footer=write_footer)
            self._log_static(venue_outline)
            if static_points is not None:
                self.write_static(static_points)
        except BaseException:
            self.abort()
            raise

    def _log_static(self, venue_outline) -> None:
        rec = self._rec
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if venue_outline is not None:
            strips = [venue_outline] if np.ndim(venue_outline) == 2 else list(venue_outline)
            strips = [np.pad(np.asarray(s, np.float32), ((0, 0), (0, 3 - np.shape(s)[1]))) for s in strips]
            rec.log("venue/outline", rr.LineStrips3D(strips, colors=(220, 220, 220), radii=0.05), static=True)
        rec.log("players", rr.AnnotationContext([rr.ClassDescription(
            info=rr.AnnotationInfo(id=_SKELETON_CLASS, label="SMPL"),
            keypoint_annotations=[rr.AnnotationInfo(id=j, label=n) for j, n in enumerate(JOINT_NAMES)],
            keypoint_connections=[tuple(p) for p in SKELETON_PAIRS.tolist()],
        )]), static=True)
        rec.log("stats/num_tracks", rr.SeriesLines(names="confirmed tracks", widths=2.0), static=True)
        # What never changes goes once, static, and the per-frame rows carry only what does:
        # half the logging cost (a skeleton: 50 us instead of 200 us).
        rec.log("moving_points", rr.Points3D.from_fields(radii=0.03), static=True)
        rec.log("tracks/boxes", rr.Boxes3D.from_fields(radii=0.02), static=True)
        rec.log("tracks/trails", rr.LineStrips3D.from_fields(radii=0.04), static=True)

    def write_static(self, points: np.ndarray) -> None:
        """Log (or replace) the static background cloud, (N, 3) venue frame."""
        self._check_open()
        pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        self._rec.log("venue/background", rr.Points3D(pts, colors=(90, 90, 100), radii=0.02), static=True)

    def _set_time(self, result: FrameResult) -> None:
        stamp = int(result.stamp_ns)
        if self._epoch is None:
            self._epoch = stamp >= _EPOCH_FROM_NS
        self._rec.set_time("frame", sequence=int(result.frame))
        if self._epoch:
            self._rec.set_time("time", timestamp=np.datetime64(stamp, "ns"))
        else:
            self._rec.set_time("time", duration=np.timedelta64(stamp, "ns"))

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
        rec.log("moving_points", rr.Points3D.from_fields(positions=pts, colors=_rgba32(track_colors(owner))))

        ids = np.asarray(result.track_ids, dtype=np.int64).reshape(-1)
        colors = _rgba32(track_colors(ids))
        pos = np.asarray(result.position, dtype=np.float32).reshape(-1, 3)
        half = np.asarray(result.size, dtype=np.float32).reshape(-1, 3) / 2
        centers = np.column_stack([pos[:, :2], half[:, 2]])  # boxes stand on the ground
        rec.log("tracks/boxes", rr.Boxes3D.from_fields(centers=centers, half_sizes=half, colors=colors,
                                                       labels=[f"#{i}" for i in ids.tolist()]))
        rec.log("tracks/trails", rr.LineStrips3D.from_fields(
            strips=self._trail_strips(int(result.stamp_ns), ids, pos), colors=colors))
        rec.log("stats/num_tracks", rr.Scalars(len(ids)))
        self._log_players(ids, colors, result)
        self._frames += 1
        if self._frames % _FLUSH_EVERY_FRAMES == 0:
            rec.flush(timeout_sec=0)  # start the flush, don't wait for it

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

    def _log_players(self, ids: np.ndarray, colors: np.ndarray, result: FrameResult) -> None:
        """Skeletons (and meshes) of the tracks that have finite joints; the others are cleared."""
        rec = self._rec
        shown = set()
        if result.skeletons is not None:
            joints = np.asarray(result.skeletons, dtype=np.float32).reshape(-1, NUM_JOINTS, 3)
            ok = np.isfinite(joints).all(axis=(1, 2))
            verts = self._meshes(result, ok)
            for tid, color, j, v in zip(ids[ok].tolist(), colors[ok].tolist(), joints[ok], verts):
                path = f"players/{tid}"
                if tid not in self._styled:
                    rec.log(f"{path}/skeleton", rr.Points3D.from_fields(keypoint_ids=_KEYPOINT_IDS, class_ids=_SKELETON_CLASS,
                                                                       colors=np.uint32(color), radii=0.04), static=True)
                    if self._faces is not None:
                        rec.log(f"{path}/mesh", rr.Mesh3D.from_fields(triangle_indices=self._faces,
                                                                     albedo_factor=np.uint32(color)), static=True)
                    self._styled.add(tid)
                rec.log(f"{path}/skeleton", rr.Points3D.from_fields(positions=j))
                if v is not None:
                    rec.log(f"{path}/mesh", rr.Mesh3D.from_fields(vertex_positions=v))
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
        self._rec.flush()
        self._rec.disconnect()

    def _discard(self) -> None:
        try:
            self._rec.disconnect()
        except Exception:  # already failing: the temporary file is removed next
            pass
