"""`sportcap process`: a recorded multi-LiDAR log to tracks, bodies, tables, a rerun recording and a Foxglove MCAP.

ingest (frames) -> detect (player candidates) -> track (identities) -> pose (Sparkle per track,
sportcap.sparkle.capture, smoothed over time by sportcap.sparkle.smooth) -> export (writers), one
frame at a time, so memory stays flat however long the log. The pose stage holds frames back
until their window is complete and the seam after them smoothed (up to two windows), so the
writers see every frame a little later, in order.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from sportcap.atomic import atomic_path
from sportcap.config import Number, Optional, find_config, validate
from sportcap.detect import Detector, DetectorConfig
from sportcap.export.bodies import BodiesWriter
from sportcap.export.foxglove_mcap import FoxgloveWriter
from sportcap.export.rerun_log import RerunWriter
from sportcap.export.tables import MotWriter, TracksCsvWriter
from sportcap.formats import lidar_mcap
from sportcap.ingest import frames, read_calibration
from sportcap.ingest.read_ahead import ReadAhead
from sportcap.records import FrameResult
from sportcap.sparkle.capture import Capture, CaptureConfig, track_points
from sportcap.sparkle.estimate import cpu_has_bf16
from sportcap.sparkle.fit import FitConfig
from sportcap.sparkle.smooth import Smoother
from sportcap.track import Tracker, TrackerConfig
from sportcap.venue import load_venue

DEFAULT_CONFIG = "default"


@dataclass(frozen=True)
class PoseConfig:
    """The pose stage (configs/pipeline/default.yaml documents each key); checkpoint None: the default."""

    enabled: bool = True
    checkpoint: str | None = None
    stride: int = 8
    max_points: int = 256
    temporal: bool = True
    accel_weight: float = 0.1
    mirror: bool = True
    blend: bool = True
    bf16: bool = False
    seam_weight: float = 0.25
    fit: FitConfig = field(default_factory=FitConfig)

    @property
    def checkpoint_path(self) -> Path:
        from sportcap.sparkle.checkpoint import DEFAULT_CHECKPOINT

        return Path(self.checkpoint) if self.checkpoint else DEFAULT_CHECKPOINT


_POSE_SCHEMA = {
    "enabled": Optional(bool), "checkpoint": Optional(str), "stride": Optional(Number(0, 1000, integer=True)),
    "max_points": Optional(Number(1, 100_000, integer=True)), "temporal": Optional(bool),
    "accel_weight": Optional(Number(0.0, 1e6)), "mirror": Optional(bool),
    "blend": Optional(bool), "bf16": Optional(bool), "seam_weight": Optional(Number(0.0, 1e6)),
    "fit": Optional({
        "iterations": Optional(Number(0, 1000, integer=True)), "refresh": Optional(Number(1, 1000, integer=True)), "basis": Optional(Number(1, 1000, integer=True)),
        "sigma_m": Optional(Number(1e-4, 1.0)), "tangent_weight": Optional(Number(0.0, 1e3)),
        "prior_rad": Optional(Number(1e-4, 10.0)), "prior_m": Optional(Number(1e-4, 10.0)), "accel_weight": Optional(Number(0.0, 1e6)),
        "vertices": Optional(Number(1, 100_000, integer=True)), "points": Optional(Number(1, 100_000, integer=True)),
    }),
}


_OUTPUT_KEYS = ("rrd", "result_mcap", "meshes", "rrd_footer")


@dataclass(frozen=True)
class PipelineConfig:
    venue: str = "football"
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    pose: PoseConfig = field(default_factory=PoseConfig)
    rrd: bool = True
    result_mcap: bool = True
    meshes: bool = False  # body meshes in session.rrd (about 160 kB a body a frame)
    rrd_footer: bool = True  # session.rrd's chunk manifest, held in memory until the file closes
    read_ahead: int = 4  # frames read ahead in a thread (0: read in the main thread)

    @staticmethod
    def load(path: str | os.PathLike | None = None) -> "PipelineConfig":
        """configs/pipeline/<name>.yaml or a YAML path; unknown or mistyped keys name themselves."""
        file = find_config("pipeline", path or DEFAULT_CONFIG)
        with open(file) as f:
            try:
                doc = yaml.safe_load(f) or {}
            except yaml.YAMLError as e:
                raise ValueError(f"{file}: not valid YAML ({str(e).splitlines()[0]})") from None
        if not isinstance(doc, dict):
            raise ValueError(f"{file}: expected a mapping of sections, got {type(doc).__name__}")
        known = {"venue", "ingest", "detector", "tracker", "pose", "outputs"}
        for key in doc:
            if key not in known:
                raise ValueError(f"{file}: unknown key {key!r} (known: {', '.join(sorted(known))})")
        outputs = doc.get("outputs") or {}
        for key, value in outputs.items():
            if key not in _OUTPUT_KEYS or not isinstance(value, bool):
                raise ValueError(f"{file}: outputs.{key}: expected {' / '.join(_OUTPUT_KEYS)}: true or false")
        ingest = validate(doc.get("ingest") or {}, {"read_ahead": Optional(Number(0, 1000, integer=True))}, str(file), "ingest")
        return PipelineConfig(
            venue=str(doc.get("venue", "football")),
            read_ahead=ingest.get("read_ahead", PipelineConfig.read_ahead),
            detector=DetectorConfig.from_dict(doc.get("detector") or {}, str(file)),
            tracker=TrackerConfig.from_dict(doc.get("tracker") or {}, str(file)),
            pose=_pose_config(validate(doc.get("pose") or {}, _POSE_SCHEMA, str(file), "pose")),
            **outputs,  # checked above: each key is a field of the same name
        )


def _pose_config(d: dict) -> PoseConfig:
    return PoseConfig(**{**d, "fit": FitConfig(**(d.get("fit") or {}))})


@dataclass
class Timings:
    """Seconds spent per stage, summed over frames. ingest: waiting for the next frame; read_ahead:
    the reading thread's own time, overlapped with the other stages (0 when reading in the main
    thread)."""

    ingest: float = 0.0
    detect: float = 0.0
    track: float = 0.0
    pose: float = 0.0
    export: float = 0.0
    read_ahead: float = 0.0

    def per_frame_ms(self, n: int) -> dict[str, float]:
        return {k: round(v / max(n, 1) * 1000, 3) for k, v in vars(self).items()}


def load_pose_model(config: PoseConfig):
    """(model, meta) of the pose stage's checkpoint; a missing one is a one-line ValueError."""
    from sportcap.sparkle import checkpoint

    path = config.checkpoint_path
    if not path.is_file():
        raise ValueError(f"{path}: no Sparkle checkpoint (pass --checkpoint PATH, or --no-pose to track without body capture)")
    model, meta = checkpoint.load(path)
    if not isinstance(meta.get("window"), int) or meta["window"] < 1:
        raise ValueError(f"{path}: the checkpoint's meta has no window length (\"window\": frames)")
    return model, meta


# What process writes, by writer; a file of these left from an earlier run is warned about.
OUTPUTS = {"tracks": "tracks.csv", "mot": "tracks_mot.txt", "bodies": "bodies.npz", "rrd": "session.rrd", "mcap": "result.mcap"}


def process(log: str | os.PathLike, out: str | os.PathLike, config: PipelineConfig, calibration: str | None = None, progress: bool = True) -> dict:
    """Run the pipeline; returns the summary (also written to out/summary.json)."""
    from tqdm import tqdm

    log, out = Path(log), Path(out)
    capture = smoother = pose_info = body_model = None
    if config.pose.enabled:
        model, meta = load_pose_model(config.pose)
        pc = config.pose
        fit = pc.fit if pc.fit.iterations else None
        from sportcap.body.model import load_body_model

        body_model = load_body_model()  # the skeletons', the smoother's, the fit's and the meshes'
        capture = Capture(model, CaptureConfig(meta["window"], pc.stride, pc.max_points, pc.temporal, pc.accel_weight, pc.mirror, pc.blend, fit, pc.bf16), body_model)
        smoother = Smoother(meta["window"], pc.seam_weight, body_model)
        pose_info = {"checkpoint": str(pc.checkpoint_path), "meta": meta, "window": meta["window"],
                     "stride": capture.config.step, "temporal": pc.temporal, "mirror": pc.mirror, "blend": pc.blend,
                     "bf16": pc.bf16, "seam_weight": pc.seam_weight, "seam_frames": smoother.half,
                     "fit": dataclasses.asdict(pc.fit)}
    out.mkdir(parents=True, exist_ok=True)
    warnings: list[str] = []
    if capture is not None and config.pose.bf16 and not cpu_has_bf16():
        warnings.append("pose.bf16: this CPU has no bfloat16 instructions (AVX512-BF16 or AMX), so the network runs "
                        "several times slower in bfloat16 than in float32 here; set pose.bf16: false")
    poses = read_calibration(calibration) if calibration else lidar_mcap.read_poses(log)
    venue = load_venue(config.venue)
    detector = Detector(venue, config.detector)
    tracker = Tracker(config.tracker)
    writers = [TracksCsvWriter(out / OUTPUTS["tracks"]), MotWriter(out / OUTPUTS["mot"])]
    if capture is not None:
        writers.append(BodiesWriter(out / OUTPUTS["bodies"], pelvis_dirs=capture.pelvis_dirs))
    if config.rrd:
        outline = np.vstack([venue.activity_zone, venue.activity_zone[:1]])
        writers.append(RerunWriter(out / OUTPUTS["rrd"], static_points=None, venue_outline=outline, body_model=body_model if config.meshes else None, write_footer=config.rrd_footer))
    if config.result_mcap:
        writers.append(FoxgloveWriter(out / OUTPUTS["mcap"], {k: (p.translation, p.rotation) for k, p in poses.items()}))
    t = Timings()
    n = n_points = 0
    ids: set[int] = set()
    first_stamp = last_stamp = None
    t_start = time.perf_counter()
    bar = tqdm(total=lidar_mcap.sweep_count(log) if progress else None, unit="frame", desc="processing", disable=not progress)

    def write(results: list[FrameResult]) -> None:
        t0 = time.perf_counter()
        for result in results:
            for w in writers:
                w.write(result)
        t.export += time.perf_counter() - t0

    with ExitStack() as stack:  # on an error every writer drops its temporary file
        for w in writers:
            stack.enter_context(w)
        stream = frames(log, poses, on_error=warnings.append)
        reader = stack.enter_context(ReadAhead(stream, config.read_ahead)) if config.read_ahead else None
        t0 = time.perf_counter()
        for frame in stream if reader is None else reader:
            t1 = time.perf_counter()
            _, predicted, _ = tracker.predict(frame.observed_ns) if n else (None, None, None)
            det = detector.detect(frame, predicted)
            t2 = time.perf_counter()
            tracks = tracker.update(det.detections)
            t3 = time.perf_counter()
            result = _result(n, frame.observed_ns, det, tracks)
            if capture is not None:
                times = np.concatenate([s.time_ns for s in frame.scans])[det.moving_index] if frame.scans else np.zeros(0, np.int64)
                at = np.array([poses[s.sensor].translation[:2] for s in frame.scans]).reshape(-1, 2)
                points = track_points(frame.observed_ns, times, det.moving_points, result.point_track, tracks, at[det.moving_scan])
                done = [f for d in capture.push(result, points) for f in smoother.push(d)]
            else:
                done = [result]
            t4 = time.perf_counter()
            write(done)
            t.ingest += t1 - t0
            t.detect += t2 - t1
            t.track += t3 - t2
            t.pose += t4 - t3
            n += 1
            n_points += frame.num_points
            ids.update(int(i) for i in result.track_ids)
            first_stamp = frame.observed_ns if first_stamp is None else first_stamp
            last_stamp = frame.observed_ns
            bar.update(1)
            t0 = time.perf_counter()
        if capture is not None:
            t3 = time.perf_counter()
            done = [f for d in capture.flush() for f in smoother.push(d)] + smoother.flush()
            t.pose += time.perf_counter() - t3
            write(done)
        t.read_ahead = reader.busy_s if reader else 0.0
    bar.close()
    wall = time.perf_counter() - t_start
    written = [Path(w.path).name for w in writers]
    for name in sorted(set(OUTPUTS.values()) - set(written)):  # e.g. a pose run's bodies.npz under a --no-pose run
        if (out / name).exists():
            warnings.append(f"{out / name}: left from an earlier run; this run did not write it")
    summary = {
        "log": str(log), "venue": config.venue, "frames": n, "tracks": len(ids), "points_per_frame": round(n_points / max(n, 1)),
        "seconds": round(wall, 3), "frames_per_s": round(n / wall, 2) if wall > 0 else None,
        "per_stage_ms": t.per_frame_ms(n), "first_stamp_ns": first_stamp,
        "last_stamp_ns": last_stamp, "warnings": warnings, "damaged": any(_is_damage(w) for w in warnings),
        "pose": pose_info,
        "outputs": sorted([*written, "summary.json"]),
    }
    with atomic_path(out / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=1))
    return summary


# what lidar_mcap.read says when part of the log is lost; stamps going back, non-finite points and
# duplicated sweeps are handled and only reported
_DAMAGE = ("truncated", "crc", "corrupt", "malformed", "skipped its messages", "overrun", "undecodable", "unknown", "undeclared", "not an mcap")


def _is_damage(message: str) -> bool:
    """Reader reports that mean part of the log was lost (the run then exits non-zero)."""
    m = message.lower()
    return any(k in m for k in _DAMAGE)


def _result(frame: int, stamp_ns: int, det, tracks) -> FrameResult:
    """The frame's exported view: moving points tagged with the track their cluster fed (or was
    cut off)."""
    point_track = np.full(len(det.point_cluster), -1, dtype=np.int32)
    for t in tracks:
        point_track[np.isin(det.point_cluster, t.clusters)] = t.track_id
    k = len(tracks)
    arr = lambda f, shape: np.array([f(t) for t in tracks], dtype=np.float64).reshape(shape)  # noqa: E731
    return FrameResult(
        frame=frame, stamp_ns=int(stamp_ns), moving_points=det.moving_points, point_track=point_track,
        track_ids=np.array([t.track_id for t in tracks], dtype=np.int64),
        position=arr(lambda t: t.position, (k, 3)), velocity=arr(lambda t: t.velocity, (k, 2)),
        size=arr(lambda t: t.size, (k, 3)), n_points=np.array([t.n_points for t in tracks], dtype=np.int64),
        confidence=arr(lambda t: t.confidence, (k,)),
    )
