"""The `sportcap` command line."""

from __future__ import annotations

import argparse
import dataclasses
import json
import signal
import sys
import time
from pathlib import Path


def _motions_import(args) -> int:
    from tqdm import tqdm

    from sportcap.motion import library
    from sportcap.motion.importer import ImportFailure, find_files, import_paths

    files = find_files(args.paths)
    _refuse_overwriting([args.out], *files, args.body)
    if not files:
        print(f"sportcap motions import: no mocap files found in {' '.join(map(str, args.paths))}", file=sys.stderr)
        return 1
    clips, failures = [], []
    t0 = time.time()
    for r in tqdm(import_paths(args.paths, fps=args.fps, jobs=args.jobs, body_path=args.body), total=len(files), unit="file", desc="importing"):
        if isinstance(r, ImportFailure):
            failures.append(r)
            tqdm.write(f"error: {r.reason}", file=sys.stderr)
        else:
            clips.append(r)
    if args.mirror:
        clips += [library.mirror(c) for c in clips]
    if clips:
        library.write(args.out, clips)
    minutes = sum(c.duration_s for c in clips) / 60
    errs = sorted(c.retarget_error_mm for c in clips)
    med = errs[len(errs) // 2] if errs else float("nan")
    print(
        f"imported {len(clips)} clips ({minutes:.1f} min, median retarget error {med:.1f} mm) from {len(files)} files "
        f"in {time.time() - t0:.0f} s; {len(failures)} failed" + (f"; wrote {args.out}" if clips else "; nothing written")
    )
    return 1 if failures or not clips else 0


def _motions_list(args) -> int:
    from sportcap.motion import library

    clips = library.read(args.library or library.DEFAULT_LIBRARY)
    rows = [c.summary() for c in clips]
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print(f"{'name':14s} {'trial':8s} {'frames':>6s} {'fps':>5s} {'dur s':>6s} {'err mm':>6s}  tags")
    for r in rows:
        print(f"{r['name']:14s} {r['trial']:8s} {r['frames']:6d} {r['fps']:5.0f} {r['duration_s']:6.1f} {r['retarget_error_mm']:6.1f}  {','.join(r['tags'])}")
    print(f"{len(rows)} clips, {sum(r['duration_s'] for r in rows) / 60:.1f} min")
    return 0


def _find_clip(clips, name: str):
    for c in clips:
        if c.name == name or c.trial == name:
            return c
    raise SystemExit(f"sportcap: no clip named {name!r} (see `sportcap motions list`)")


def _motions_render(args) -> int:
    from sportcap.body.model import load_body_model
    from sportcap.motion import library
    from sportcap.motion.render import render

    _refuse_overwriting([args.out], args.library or library.DEFAULT_LIBRARY, args.body)
    clip = _find_clip(library.read(args.library or library.DEFAULT_LIBRARY), args.clip)
    out = render(load_body_model(args.body), clip, args.out, n_frames=args.frames)
    print(f"wrote {out}")
    return 0


def _bench_body(args) -> int:
    from sportcap.bench import bench_body

    bench_body(threads=args.threads, repeats=args.repeats, sizes=args.sizes)
    return 0


def _config_show(args) -> int:
    import yaml

    from sportcap.config import to_mapping
    from sportcap.pipeline import PipelineConfig

    print(yaml.safe_dump(to_mapping(PipelineConfig.load(args.name)), sort_keys=False), end="")
    return 0


def _process(args) -> int:
    if not args.log.exists():  # before the heavy imports: a mistyped path answers at once
        from sportcap.errors import InputError

        raise InputError(f"{args.log}: no such file or folder")
    from sportcap.device import describe, resolve_device
    from sportcap.pipeline import OUTPUTS, PipelineConfig, process

    device = resolve_device(args.device)
    cfg = PipelineConfig.load(args.config).with_overrides(args.venue, False if args.no_pose else None, args.checkpoint)
    if args.offline:
        cfg = dataclasses.replace(cfg, tracker=dataclasses.replace(cfg.tracker, offline=True))
    if args.roster or args.no_analytics:
        cfg = dataclasses.replace(cfg, analytics=dataclasses.replace(cfg.analytics, enabled=not args.no_analytics,
                                                                     roster=args.roster or cfg.analytics.roster))
    # the config file here; the log, calibration and the rest: process() checks them
    _refuse_overwriting([args.out / n for n in (*OUTPUTS.values(), "summary.json")], args.config)
    if cfg.pose.enabled and device != "cpu":
        print(f"pose network on {describe(device)}", file=sys.stderr)
    s = process(args.log, args.out, cfg, calibration=args.calibration, progress=not args.quiet, metadata=args.metadata,
                device=device)
    for w in s["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    ms = dict(s["per_stage_ms"])
    ahead = ms.pop("read_ahead", 0.0)
    stages = ", ".join(f"{k} {v:.1f}" + (f" (reading {ahead:.1f} in its thread, overlapped)" if k == "ingest" and ahead else "")
                       for k, v in ms.items())
    print(
        f"processed {s['frames']} frames ({s['points_per_frame']} points each) into {s['tracks']} tracks in {s['seconds']:.1f} s "
        f"({s['frames_per_s']} frames/s; ms per frame: {stages}); wrote {', '.join(s['outputs'])} in {args.out}"
    )
    if s["interrupted"]:
        print(f"sportcap: {args.log}: interrupted ({s['interrupted']}) after {s['frames']} frames; those are written, "
              "marked interrupted in summary.json", file=sys.stderr)
        return 128 + int(getattr(signal, s["interrupted"]))
    if s["damaged"]:
        print(f"sportcap: {args.log}: the log is damaged; processed what could be read (see the warnings)", file=sys.stderr)
        return 1
    return 0


def _convert(args) -> int:
    from sportcap.convert import convert

    s = convert(args.input, args.out, metadata=args.metadata, calibration=args.calibration, progress=not args.quiet,
                compression=args.compression)
    for w in s["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    dropped = sum(c["sweeps_dropped"] for c in s["sensors"].values())
    print(f"converted {s['sweeps']} sweeps ({s['points']} points) of {len(s['sensors'])} sensors ({', '.join(s['sensors'])}) "
          f"from {s['input']} in {s['seconds']:.1f} s ({s['sweeps_per_s']} sweeps/s)"
          + (f"; {dropped} sweeps skipped" if dropped else "") + f"; wrote {s['out']}")
    return 1 if dropped else 0


def _calibrate(args) -> int:
    from sportcap.calibrate import calibrate, check, read_marks, report_table, write_calibration
    from sportcap.errors import InputError
    from sportcap.formats import open_log
    from sportcap.ingest import read_calibration
    from sportcap.venue import load_venue

    if not args.log.exists():
        raise InputError(f"{args.log}: no such file or folder")
    if args.check is None and args.out is None:
        raise InputError("sportcap calibrate: give --out calibration.yaml (or --check CALIBRATION.yaml)")
    _refuse_overwriting([args.out] if args.out else [], args.log, args.calibration, args.points, args.check)
    warnings: list = []
    source = open_log(args.log)
    start = read_calibration(args.check or args.calibration) if (args.check or args.calibration) else source.poses
    venue = load_venue(args.venue) if args.venue else None
    marks, sigma = read_marks(args.points) if args.points else ([], 0.05)
    sweeps = source.read(on_error=warnings.append)
    kw = {"venue": venue, "marks": marks, "mark_sigma_m": sigma, "n_sweeps": args.sweeps, "progress": not args.quiet}
    if args.check:
        rows, cal = check(sweeps, start, tolerance_cm=args.tolerance_cm, tolerance_deg=args.tolerance_deg, **kw)
    else:
        rows, cal = None, calibrate(sweeps, start, **kw)
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(report_table(cal))
    if args.out:
        header = f"sportcap calibrate {args.log}" + (f" --venue {args.venue}" if args.venue else "")
        write_calibration(args.out, cal, header)
        print(f"wrote {args.out}")
    if rows is None:
        return 0
    bad = [r for r in rows if not r.ok]
    for r in rows:
        state = "DISAGREES" if not r.ok else "ok"
        print(f"{r.sensor}: {state}: given pose {r.translation_cm:.1f} cm and {r.rotation_deg:.2f} deg from its estimate")
    if bad:
        off = ", ".join(f"{r.sensor} is off by {r.translation_cm:.1f} cm and {r.rotation_deg:.2f} deg" for r in bad)
        print(f"sportcap calibrate: {args.check}: {off}", file=sys.stderr)
        return 1
    return 0


def _batch(args) -> int:
    from sportcap.batch.run import main_batch

    return main_batch(args)


def _analytics(args) -> int:
    from sportcap.analytics import run
    from sportcap.analytics.pipeline import OUTPUTS

    _refuse_overwriting([Path(args.result) / n for n in OUTPUTS], args.roster, args.config)
    s = run(args.result, args.config, roster=args.roster)
    for w in s["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    teams = ", ".join(f"{n} {t}" for t, n in s["teams"].items())
    print(f"analysed {s['players']} tracks ({teams}) over {s['frames']} frames ({s['duration_s']:.1f} s) in {s['seconds']:.1f} s; "
          f"{s['speed_spikes']} speed and {s['accel_spikes']} acceleration spikes capped; {len(s['warnings'])} warnings; "
          f"wrote {', '.join(s['outputs'])} in {args.result}")
    return 0


def _export(args) -> int:
    from sportcap.formats import lineup, metrica_epts, tracab

    if args.format == "rerun":
        from sportcap.export.rerun_log import write_team_recording

        s = write_team_recording(args.result, args.out, progress=not args.quiet, venue=args.venue)
        print(f"wrote {s['path']} ({s['frames']} frames, {s['players']} players, teams {', '.join(s['teams']) or 'none'}) "
              f"with the recording id of {s['session']}: open both, `rerun {s['session']} {s['path']}`")
        return 0
    session = lineup.read_session(args.result, venue=args.venue)
    paths = {"tracab": tracab, "metrica-epts": metrica_epts}[args.format].write(session, args.out, progress=not args.quiet)
    for w in session.warnings:
        print(f"warning: {w}", file=sys.stderr)
    if session.dropped:
        print(f"warning: {session.dropped} rows left out: a second track of the same player in a frame", file=sys.stderr)
    teams = ", ".join(f"{t} {len(session.team(t))}" for t in lineup.TEAMS if session.team(t))
    print(f"exported {len(session.frames)} frames at {session.frame_rate} Hz, {len(session.players)} players ({teams}"
          f"{'; no players.csv: one team, track ids as jerseys' if session.single_team else ''}) as {args.format}; "
          f"wrote {', '.join(str(p) for p in paths)}")
    return 0


def _eval(args) -> int:
    from sportcap.evaluate.cli import main_eval

    return main_eval(args.rest)


def _eval_pose(args) -> int:
    from sportcap.evaluate.pose import main_eval_pose

    return main_eval_pose(args.rest)


def _bench_pipeline(args) -> int:
    from sportcap.bench import bench_pipeline

    bench_pipeline(args.workdir, players=args.players, duration_s=args.duration, seed=args.seed, repeats=args.repeats,
                   config=args.config, threads=args.threads, baseline=args.baseline)
    return 0


def _bench_tracking(args) -> int:
    from sportcap.bench import bench_tracking

    rows = bench_tracking(args.workdir, tuple(args.seeds), tuple(args.scenarios), args.duration, args.players, args.config)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


def _train(args) -> int:
    from sportcap.sparkle.train import TrainConfig, train

    overrides = []
    for item in args.set:
        key, eq, value = item.partition("=")
        if not eq or not key:
            print(f"sportcap train: --set {item!r}: expected KEY=VALUE (e.g. model.heads=8)", file=sys.stderr)
            return 2
        overrides.append((key, value))
    if args.steps is not None:
        overrides.append(("train.steps", str(args.steps)))
    cfg = TrainConfig.load(args.config, tuple(overrides))
    if args.restart_schedule and not args.init:
        print("sportcap train: --restart-schedule needs --init", file=sys.stderr)
        return 2
    from sportcap.device import resolve_device

    device = resolve_device(args.device) if args.device else None  # None: cuda where there is one, else cpu
    _refuse_overwriting([Path(args.out) / n for n in ("last.pt", "model.pt", "log.jsonl", "val.json")], args.config, args.init)
    train(cfg, args.out, data_dir=args.data, resume=not args.restart, device=device, init=args.init,
          restart_schedule=args.restart_schedule)
    return 0


def _bench_pose(args) -> int:
    from sportcap.bench import bench_pose

    bench_pose(players=args.players, configs=tuple(args.configs), threads=args.threads, bf16=args.bf16)
    return 0


def _bench_fit(args) -> int:
    from sportcap.bench import bench_fit

    bench_fit(players=args.players, points=tuple(args.points), iterations=tuple(args.iterations), basis=tuple(args.basis),
              vertices=tuple(args.vertices), refresh=tuple(args.refresh), repeats=args.repeats, threads=args.threads)
    return 0


def _bench_motion(args) -> int:
    from sportcap.bench import bench_motion

    bench_motion(seed=args.seed, scenario=args.scenario, players=args.players, duration_s=args.duration, split=args.split)
    return 0


def _bench_samples(args) -> int:
    from sportcap.bench import bench_samples

    bench_samples(seconds=args.seconds)
    return 0


def _simulate(args) -> int:
    from sportcap.sim.scenarios import SPORT
    from sportcap.sim.session import SimConfig, simulate

    venue = args.venue or SPORT.get(args.scenario, "football")
    cfg = SimConfig(
        venue=venue, sensors=args.sensors or _default_rig(venue), players=args.players,
        duration_s=args.duration, seed=args.seed, scenario=args.scenario or _default_scenario(venue),
        motions=args.motions, motion_split=args.motion_split, sim_rate_hz=args.sim_rate,
    )
    _refuse_overwriting([args.out / n for n in ("session.mcap", "gt.npz", "gt_tracks.txt", "scene.json")],
                        cfg.sensors, cfg.motions, cfg.venue)
    r = simulate(cfg, args.out, progress=not args.quiet)
    print(
        f"simulated {r.frames} frames ({r.sweeps} sweeps, {r.points / max(r.sweeps, 1):.0f} points a sweep) "
        f"in {r.seconds:.1f} s ({r.frames / r.seconds:.1f} frames/s); wrote " + ", ".join(r.files.values())
    )
    return 0


def _default_rig(venue: str) -> str:
    from sportcap.config import find_config

    name = "basketball-2x-os1-64" if Path(venue).stem == "basketball" else "football-4x-os1-128"
    return str(find_config("sensors", name))


def _default_scenario(venue: str) -> str:
    return "basketball" if Path(venue).stem == "basketball" else "open"


def _render_frame(args) -> int:
    from sportcap.sim.render import render_frame

    _refuse_overwriting([args.out], *Path(args.session).glob("*"))
    out = render_frame(Path(args.session), args.frame, Path(args.out))
    print(f"wrote {out}")
    return 0


def _demo(args) -> int:
    from sportcap.demo import run_demo

    return run_demo(Path(args.out), players=args.players, duration_s=args.duration, seed=args.seed)


def build_parser() -> argparse.ArgumentParser:
    from sportcap.sim.scenarios import SCENARIOS

    p = argparse.ArgumentParser(prog="sportcap", description="Multi-LiDAR player tracking and Sparkle body capture.")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="simulate a short football session, process it and score it")
    d.add_argument("--out", default="out/demo", help="folder for the demo's outputs (default: out/demo)")
    d.add_argument("--players", type=int, default=25, help="people on the pitch (default 25: two teams and 3 referees)")
    d.add_argument("--duration", type=float, default=20.0, help="seconds simulated (default 20)")
    d.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    d.set_defaults(func=_demo)

    s = sub.add_parser("simulate", help="simulate a multi-LiDAR session of play with ground truth")
    s.add_argument("--venue", default=None, help="venue name in configs/venues or a venue YAML (default: the scenario's sport's, football)")
    s.add_argument("--players", type=int, default=22, help="number of people on the field (default 22)")
    s.add_argument("--duration", type=float, default=60.0, help="seconds of play (default 60)")
    s.add_argument("--sensors", default=None, help="sensor rig YAML (default: configs/sensors/football-4x-os1-128.yaml, or the basketball rig)")
    s.add_argument("--seed", type=int, default=0, help="random seed; the same seed gives the same files")
    s.add_argument("--scenario", choices=SCENARIOS, default=None,
                   help="kind of play, on its sport's venue (default: open, or basketball; sportcap/sim/play.py describes each)")
    s.add_argument("--motions", default=None, help="motion library .npz or folder of BVH / DeepMimic files (default: built-in)")
    s.add_argument("--motion-split", choices=("train", "val"), default=None,
                   help="only motion clips whose trial is in Sparkle's train or val split (val: motion never trained on)")
    s.add_argument("--sim-rate", type=float, default=50.0, help="body pose samples per second within sweeps (default 50)")
    s.add_argument("--out", required=True, type=Path, help="output folder")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=_simulate)

    co = sub.add_parser("config", help="pipeline configs: show every setting a config runs with").add_subparsers(dest="action", required=True)
    cs = co.add_parser("show", help="print a pipeline config's every key and value as YAML (its file holds only what it changes)")
    cs.add_argument("name", nargs="?", default=None, help="a name in configs/pipeline or a YAML (default: default)")
    cs.set_defaults(func=_config_show)

    pr = sub.add_parser("process", help="track the players of a recorded multi-LiDAR MCAP log")
    pr.add_argument("log", type=Path, help="the recording: sportcap MCAP, Ouster pcap / OSF, Velodyne pcap, ROS 1 / ROS 2 bag, "
                                           "MCAP of ROS messages, PCD file or folder (recognised by content)")
    pr.add_argument("--out", required=True, type=Path, help="output folder")
    pr.add_argument("--config", default=None, help="pipeline YAML or a name in configs/pipeline (default: default, the bodies fitted to the points at one network window a frame; fit: two fitted windows a frame, blended, about half the frame rate)")
    pr.add_argument("--venue", default=None, help="venue name in configs/venues or a venue YAML, whose activity zone is cropped to (default: the config's, football)")
    pr.add_argument("--calibration", default=None, help="sensor poses YAML, instead of the log's /tf")
    pr.add_argument("--checkpoint", default=None, help="Sparkle checkpoint for body capture (default: the config's, else sportcap/sparkle/assets/sparkle_cpu.pt)")
    pr.add_argument("--no-pose", action="store_true", help="skip Sparkle body capture: tracking only")
    pr.add_argument("--offline", action="store_true",
                    help="correct identities with hindsight (tracker.offline: contacts re-decided, broken tracks stitched; output held 12 s back)")
    pr.add_argument("--roster", default=None, help="roster YAML naming tracks (team, jersey, name) for the analytics")
    pr.add_argument("--no-analytics", action="store_true", help="no players.csv, team.csv, report.html or analytics.rrd")
    pr.add_argument("--device", default="cpu", help="torch device of the pose network: cpu (default), cuda, cuda:N, mps; "
                    "an error where there is no such device")
    pr.add_argument("--quiet", action="store_true", help="no progress bar")
    pr.add_argument("--metadata", action="append", default=None, metavar="PATH",
                    help="an Ouster pcap's metadata JSON (default: the .json beside it), or a PCD folder's poses file; repeatable")
    pr.set_defaults(func=_process)

    cv = sub.add_parser("convert", help="write any recording sportcap reads (pcap, bag, PCD, OSF) as sportcap's LiDAR MCAP")
    cv.add_argument("input", type=Path, help="the recording (recognised by content, as process reads it)")
    cv.add_argument("--out", required=True, type=Path, help="MCAP file to write (written under a temporary name, then renamed)")
    cv.add_argument("--metadata", action="append", default=None, metavar="PATH",
                    help="an Ouster pcap's metadata JSON (default: the .json beside it), or a PCD folder's poses file; repeatable")
    cv.add_argument("--calibration", default=None, help="sensor poses YAML (sensors: {name: {translation, rotation}}), for "
                                                          "recordings without them (a pcap has none)")
    cv.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd", help="chunk compression (default zstd)")
    cv.add_argument("--quiet", action="store_true", help="no progress bar")
    cv.set_defaults(func=_convert)

    ca = sub.add_parser("calibrate", help="each sensor's pose from a log: floor levelled, sensors registered to the venue and each other")
    ca.add_argument("log", type=Path, help="LiDAR log (the static scene of its first sweeps is used)")
    ca.add_argument("--out", type=Path, default=None, help="calibration YAML to write (the --calibration format of process, with residuals)")
    ca.add_argument("--venue", default=None, help="venue name in configs/venues or a venue YAML whose goals, flags, walls and hoops the rig is registered to")
    ca.add_argument("--calibration", default=None, help="rough starting poses YAML (default: the log's /tf or metadata)")
    ca.add_argument("--points", type=Path, default=None, help="MARKS.yaml: sensor-frame points marked with their venue coordinates")
    ca.add_argument("--check", default=None, metavar="CALIBRATION.yaml", help="check this calibration: name each sensor whose pose is off, by how much (exit 1 if any)")
    ca.add_argument("--sweeps", type=int, default=20, help="first sweeps per sensor whose static scene is used (default 20)")
    ca.add_argument("--tolerance-cm", type=float, default=5.0, help="with --check: largest translation error passed (default 5 cm)")
    ca.add_argument("--tolerance-deg", type=float, default=0.3, help="with --check: largest rotation error passed (default 0.3 deg)")
    ca.add_argument("--quiet", action="store_true", help="no progress bar")
    ca.set_defaults(func=_calibrate)

    ba = sub.add_parser("batch", help="process many logs (a manifest or a folder), resumable, on this machine or a Ray cluster")
    ba.add_argument("manifest", type=Path, help="manifest YAML (logs: [{name, log, gt, venue, calibration, config}]) or a folder of .mcap logs")
    ba.add_argument("--out", required=True, type=Path, help="output folder: OUT/<name>/ per log (what `process` writes), OUT/batch.json, OUT/batch.csv")
    ba.add_argument("--jobs", type=int, default=1, help="logs processed at once (default 1)")
    ba.add_argument("--engine", choices=("local", "ray"), default="local", help="local: a process pool here (default); ray: Ray tasks")
    ba.add_argument("--address", default=None, help="with --engine ray: the cluster to join (default: a local Ray started for the run)")
    ba.add_argument("--threads", type=int, default=None, help="torch threads per log (default: the cores divided by --jobs; 1 per task on a Ray cluster)")
    ba.add_argument("--retries", type=int, default=2, help="further tries of a log whose worker died (default 2)")
    ba.add_argument("--config", default=None, help="pipeline config of the logs that name none (default: default)")
    ba.add_argument("--venue", default=None, help="venue of the logs that name none (default: the config's)")
    ba.add_argument("--checkpoint", default=None, help="Sparkle checkpoint for body capture (default: the config's)")
    ba.add_argument("--no-pose", action="store_true", help="skip Sparkle body capture: tracking only")
    ba.add_argument("--quiet", action="store_true", help="no progress bar (a line per finished log still)")
    ba.set_defaults(func=_batch)

    an = sub.add_parser("analytics", help="physical, body and team metrics of a result folder: players.csv, team.csv, report.html")
    an.add_argument("result", type=Path, help="result folder of `sportcap process` (tracks.csv, and bodies.npz if captured)")
    an.add_argument("--config", default=None, help="analytics YAML or a name in configs/analytics (default: default)")
    an.add_argument("--roster", default=None, help="roster YAML naming tracks: players: [{track, at, team, jersey, name}]")
    an.set_defaults(func=_analytics)

    ex = sub.add_parser("export", help="a result folder as TRACAB or Metrica EPTS tracking data (kloppy reads both), or its rerun team layer")
    ex.add_argument("result", type=Path, help="result folder of `sportcap process` (tracks.csv; players.csv of `sportcap analytics` for teams)")
    ex.add_argument("--format", required=True, choices=("tracab", "metrica-epts", "rerun"),
                    help="tracab: tracab_raw.dat + tracab_metadata.json; metrica-epts: epts_raw.txt + epts_metadata.xml; "
                         "rerun: analytics.rrd (teams, shapes, labels) to open with session.rrd")
    ex.add_argument("--out", required=True, type=Path, help="output folder")
    ex.add_argument("--venue", default=None, help="venue for the pitch size (default: the result's summary.json, else football)")
    ex.add_argument("--quiet", action="store_true", help="no progress bar")
    ex.set_defaults(func=_export)

    ev = sub.add_parser("eval", help="score tracks against ground truth (MOTA, IDF1, HOTA); `sportcap eval --help`", add_help=False)
    ev.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    ev.set_defaults(func=_eval)

    ep = sub.add_parser("eval-pose", help="score captured bodies against ground truth (J/V Err, Ang Err by distance and occlusion); `sportcap eval-pose --help`", add_help=False)
    ep.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    ep.set_defaults(func=_eval_pose)

    rf = sub.add_parser("render-frame", help="draw one frame of a simulated session (bird's-eye and side view) to PNG")
    rf.add_argument("session", help="folder written by `sportcap simulate`")
    rf.add_argument("--frame", type=int, default=0, help="frame index (default 0)")
    rf.add_argument("--out", required=True, help="PNG file")
    rf.set_defaults(func=_render_frame)

    m = sub.add_parser("motions", help="the motion library: import, list, render").add_subparsers(dest="action", required=True)
    mi = m.add_parser("import", help="retarget BVH / DeepMimic files or folders onto the body model into a library")
    mi.add_argument("paths", nargs="+", help="mocap files or folders (searched recursively for .bvh and DeepMimic .txt)")
    mi.add_argument("--out", required=True, type=Path, help="library file to write (.npz)")
    mi.add_argument("--fps", type=float, default=30.0, help="frame rate of the stored clips (default 30)")
    mi.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    mi.add_argument("--mirror", action="store_true", help="also store the left-right mirror of every clip")
    mi.add_argument("--body", default=None, help="body model file (default: the built-in model)")
    mi.set_defaults(func=_motions_import)
    ml = m.add_parser("list", help="print the clips of a library")
    ml.add_argument("--library", default=None, type=Path, help="library file (default: the built-in CMU library)")
    ml.add_argument("--json", action="store_true", help="print a JSON array, one object per clip")
    ml.set_defaults(func=_motions_list)
    mr = m.add_parser("render", help="draw a clip's posed mesh at a few frames to PNG")
    mr.add_argument("clip", help="clip name or CMU trial (e.g. 02_01)")
    mr.add_argument("--out", required=True, type=Path, help="PNG file to write")
    mr.add_argument("--library", default=None, type=Path, help="library file (default: built-in)")
    mr.add_argument("--frames", type=int, default=5, help="number of frames drawn (default 5)")
    mr.add_argument("--body", default=None, help="body model file (default: the built-in model)")
    mr.set_defaults(func=_motions_render)

    t = sub.add_parser("train", help="train Sparkle (or the direct-regression baseline) on simulated windows")
    t.add_argument("--config", default="configs/model/cpu.yaml", help="model config YAML (configs/model/{cpu,paper,direct}.yaml)")
    t.add_argument("--out", required=True, help="run folder: data/ cache, last.pt (resumable), model.pt, log.jsonl, val.json")
    t.add_argument("--data", default=None, help="window cache folder to use or fill (default OUT/data); share it between runs")
    t.add_argument("--steps", type=int, default=None, help="override the config's training steps")
    t.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config value (dotted key, YAML value), e.g. --set model.swing_twist_init=false; repeatable")
    t.add_argument("--device", default=None, help="torch device (default: cuda when available, else cpu); "
                   "a named device that is not there is an error")
    t.add_argument("--restart", action="store_true", help="ignore OUT/last.pt instead of resuming from it")
    t.add_argument("--init", default=None, help="start from this checkpoint's weights and step count (fine-tuning; fresh optimiser)")
    t.add_argument("--restart-schedule", action="store_true",
                   help="with --init: count steps from 0 (fresh warm-up and cosine over --steps), e.g. after the anchors changed")
    t.set_defaults(func=_train)

    b = sub.add_parser("bench", help="benchmarks that print measured numbers").add_subparsers(dest="what", required=True)
    bb = b.add_parser("body", help="body-model forward time for several batch sizes")
    bb.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    bb.add_argument("--repeats", type=int, default=20, help="timed repeats per size; the median is printed")
    bb.add_argument("--sizes", type=int, nargs="+", default=[1, 25, 256], help="batch sizes (default 1 25 256)")
    bb.set_defaults(func=_bench_body)
    bs = b.add_parser("samples", help="Sparkle training samples per second (in-process and 2 workers)")
    bs.add_argument("--seconds", type=float, default=20.0, help="time per measurement (default 20)")
    bs.set_defaults(func=_bench_samples)
    bm = b.add_parser("motion", help="foot skating of the simulator's body motion against the captured clips")
    bm.add_argument("--seed", type=int, default=201, help="session seed (default 201)")
    bm.add_argument("--scenario", default="open", choices=SCENARIOS, help="kind of play (default open)")
    bm.add_argument("--players", type=int, default=22, help="players (default 22)")
    bm.add_argument("--duration", type=float, default=30.0, help="seconds (default 30)")
    bm.add_argument("--split", default="val", choices=("train", "val"), help="motion split (default val)")
    bm.set_defaults(func=_bench_motion)
    bp = b.add_parser("pose", help="Sparkle inference speed per model config (cpu, paper) on the CPU and any GPU")
    bp.add_argument("--players", type=int, default=22, help="windows in the batch (default 22)")
    bp.add_argument("--configs", nargs="+", default=["cpu", "paper"], help="model configs (default: cpu paper)")
    bp.add_argument("--threads", type=int, default=1, help="CPU threads (default 1)")
    bp.add_argument("--bf16", action="store_true", help="also time the perception in bfloat16 on the CPU (pose.bf16)")
    bp.set_defaults(func=_bench_pose)
    bf = b.add_parser("fit", help="speed of the fit of bodies to their points (pose.fit) per points, iterations, basis, vertices and refresh")
    bf.add_argument("--players", type=int, default=22, help="windows in the batch (default 22)")
    bf.add_argument("--points", type=int, nargs="+", default=[30, 64], help="points per person-frame (default 30 64)")
    bf.add_argument("--iterations", type=int, nargs="+", default=[3, 5], help="Gauss-Newton iterations (default 3 5)")
    bf.add_argument("--basis", type=int, nargs="+", default=[None], help="temporal basis sizes (default: the fit preset's)")
    bf.add_argument("--vertices", type=int, nargs="+", default=[None], help="body vertices searched (default: the fit preset's)")
    bf.add_argument("--refresh", type=int, nargs="+", default=[None], help="iterations between searches (default: the fit preset's)")
    bf.add_argument("--repeats", type=int, default=3, help="timed runs per setting, the median reported (default 3)")
    bf.add_argument("--threads", type=int, default=2, help="CPU threads (default 2)")
    bf.set_defaults(func=_bench_fit)
    bl = b.add_parser("pipeline", help="sportcap process against a baseline (the log read in the main thread, the system allocator, or another config), alternated")
    bl.add_argument("--workdir", default="out/bench", type=Path, help="where the session is simulated once and reused (default out/bench)")
    bl.add_argument("--players", type=int, default=22, help="players (default 22)")
    bl.add_argument("--duration", type=float, default=10.0, help="seconds of play (default 10)")
    bl.add_argument("--seed", type=int, default=201, help="simulation seed, held-out motion (default 201)")
    bl.add_argument("--repeats", type=int, default=5, help="runs of each variant, alternated (default 5)")
    bl.add_argument("--config", default=None, help="pipeline config, a name in configs/pipeline or a YAML (default: default)")
    bl.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    bl.add_argument("--baseline", default="main-thread", metavar="main-thread|system-allocator|config:NAME",
                    help="main-thread: reading the log in the main thread, in this process (default); "
                         "system-allocator: the C library's allocator as it is, each run in a child process; "
                         "config:NAME: another pipeline config (a name in configs/pipeline or a YAML), in this process")
    bl.set_defaults(func=_bench_pipeline)
    bt = b.add_parser("tracking", help="our tracker vs a DBSCAN + Hungarian baseline per scenario and rig on simulated sessions "
                                       "(MOTA, IDF1, HOTA, ID switches by cause, fps)")
    bt.add_argument("--workdir", default="out/bench", type=Path, help="where sessions are simulated once and reused (default out/bench)")
    bt.add_argument("--seeds", type=int, nargs="+", default=[101, 102], help="simulation seeds (default 101 102; the tests use others)")
    bt.add_argument("--scenarios", nargs="+", default=["open", "corner", "basketball"], metavar="CASE",
                    help="cases (sportcap/track/benchmark.py: open, open-4x-vlp16, open-8x-os1-128, corner, free-kick, "
                         "celebration, fifa-drill, basketball, screens, post-up, rebound; default open corner basketball)")
    bt.add_argument("--duration", type=float, default=60.0, help="seconds per session (default 60)")
    bt.add_argument("--players", type=int, default=None, help="people per session (default: the case's, 25 in football open play)")
    bt.add_argument("--config", default=None, help="pipeline config whose detector and tracker run, a name in configs/pipeline or a YAML (default: default)")
    bt.add_argument("--json", type=Path, default=None, help="also write the rows to this JSON file")
    bt.set_defaults(func=_bench_tracking)
    return p


def main(argv=None) -> int:
    """Run a command; returns the exit status. What sportcap refuses on purpose (a SportcapError:
    a bad input, config or output) and an OSError naming its file (no such file, disk full) are
    one line `sportcap: ...` and status 1; an interrupt is status 128 + the signal (130 for
    Ctrl-C); anything else is a bug and keeps its traceback."""
    from sportcap.errors import SportcapError

    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        return _run(argv)
    except SportcapError as e:
        print(f"sportcap: {_one_line(e)}", file=sys.stderr)
        return 1
    except OSError as e:
        if e.filename is None:
            raise
        print(f"sportcap: {e.filename}: {e.strerror or e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:  # run_control.Interrupted says which signal; Ctrl-C otherwise
        signum = getattr(e, "signum", signal.SIGINT)
        print(f"sportcap: {e if str(e) else 'interrupted'}", file=sys.stderr)
        return 128 + int(signum)


def _run(argv: list[str]) -> int:
    from sportcap.allocator import keep_freed_memory

    keep_freed_memory()
    if argv[:1] == ["eval"]:  # its own parser (argparse cannot pass "--help" through a subcommand)
        return _eval(argparse.Namespace(rest=argv[1:]))
    if argv[:1] == ["eval-pose"]:
        return _eval_pose(argparse.Namespace(rest=argv[1:]))
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


def _refuse_overwriting(outputs, *inputs) -> None:
    """OutputError when one of a command's outputs is one of its inputs (sportcap.atomic.check_not_inputs);
    inputs that are not paths (None, a config name) are left out."""
    from sportcap.atomic import check_not_inputs

    check_not_inputs(outputs, [i for i in inputs if i is not None and Path(i).exists()])


def _one_line(e: Exception) -> str:
    lines = [ln for ln in str(e).splitlines() if ln.strip()] or [type(e).__name__]
    return lines[0] + (f" (and {len(lines) - 1} more: {'; '.join(lines[1:])})" if len(lines) > 1 else "")


if __name__ == "__main__":
    sys.exit(main())
