"""The commands that make and process sessions: demo, simulate, config show, process, convert,
calibrate and batch."""

from __future__ import annotations

import dataclasses
import signal
import sys
from pathlib import Path

from sportcap.commands import refuse_overwriting


def _demo(args) -> int:
    from sportcap.demo import run_demo

    return run_demo(Path(args.out), players=args.players, duration_s=args.duration, seed=args.seed)


def _simulate(args) -> int:
    from sportcap.sim.scenarios import SPORT
    from sportcap.sim.session import SimConfig, simulate

    venue = args.venue or SPORT.get(args.scenario, "football")
    cfg = SimConfig(
        venue=venue, sensors=args.sensors or default_rig(venue), players=args.players,
        duration_s=args.duration, seed=args.seed, scenario=args.scenario or _default_scenario(venue),
        motions=args.motions, motion_split=args.motion_split, sim_rate_hz=args.sim_rate,
    )
    refuse_overwriting([args.out / n for n in ("session.mcap", "gt.npz", "gt_tracks.txt", "scene.json")],
                        cfg.sensors, cfg.motions, cfg.venue)
    r = simulate(cfg, args.out, progress=not args.quiet)
    print(
        f"simulated {r.frames} frames ({r.sweeps} sweeps, {r.points / max(r.sweeps, 1):.0f} points a sweep) "
        f"in {r.seconds:.1f} s ({r.frames / r.seconds:.1f} frames/s); wrote " + ", ".join(r.files.values())
    )
    return 0


def default_rig(venue: str) -> str:
    from sportcap.config import find_config

    name = "basketball-2x-os1-64" if Path(venue).stem == "basketball" else "football-4x-os1-128"
    return str(find_config("sensors", name))


def _default_scenario(venue: str) -> str:
    return "basketball" if Path(venue).stem == "basketball" else "open"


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
    refuse_overwriting([args.out / n for n in (*OUTPUTS.values(), "summary.json")], args.config)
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
    refuse_overwriting([args.out] if args.out else [], args.log, args.calibration, args.points, args.check)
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


def add_parsers(sub) -> None:
    """demo, simulate, config, process, convert, calibrate, batch."""
    from sportcap.sim.scenarios import SCENARIOS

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

    pr = sub.add_parser("process", help="a multi-LiDAR recording to tracked players, their bodies (Sparkle, fitted to "
                                        "the points), analytics and viewer files")
    pr.add_argument("log", type=Path, help="the recording: sportcap MCAP, Ouster pcap / OSF, Velodyne pcap, ROS 1 / ROS 2 bag, "
                                           "MCAP of ROS messages, PCD file or folder (recognised by content)")
    pr.add_argument("--out", required=True, type=Path, help="output folder")
    pr.add_argument("--config", default=None, help="pipeline YAML or a name in configs/pipeline: default (the bodies fitted to the points at one network window a frame), "
                    "fit (two fitted windows a frame, blended: the best bodies at about half the frame rate), sparse (a rig of "
                    "few-beam sensors: one-point detections); `sportcap config show NAME` prints every setting")
    pr.add_argument("--venue", default=None, help="venue name in configs/venues or a venue YAML, whose activity zone is cropped to (default: the config's, football)")
    pr.add_argument("--calibration", default=None, help="sensor poses YAML, instead of the log's /tf")
    pr.add_argument("--checkpoint", default=None, help="Sparkle checkpoint for body capture (default: the config's, else sportcap/sparkle/assets/sparkle_cpu.pt)")
    pr.add_argument("--no-pose", action="store_true", help="skip Sparkle body capture: tracking only")
    pr.add_argument("--offline", action="store_true",
                    help="correct identities with hindsight (tracker.offline: contacts re-decided, broken tracks stitched, "
                         "ghost tracks withheld; output held 12 s back)")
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
