"""`session.rrd`: the pipeline's results as a Rerun recording with its own viewer layout.

Written with `rr.RecordingStream(...).save(...)`: no viewer is started and nothing goes over the
network. Open it with `rerun session.rrd` (and `rerun session.rrd analytics.rrd` for the team
layer `write_team_recording` adds: files with the same recording id open as one recording).
Entities (venue frame, z up):

- `venue/outline` (static): the venue's lines (a football pitch's markings: `pitch_lines`);
- `venue/background` (static): the static scene once, a voxel-thinned cloud (`StaticBackground`);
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
The layout (`default_blueprint`): the 3D view from a high broadcast camera's place
(`broadcast_eye`), beside it the speed plot, then distance, team shape (of analytics.rrd) and
track count as tabs, then the table of `analytics/table` at the time cursor; the time panel
paused on the frame timeline at the first frame, the blueprint and selection panels collapsed.
"""

from __future__ import annotations

import uuid
from collections import deque
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun_bindings import check_for_rrd_footer  # rerun's own test of a finished .rrd

from sportcap.atomic import atomic_path
from sportcap.body.skeleton import JOINT_NAMES
from sportcap.errors import InputError, OutputError
from sportcap.export import NUM_JOINTS, SKELETON_PAIRS, AtomicFileWriter, track_colors
from sportcap.export.motion import TrackMotion
from sportcap.export.sinks import RrdPipe
from sportcap.records import FrameResult

# Stamps from 2000-01-01 on are read as Unix-epoch time, earlier ones as time since the start.
_EPOCH_FROM_NS = 946_684_800 * 1_000_000_000
_TRAIL_Z = 0.02  # just above the ground grid
_LABEL_LIFT_M = 0.35  # a player's marker and label this far above his head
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


# Football's markings, IFAB Law 1, metres (mplsoccer's "custom" pitch has the same numbers, but
# importing it loads its plotting stack: seconds, for five constants).
_PENALTY_AREA = (16.5, 40.32)  # depth from the goal line, width
_GOAL_AREA = (5.5, 18.32)
_PENALTY_SPOT_M = 11.0
_CIRCLE_R = 9.15  # centre circle and penalty arc
_CORNER_R = 1.0
_LINE_Z = 0.02  # just above the ground
_SERIES = ("speed", "distance")
_BACKGROUND_RGB = (38, 44, 40)  # the 3D view's background: a dark pitch green-grey


def _rgba32(rgb: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 -> (N,) uint32 0xRRGGBBAA, opaque: the form rerun takes without converting."""
    c = rgb.astype(np.uint32)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | np.uint32(0xFF)


def _arc(cx: float, cy: float, r: float, a0: float, a1: float, n: int = 48) -> np.ndarray:
    a = np.linspace(a0, a1, n)
    return np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)])


def pitch_lines(sport: str, length_m: float, width_m: float) -> list[np.ndarray]:
    """The field's lines as (N, 3) float32 polylines on the ground, venue frame (centre origin).

    Football: touch and goal lines, halfway line, centre circle and spot, penalty and goal areas,
    penalty spots and arcs, corner arcs. Any other sport: the field's rectangle.
    """
    hl, hw = length_m / 2, width_m / 2
    lines = [np.array([(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw), (-hl, -hw)])]
    if sport == "football":
        lines += [np.array([(0, -hw), (0, hw)]), _arc(0, 0, _CIRCLE_R, 0, 2 * np.pi, 96),
                  _arc(0, 0, 0.2, 0, 2 * np.pi, 12)]
        for s in (-1, 1):
            for depth, width in (_PENALTY_AREA, _GOAL_AREA):
                x = s * (hl - depth)
                lines.append(np.array([(s * hl, -width / 2), (x, -width / 2), (x, width / 2), (s * hl, width / 2)]))
            spot = s * (hl - _PENALTY_SPOT_M)
            lines.append(_arc(spot, 0, 0.2, 0, 2 * np.pi, 12))
            # The arc is the part of the spot's circle outside the penalty area.
            half = np.arccos((_PENALTY_AREA[0] - _PENALTY_SPOT_M) / _CIRCLE_R)
            mid = 0.0 if s < 0 else np.pi
            lines.append(_arc(spot, 0, _CIRCLE_R, mid - half, mid + half))
            for t in (-1, 1):
                # each corner's quarter circle, inside the field: from along the goal line to
                # along the touchline, the short way round
                a0, a1 = np.arctan2(0.0, -s), np.arctan2(-t, 0.0)
                a1 += 2 * np.pi * np.round((a0 - a1) / (2 * np.pi))
                lines.append(_arc(s * hl, t * hw, _CORNER_R, a0, a1, 12))
    return [np.column_stack([ln, np.full(len(ln), _LINE_Z)]).astype(np.float32) for ln in lines]


def background_cloud(points: np.ndarray, moving_xy: np.ndarray, voxel_m: float = 0.75,
                     clear_m: float = 1.0) -> np.ndarray:
    """The static scene for `venue/background`: (N, 3) points -> (S, 3) float32.

    1. Points within `clear_m` (on the ground plane) of a moving object's position, (D, 2)
       `moving_xy`, are dropped: what stands still at the start but moves later is no background.
    2. The rest is thinned to one point per `voxel_m` cube (small_gicp's voxel grid, the mean of
       each voxel's points; one thread, so the same input gives the same cloud).
    """
    import small_gicp
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    xy = np.asarray(moving_xy, dtype=np.float64).reshape(-1, 2)
    if len(xy) and len(pts):
        near = cKDTree(xy).query(pts[:, :2], distance_upper_bound=clear_m)[0] <= clear_m
        pts = pts[~near]
    if not len(pts):
        return np.zeros((0, 3), np.float32)
    thinned = small_gicp.voxelgrid_sampling(pts, voxel_m, num_threads=1)
    return np.asarray(thinned.points(), dtype=np.float32)[:, :3]


class StaticBackground:
    """Picks `venue/background` from the first frames of a run, in the order process sees them.

    The first frame's points that the detector did not call moving are kept (players standing
    still at the start among them); the first frame with detections within `frames` frames says
    where the players are, and `push` then returns the kept points less those near the
    detections (`background_cloud`). After `frames` frames without detections, or at
    `finish()`, the kept points as they are.
    """

    def __init__(self, frames: int = 10, voxel_m: float = 0.75, clear_m: float = 1.0):
        self._left, self._voxel, self._clear = frames, voxel_m, clear_m
        self._points: np.ndarray | None = None

    def push(self, points: np.ndarray, moving_index: np.ndarray, detections_xy: np.ndarray) -> np.ndarray | None:
        """points (N, 3): the frame's points; moving_index (M,): the moving ones' indices;
        detections_xy (D, 2). Returns the background once, else None."""
        if self._left <= 0:
            return None
        if self._points is None:
            still = np.ones(len(points), bool)
            still[np.asarray(moving_index, np.int64)] = False
            self._points = np.asarray(points)[still]
        self._left -= 1
        xy = np.asarray(detections_xy).reshape(-1, 2)
        if len(xy) or self._left == 0:
            return self._done(xy)
        return None

    def finish(self) -> np.ndarray | None:
        """What `push` would have returned had the run gone on (None if it already returned it)."""
        return self._done(np.zeros((0, 2))) if self._left > 0 and self._points is not None else None

    def _done(self, xy: np.ndarray) -> np.ndarray:
        cloud = background_cloud(self._points, xy, self._voxel, self._clear)
        self._left, self._points = 0, None
        return cloud


def broadcast_eye(bounds: Sequence[float]) -> rrb.EyeControls3D:
    """The view of a field with bounds (xmin, xmax, ymin, ymax) from a high broadcast camera's
    place: on the halfway line, behind the y = ymin touchline by half the length and raised 60 %
    of it, looking at the centre, z up: the whole field in view at the viewer's 55-degree field
    of view in a view at least 1.3 times as wide as high."""
    xmin, xmax, ymin, ymax = (float(b) for b in bounds)
    length, cx, cy = xmax - xmin, (xmin + xmax) / 2, (ymin + ymax) / 2
    return rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital, position=(cx, ymin - 0.5 * length, 0.6 * length),
        look_target=(cx, cy, 0.0), eye_up=(0.0, 0.0, 1.0),
    )


def default_blueprint(bounds: Sequence[float] | None = None) -> rrb.Blueprint:
    """The layout saved in the file (module docstring); bounds (xmin, xmax, ymin, ymax) of the
    field place the camera (None: rerun's own framing)."""
    no_legend = rrb.PlotLegend(visible=False)  # one line per player: the names show on hover
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                name="Pitch", origin="/", contents=["+ /**", "- /analytics/**", "- /stats/**"],
                eye_controls=None if bounds is None else broadcast_eye(bounds),
                line_grid=rrb.LineGrid3D(visible=False), background=_BACKGROUND_RGB,
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="Speed (m/s)", origin="/analytics/speed", plot_legend=no_legend),
                rrb.Tabs(
                    rrb.TimeSeriesView(name="Distance (m)", origin="/analytics/distance", plot_legend=no_legend),
                    rrb.TimeSeriesView(name="Team shape", origin="/analytics/team"),
                    rrb.TimeSeriesView(name="Confirmed tracks", origin="/stats"),
                ),
                rrb.DataframeView(name="Players", origin="/analytics/table",
                                  query=rrb.archetypes.DataframeQuery(timeline="frame", apply_latest_at=True,
                                                                      auto_scroll=True)),
                row_shares=[2, 2, 2],
            ),
            column_shares=[2, 1],
        ),
        rrb.TimePanel(state="collapsed", timeline="frame", play_state="paused"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


def _set_time(rec: rr.RecordingStream, frame: int, stamp_ns: int, epoch: bool) -> None:
    """Both timelines at a frame: `frame`, and `time` as a timestamp (epoch) or a duration."""
    rec.set_time("frame", sequence=frame)
    if epoch:
        rec.set_time("time", timestamp=np.datetime64(stamp_ns, "ns"))
    else:
        rec.set_time("time", duration=np.timedelta64(stamp_ns, "ns"))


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
            self._epoch = int(result.stamp_ns) >= _EPOCH_FROM_NS
        _set_time(self._rec, int(result.frame), int(result.stamp_ns), self._epoch)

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
        rec.log("tracks/boxes", rr.Boxes3D.from_fields(centers=centers, half_sizes=half, colors=colors))
        heads = np.column_stack([pos[:, :2], pos[:, 2] + _LABEL_LIFT_M])
        rec.log("tracks/labels", rr.Points3D.from_fields(positions=heads, colors=colors,
                                                         labels=[f"#{i}" for i in ids.tolist()]))
        rec.log("tracks/trails", rr.LineStrips3D.from_fields(
            strips=self._trail_strips(int(result.stamp_ns), ids, pos), colors=colors))
        rec.log("stats/num_tracks", rr.Scalars(len(ids)))
        self._log_players(ids, colors, result)
        self._log_motion(int(result.stamp_ns), int(result.frame), ids, result.velocity)
        self._frames += 1
        if self._frames % _FLUSH_EVERY_FRAMES == 0:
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
        for series in _SERIES:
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


TEAM_RGB = {"home": (31, 119, 180), "away": (214, 39, 40), "other": (150, 150, 150)}
TEAM_RECORDING = "analytics.rrd"
_SHAPE_Z = 0.05  # the team's outline just above the pitch lines
_TEAM_SERIES = (("width_m", "width"), ("length_m", "length"), ("defensive_line_m", "defensive line"))


def player_label(track_id: int, team: str, jersey: int | None, name: str) -> str:
    """The one label a player carries: "H7 Name #12" (home), "A10 #15" (away), "#3" (other)."""
    if team not in ("home", "away"):
        return f"#{track_id}"
    return " ".join(filter(None, [f"{team[0].upper()}{'' if jersey is None else jersey}", name, f"#{track_id}"]))


def _hull(xy: np.ndarray) -> np.ndarray | None:
    """(N, 2) -> the closed convex hull (H + 1, 3) on the pitch, None under 3 points or collinear."""
    from scipy.spatial import ConvexHull, QhullError

    if len(xy) < 3:
        return None
    try:
        ring = xy[ConvexHull(xy).vertices]
    except QhullError:
        return None
    ring = np.vstack([ring, ring[:1]])
    return np.column_stack([ring, np.full(len(ring), _SHAPE_Z)]).astype(np.float32)


def _team_rows(path: Path):
    """team.csv of sportcap.analytics -> {frame: {team: {column: value}}} of the plotted columns."""
    import pandas as pd

    cols = ["frame", "team", *(c for c, _ in _TEAM_SERIES)]
    try:
        table = pd.read_csv(path, usecols=lambda c: c in cols)
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: not a readable team.csv ({e})") from None
    missing = sorted(set(cols) - set(table.columns))
    if missing:
        raise InputError(f"{path}: not a team.csv of sportcap analytics (no column {', '.join(missing)})")
    out: dict[int, dict[str, dict[str, float]]] = {}
    for row in table.itertuples(index=False):
        out.setdefault(int(row.frame), {})[row.team] = {c: float(getattr(row, c)) for c, _ in _TEAM_SERIES}
    return out


def write_team_recording(result, out=None, progress: bool = False, venue: str | None = None) -> dict:
    """The team layer of a result folder after `sportcap analytics`: `analytics.rrd` in `out`
    (default the result folder), with session.rrd's application and recording id, so that
    `rerun session.rrd analytics.rrd` opens them as one recording, in session.rrd's layout (this
    file carries it too, for the pitch of `venue`, else the result's).

    From players.csv (required) and tracks.csv, per frame: each player's one label with team and
    jersey (`player_label`) in his team's colour on `tracks/labels` (the same frame's whole row
    again; of two rows at one time rerun shows the one logged later, which is this file's), and
    each
    team's outline (the convex hull of its players) as `teams/<team>/shape`; statically, the team
    colour of every player's skeleton and series, and `team`, `jersey`, `name` in the table. From
    team.csv when there: width, length and defensive line height per team under
    `analytics/team/<team>/`. Returns a summary: path, session, frames, players, teams.
    """
    from sportcap.formats.lineup import pitch_size, read_players_csv, read_session

    result = Path(result)
    session = result / "session.rrd"
    for need in (session, result / "players.csv", result / "tracks.csv"):
        if not need.is_file():
            hint = ("run `sportcap analytics` first" if need.name == "players.csv"
                    else "not a result folder of sportcap process")
            raise InputError(f"{need}: missing ({hint})")
    try:
        entry = rr.chunk.RrdReader(session).recordings()[0]
    except (OSError, ValueError, IndexError, RuntimeError) as e:
        raise InputError(f"{session}: not a readable rerun recording ({e})") from None
    players = read_players_csv(result / "players.csv")
    shapes = _team_rows(result / "team.csv") if (result / "team.csv").is_file() else {}
    path = Path(out or result) / TEAM_RECORDING
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(entry.application_id, recording_id=entry.recording_id, send_properties=False,
                             batcher_config=rr.ChunkBatcherConfig.NEVER())
    rec.set_log_time_enabled(False)
    styled: set[int] = set()
    n_frames = 0
    with atomic_path(path) as tmp:
        pipe = RrdPipe(tmp, path)  # as RerunWriter's: rerun's file sink hangs after a failed write
        try:
            # session.rrd's layout again: whichever file the viewer reads first sets the layout
            length, width = pitch_size(result, venue)
            rec.save(pipe.fifo, default_blueprint=default_blueprint((-length / 2, length / 2, -width / 2, width / 2)))
            total = len(read_session(result).frames) if progress else None  # for the bar's time left
            n_frames = _log_teams(rec, result, players, shapes, styled, progress, total)
            rec.flush()
            rec.disconnect()
            pipe.finish()
        except BaseException:
            rec.disconnect()
            pipe.abort()
            raise
    used = sorted({players.get(t, ("other",))[0] for t in styled})
    return {"path": str(path), "session": str(session), "frames": n_frames, "players": len(styled), "teams": used}


def _log_teams(rec, result: Path, players: dict, shapes: dict, styled: set[int], progress: bool,
               total: int | None) -> int:
    """The team layer's rows (`write_team_recording`); returns the frames logged."""
    from sportcap.formats.lineup import rows

    for team, rgb in TEAM_RGB.items():
        for column, what in _TEAM_SERIES:
            rec.log(f"analytics/team/{team}/{column}", rr.SeriesLines(names=f"{team} {what} (m)", colors=rgb),
                    static=True)
    n_frames, epoch = 0, False
    for frame, stamp, tids, xyz in _frames_of(rows(result / "tracks.csv"), progress, total):
        known = [players.get(t, ("other", None, "")) for t in tids]
        for tid, (team, jersey, name) in zip(tids, known):
            if tid not in styled:
                _style_team(rec, tid, team, jersey, name)
                styled.add(tid)
        if not n_frames:
            epoch = stamp >= _EPOCH_FROM_NS  # the rule RerunWriter decided session.rrd's time by
        _set_time(rec, frame, stamp, epoch)
        team_of = np.array([team for team, _, _ in known])
        colors = _rgba32(np.array([TEAM_RGB[team] for team in team_of], np.uint8).reshape(-1, 3))
        # the whole row, as session.rrd logs it: the viewer draws a time's newest row, not a
        # merge of the two files' components
        heads = np.column_stack([xyz[:, :2], xyz[:, 2] + _LABEL_LIFT_M])
        rec.log("tracks/labels", rr.Points3D.from_fields(
            positions=heads, labels=[player_label(t, *k) for t, k in zip(tids, known)], colors=colors))
        for team in ("home", "away"):
            ring = _hull(xyz[team_of == team, :2])
            rec.log(f"teams/{team}/shape", rr.Clear(recursive=False) if ring is None else
                    rr.LineStrips3D([ring], colors=TEAM_RGB[team], radii=rr.Radius.ui_points(2.0)))
        for team, values in shapes.get(frame, {}).items():
            for column, value in values.items():
                if np.isfinite(value):
                    rec.log(f"analytics/team/{team}/{column}", rr.Scalars(value))
        n_frames += 1
        if n_frames % _FLUSH_EVERY_FRAMES == 0:
            rec.flush(timeout_sec=0)
    return n_frames


def _style_team(rec: rr.RecordingStream, tid: int, team: str, jersey: int | None, name: str) -> None:
    """A player's static team look: skeleton and series colour, series name, the table's columns."""
    color = TEAM_RGB[team]
    label = player_label(tid, team, jersey, name)
    rec.log(f"players/{tid}/skeleton", rr.Points3D.from_fields(colors=color), static=True)
    for series in _SERIES:
        rec.log(f"analytics/{series}/{tid}", rr.SeriesLines(names=label, colors=color), static=True)
    rec.log(f"analytics/table/{tid}", rr.AnyValues(team=team, jersey=-1 if jersey is None else jersey, name=name),
            static=True)


def _frames_of(row_iter, progress: bool, total: int | None = None):
    """tracks.csv rows -> (frame, stamp_ns, track ids (list), (K, 3) x, y, top height) per frame."""
    from tqdm import tqdm

    bar = tqdm(total=total, unit="frame", desc="team layer", disable=not progress)
    current, stamp, tids, xyz = None, 0, [], []
    for frame, ts, tid, x, y, z, _, _ in row_iter:
        if frame != current:
            if current is not None:
                bar.update(1)
                yield current, stamp, tids, np.array(xyz, np.float64).reshape(-1, 3)
            current, stamp, tids, xyz = frame, ts, [], []
        tids.append(tid)
        xyz.append((x, y, z))
    if current is not None:
        bar.update(1)
        yield current, stamp, tids, np.array(xyz, np.float64).reshape(-1, 3)
    bar.close()
