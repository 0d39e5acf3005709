"""`sportcap process`: a recorded multi-LiDAR log to tracks, bodies, tables, a rerun recording and a Foxglove MCAP.

ingest (frames) -> detect (player candidates) -> track (identities) -> pose (Sparkle per track,
sportcap.sparkle.capture, smoothed over time by sportcap.sparkle.smooth) -> export (writers) ->
analytics, one frame at a time through the stages of sportcap.stages (`_stages` lists them), so
memory stays flat however long the log. The pose stages hold frames back until their window is
complete and the seam after them smoothed (up to two windows), so the writers see every frame a
little later, in order.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

from sportcap import stages
from sportcap.atomic import ResultSet
from sportcap.config import (
    check_bounds,
    display_path,
    find_config,
    from_mapping,
    read_mapping,
    setting,
)
from sportcap.detect import Detector, DetectorConfig
from sportcap.errors import ConfigError, InputError
from sportcap.export.bodies import BodiesWriter
from sportcap.export.foxglove_mcap import FoxgloveWriter
from sportcap.export.rerun_log import RerunWriter
from sportcap.export.scene import StaticBackground, pitch_lines
from sportcap.export.tables import MotWriter, TracksCsvWriter
from sportcap.formats import open_log
from sportcap.ingest import IngestCounts, frames, place
from sportcap.ingest.read_ahead import ReadAhead
from sportcap.run_control import CountWarnings, Interrupted, Problems, StopOnSignal
from sportcap.sparkle.capture import Capture, CaptureConfig
from sportcap.sparkle.estimate import cpu_has_bf16
from sportcap.sparkle.fit import FitConfig
from sportcap.sparkle.smooth import Smoother
from sportcap.track import Tracker, TrackerConfig
from sportcap.track.offline import Stitcher
from sportcap.venue import load_venue

DEFAULT_CONFIG = "default"


@dataclass(frozen=True)
class IngestConfig:
    """Reading the log (the `ingest` section)."""

    # Frames decoded ahead in a thread while the other stages work on the current one (the same
    # outputs; memory holds this many frames more). 0: read in the main thread.
    read_ahead: int = setting(4, 0, 1000)
    # The sensors' sweep period in ms, the length of a frame's time slot. None: the recording's
    # metadata (an Ouster lidar mode), else the median interval of its first sweeps.
    period_ms: float | None = setting(None, 1.0, 10_000.0)


@dataclass(frozen=True)
class OutputsConfig:
    """Which outputs besides the tables (the `outputs` section)."""

    rrd: bool = True  # session.rrd for rerun
    result_mcap: bool = True  # result.mcap for Foxglove, with foxglove_layout.json
    # Body meshes in session.rrd: about 160 kB a body a frame (10 s of 22 players: 350 MB).
    meshes: bool = False
    # session.rrd ends with rerun's footer (a manifest of every chunk, for random access; rerun's
    # RrdReader.store() needs it). The writer holds the manifest in memory until the file closes:
    # up to about 2 kB a frame with 22 players, about 125 MB over a 90-minute match
    # (tools/bench_rrd_memory.py). false leaves it out (rerun then reads the file front to back);
    # `rerun rrd optimize session.rrd -o OUT.rrd` adds it afterwards.
    rrd_footer: bool = True


@dataclass(frozen=True)
class AnalyticsStageConfig:
    """The analytics after the run (the `analytics` section): players.csv, team.csv, report.html
    and, with session.rrd, its team layer analytics.rrd."""

    enabled: bool = True
    config: str = "default"  # a name in configs/analytics or an analytics YAML
    roster: str | None = None  # a roster YAML naming tracks (sportcap.analytics.teams.read_roster)


@dataclass(frozen=True)
class PoseConfig:
    """Sparkle body capture on every confirmed track's points (the `pose` section): writes
    bodies.npz and the skeletons in both viewers."""

    enabled: bool = True
    checkpoint: str | None = None  # a Sparkle checkpoint; None: sportcap/sparkle/assets/sparkle_cpu.pt
    # Frames between network windows (0: half the checkpoint's window), so each frame is in
    # window / stride windows; frames leave the stage up to a window later. 8, the shipped
    # checkpoint's window: each frame in one window, so the network and the fit run once a frame,
    # and seam_weight smooths the seams between windows. 0: each frame in two windows, blended,
    # 2-3 mm lower errors at about half the frame rate (`--config fit`). A checkpoint with another
    # window needs its own.
    stride: int = setting(8, 0, 1000)
    # Points per track and frame given to the network (farthest point sampled beyond).
    max_points: int = setting(256, 1, 100_000)
    # The temporal step after the network: each window's joints smoothed (acceleration weight, in
    # units of a fully confident joint's position term) and its bone lengths made constant.
    temporal: bool = True
    accel_weight: float = setting(0.1, 0.0, 1e6)
    # Also run each window's mirror image (left and right swapped) and average the two bodies:
    # twice the network's work for a test-time average; at stride 8 it costs what stride 4
    # without it does.
    mirror: bool = True
    # A frame's body: the mean of the windows it is in, weighted by its place in each (the middle
    # counts most; rotations by their chordal mean). false: the window it is most central in.
    blend: bool = True
    # The network's perception in bfloat16 (the solver and the fit stay float32): faster on a CPU
    # with bfloat16 instructions (AVX512-BF16, AMX) for the same bodies to 0.1 mm; several times
    # slower on one without them, so it is off.
    bf16: bool = False
    # The bodies smoothed over time about every window-th frame (sparkle.smooth): 3 frames each
    # side move, minimising this weight x their squared accelerations + their squared moves. 0.25
    # was chosen on the seed-201 session (docs/body_fit.md). 0: not smoothed.
    seam_weight: float = setting(0.25, 0.0, 1e6)
    # The fit of each window's solved bodies to the track's points (sportcap.sparkle.fit;
    # iterations 0 turns it off).
    fit: FitConfig = field(default_factory=FitConfig)

    def __post_init__(self):
        check_bounds(self, "pose")

    @property
    def checkpoint_path(self) -> Path:
        from sportcap.sparkle.checkpoint import DEFAULT_CHECKPOINT

        return Path(self.checkpoint) if self.checkpoint else DEFAULT_CHECKPOINT


@dataclass(frozen=True)
class PipelineConfig:
    """Every setting of `sportcap process`. A pipeline YAML (configs/pipeline/*.yaml) holds only
    the keys it changes, in these sections; `sportcap config show NAME` prints them all."""

    venue: str = "football"  # a name in configs/venues or a venue YAML
    ingest: IngestConfig = field(default_factory=IngestConfig)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    pose: PoseConfig = field(default_factory=PoseConfig)
    outputs: OutputsConfig = field(default_factory=OutputsConfig)
    analytics: AnalyticsStageConfig = field(default_factory=AnalyticsStageConfig)

    @staticmethod
    def load(path: str | os.PathLike | None = None) -> PipelineConfig:
        """configs/pipeline/<name>.yaml or a YAML path (None: the default); its keys override the
        defaults, and unknown or mistyped keys are ConfigErrors naming file and key."""
        file = find_config("pipeline", path or DEFAULT_CONFIG)
        return PipelineConfig.from_overrides(read_mapping(file), display_path(file))

    @staticmethod
    def from_overrides(doc: dict | None, source: str = "config") -> PipelineConfig:
        """The defaults with the sections of `doc` (a pipeline YAML's mapping, e.g. {"pose":
        {"enabled": False}}) applied; errors name `source` and the key."""
        doc = {} if doc is None else doc
        if not isinstance(doc, dict):
            raise ConfigError(f"{source}: expected a mapping of sections, got {type(doc).__name__}")
        return from_mapping(PipelineConfig, doc, source)

    def with_overrides(self, venue: str | None = None, pose: bool | None = None,
                       checkpoint: str | os.PathLike | None = None) -> PipelineConfig:
        """This config with the command line's --venue, --no-pose and --checkpoint applied."""
        cfg = self if venue is None else dataclasses.replace(self, venue=venue)
        if pose is not None or checkpoint is not None:
            cfg = dataclasses.replace(cfg, pose=dataclasses.replace(
                cfg.pose, enabled=cfg.pose.enabled if pose is None else pose,
                checkpoint=str(checkpoint) if checkpoint is not None else cfg.pose.checkpoint))
        return cfg


def load_pose_model(config: PoseConfig, device: str = "cpu"):
    """(model, meta) of the pose stage's checkpoint, on `device`; a missing one, or one without a
    window length, is a one-line InputError (checkpoint.read bounds the window)."""
    from sportcap.sparkle import checkpoint

    path = config.checkpoint_path
    if not path.is_file():
        raise InputError(f"{path}: no Sparkle checkpoint (pass --checkpoint PATH, or --no-pose to track without body capture)")
    model, meta = checkpoint.load(path, device)
    if not isinstance(meta.get("window"), int):
        raise checkpoint.CheckpointError(f"{path}: the checkpoint's meta has no window length (\"window\": frames)")
    return model, meta


# What process writes, by writer. A file of these in --out that this run does not write and the
# previous result did not list (so the commit leaves it) is warned about.
OUTPUTS = {"tracks": "tracks.csv", "mot": "tracks_mot.txt", "bodies": "bodies.npz", "rrd": "session.rrd", "mcap": "result.mcap",
           "layout": "foxglove_layout.json", "players": "players.csv", "team": "team.csv", "report": "report.html",
           "teams_rrd": "analytics.rrd"}


def process(log: str | os.PathLike, out: str | os.PathLike, config: PipelineConfig, calibration: str | None = None, progress: bool = True,
            metadata: list[str] | None = None, device: str = "cpu") -> dict:
    """Run the pipeline on any recording sportcap reads (sportcap.formats.open_log; metadata: an
    Ouster pcap's JSON or a PCD sequence's poses file); returns the summary (also written to
    out/summary.json). device: where the pose network runs (sportcap.device.resolve_device checks
    it); everything else runs on the CPU.

    The outputs are a `ResultSet`: written into a staging folder in `out` and moved into place
    together, summary.json last, so `out` holds the previous complete result until the new one is
    complete. `out` is created only once the log has given a frame: an input that gives none is an
    InputError with the reason and writes nothing. SIGINT / SIGTERM stop the run at the next frame:
    the frames done so far are written as a complete result with `interrupted` set in the summary
    (a second signal, or one before any frame, raises run_control.Interrupted and writes nothing).
    """
    from tqdm import tqdm

    log, out = Path(log), Path(out)
    venue_file = Path(config.venue) if Path(config.venue).is_file() else None
    checkpoint = config.pose.checkpoint_path if config.pose.enabled else None
    analytics = _analytics_inputs(config.analytics)  # before the log is read: a bad roster fails at once
    result = ResultSet(out, [log, calibration, *(metadata or ()), venue_file, checkpoint, config.analytics.roster], OUTPUTS.values())
    source = open_log(log, metadata)
    poses = place(source, calibration)  # every sensor placed, or an error naming the one that is not
    counts = IngestCounts()
    capture = smoother = pose_info = body_model = None
    if config.pose.enabled:
        model, meta = load_pose_model(config.pose, device)
        pc = config.pose
        fit = pc.fit if pc.fit.iterations else None
        from sportcap.body.model import load_body_model

        body_model = load_body_model()  # the skeletons', the smoother's, the fit's and the meshes'
        capture = Capture(model, CaptureConfig(meta["window"], pc.stride, pc.max_points, pc.temporal, pc.accel_weight, pc.mirror, pc.blend, fit, pc.bf16), body_model)
        smoother = Smoother(meta["window"], pc.seam_weight, body_model)
        pose_info = {"checkpoint": str(pc.checkpoint_path), "meta": meta, "window": meta["window"],
                     "stride": capture.config.step, "temporal": pc.temporal, "mirror": pc.mirror, "blend": pc.blend,
                     "bf16": pc.bf16, "seam_weight": pc.seam_weight, "seam_frames": smoother.half,
                     "fit": dataclasses.asdict(pc.fit), "device": device}
    problems = Problems()
    if capture is not None and config.pose.bf16 and device == "cpu" and not cpu_has_bf16():
        problems.add("pose.bf16: this CPU has no bfloat16 instructions (AVX512-BF16 or AMX), so the network runs "
                     "several times slower in bfloat16 than in float32 here; set pose.bf16: false")
    venue = load_venue(config.venue)
    period_ns = int(config.ingest.period_ms * 1e6) if config.ingest.period_ms else None
    detector = Detector(venue, config.detector)
    if config.detector.background_warmup_s > 0:  # the first seconds read once more, to learn the background
        detector.warm_up(frames(source, poses, on_error=lambda p: None, period_ns=period_ns))
    tracker = Tracker(config.tracker)
    stitcher = Stitcher(config.tracker) if config.tracker.offline else None  # --offline: ids with hindsight
    t = stages.Timings()
    n = n_points = 0
    first_stamp = last_stamp = None

    with ExitStack() as stack:  # on an error every writer drops its file and the staging folder goes
        stop = stack.enter_context(StopOnSignal())
        py_warnings = stack.enter_context(CountWarnings())
        stream = frames(source, poses, on_error=problems.add, period_ns=period_ns, counts=counts)
        reader = stack.enter_context(ReadAhead(stream, config.ingest.read_ahead)) if config.ingest.read_ahead else None
        t_start = time.perf_counter()
        incoming = iter(stream if reader is None else reader)
        first = next(incoming, None)
        if first is None:
            raise InputError(f"{log}: no frame to process: {problems.reason(log) or 'the recording holds no LiDAR sweeps'}")
        if stop.signum is not None:
            raise Interrupted(stop.signum)
        stack.enter_context(result.open())
        writers = [stack.enter_context(w) for w in _writers(result, config, venue, poses, capture, body_model)]
        write = stages.Write(writers)
        analyse = stages.Analyse(lambda first_ns: _analyse(result, config, analytics, first_ns)) if analytics else None
        rrd = next((w for w in writers if isinstance(w, RerunWriter)), None)
        runner = stages.Runner(_stages(detector, tracker, stitcher, capture, smoother, poses, rrd, write, analyse), t)
        bar = stack.enter_context(tqdm(total=source.sweep_count if progress else None, unit="frame", desc="processing",
                                       disable=not progress))
        for frame in runner.timed(itertools.chain([first], incoming)):
            if stop.signum is not None:
                break
            runner.push(frame)
            n += 1
            n_points += frame.num_points
            first_stamp = frame.observed_ns if first_stamp is None else first_stamp
            last_stamp = frame.observed_ns
            bar.update(1)
        runner.flush()  # the frames held back, written; the writers closed; the analytics run
        t.add("read_ahead", reader.busy_s if reader else 0.0)
        ids = write.ids
        analysed = analyse.info if analyse else None
        wall = time.perf_counter() - t_start
        written = [Path(w.path).name for w in writers] + ([OUTPUTS["layout"]] if config.outputs.result_mcap else [])
        written += analysed["outputs"] if analysed else []
        warnings = [*result.notes, *problems.lines(), *py_warnings.lines(), *(analysed["warnings"] if analysed else [])]
        if analytics and not ids:
            warnings.append("no confirmed track: no analytics (players.csv, team.csv, report.html)")
        warnings += [f"{out / name}: left from an earlier run; this run did not write it" for name in result.leftovers(OUTPUTS.values())]
        judged = detector.judgements()
        warnings += [f"{s}: the sensor moved (its sweep {j['offset_m']:.2f} m and {j['offset_deg']:.2f} deg off its first "
                     "when judged); its returns gave no detections from then on"
                     for s, j in judged.items() if j["static"] is False]
        summary = {
            "log": str(log), "venue": config.venue, "frames": n, "tracks": len(ids), "points_per_frame": round(n_points / max(n, 1)),
            "seconds": round(wall, 3), "frames_per_s": round(n / wall, 2) if wall > 0 else None,
            "per_stage_ms": t.per_frame_ms(n), "first_stamp_ns": first_stamp,
            "last_stamp_ns": last_stamp, "warnings": warnings,
            "damaged": problems.damaged or any("no pose" in c.dropped for c in counts.values()),
            "interrupted": stop.name, "problems": problems.counts, "python_warnings": py_warnings.to_json(),
            "input": source.kind, "sensors": {s: {**c, **judged.get(s, {})} for s, c in counts.to_json().items()},
            "pose": pose_info,
            "offline": None if stitcher is None else {k: getattr(stitcher, k) for k in
                                                      ("swaps", "takeovers", "handovers", "links", "withheld")},
            "analytics": {k: analysed[k] for k in ("players", "teams", "speed_spikes", "accel_spikes")} if analysed else None,
            "outputs": sorted([*written, "summary.json"]),
        }
        result.commit(json.dumps(summary, indent=1))
    return summary


def _analytics_inputs(stage: AnalyticsStageConfig) -> tuple | None:
    """(AnalyticsConfig, roster entries) of the analytics stage, None when it is off."""
    if not stage.enabled:
        return None
    from sportcap.analytics.config import AnalyticsConfig
    from sportcap.analytics.teams import read_roster

    return AnalyticsConfig.load(stage.config), read_roster(stage.roster) if stage.roster else None


def _analyse(result: ResultSet, config: PipelineConfig, analytics: tuple, first_stamp_ns: int) -> dict:
    """players.csv, team.csv and report.html from the staged tables (sportcap.analytics), and with
    session.rrd its team layer, analytics.rrd (the same recording id: rerun opens the two as one)."""
    from sportcap.analytics import run

    info = run(result.staging, *analytics, summary={"venue": config.venue, "first_stamp_ns": first_stamp_ns}, into=result.path)
    if config.outputs.rrd:
        from sportcap.export.rerun_teams import write_team_recording

        result.path(OUTPUTS["teams_rrd"])
        write_team_recording(result.staging, result.staging, venue=config.venue)
        info["outputs"] = [*info["outputs"], OUTPUTS["teams_rrd"]]
    return info


def _writers(result: ResultSet, config: PipelineConfig, venue, poses: dict, capture, body_model) -> list:
    """The writers of the outputs the config asks for, each into the result's staging folder."""
    writers = [TracksCsvWriter(result.path(OUTPUTS["tracks"])), MotWriter(result.path(OUTPUTS["mot"]))]
    if capture is not None:
        writers.append(BodiesWriter(result.path(OUTPUTS["bodies"]), pelvis_dirs=capture.pelvis_dirs))
    lines = pitch_lines(venue.sport, venue.field_length_m, venue.field_width_m)
    if config.outputs.rrd:
        writers.append(RerunWriter(result.path(OUTPUTS["rrd"]), static_points=None, venue_outline=lines,
                                   body_model=body_model if config.outputs.meshes else None, write_footer=config.outputs.rrd_footer))
    if config.outputs.result_mcap:
        writers.append(FoxgloveWriter(result.path(OUTPUTS["mcap"]), {k: (p.translation, p.rotation) for k, p in poses.items()},
                                      venue_outline=lines, layout_path=result.path(OUTPUTS["layout"])))
    return writers


def _stages(detector, tracker, stitcher, capture, smoother, poses: dict, rrd, write, analyse) -> list:
    """The stages a frame goes through, in order (sportcap.stages): the stitcher (--offline), body
    capture with its smoother, session.rrd's writer (for its static background) and the analytics
    stage are None where they are off; `write` writes every output."""
    chain = [stages.Detect(detector, tracker)]
    if rrd is not None:  # session.rrd's static scene, once
        chain.append(stages.Background(rrd, StaticBackground()))
    chain += [stages.Track(tracker), stages.Results(poses if capture is not None else None)]
    if stitcher is not None:
        chain.append(stages.Stitch(stitcher))
    if capture is not None:
        chain += [stages.Capture(capture), stages.Smooth(smoother)]
    else:  # no body capture: the result as the tracker left it
        chain.append(stages.Each("pose", lambda item: item.result))
    chain.append(write)
    if analyse is not None:
        chain.append(analyse)
    return chain
