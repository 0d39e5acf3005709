"""`sportcap bench ...`: the benchmarks that print measured numbers (sportcap.bench)."""

from __future__ import annotations

import json
from pathlib import Path


def _bench_body(args) -> int:
    from sportcap.bench import bench_body

    bench_body(threads=args.threads, repeats=args.repeats, sizes=args.sizes)
    return 0


def _bench_samples(args) -> int:
    from sportcap.bench import bench_samples

    bench_samples(seconds=args.seconds)
    return 0


def _bench_motion(args) -> int:
    from sportcap.bench import bench_motion

    bench_motion(seed=args.seed, scenario=args.scenario, players=args.players, duration_s=args.duration, split=args.split)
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


def add_parsers(sub) -> None:
    """bench body, samples, motion, pose, fit, pipeline, tracking."""
    from sportcap.sim.scenarios import SCENARIOS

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
    bt = b.add_parser("tracking", help="sportcap's tracker vs a DBSCAN + Hungarian baseline per scenario and rig on simulated sessions "
                                       "(MOTA, IDF1, HOTA, ID switches by cause, fps)")
    bt.add_argument("--workdir", default="out/bench", type=Path, help="where sessions are simulated once and reused (default out/bench)")
    bt.add_argument("--seeds", type=int, nargs="+", default=[101, 102], help="simulation seeds (default 101 102; the tests use others)")
    bt.add_argument("--scenarios", nargs="+", default=["open", "corner", "basketball"], metavar="CASE",
                    help="cases (sportcap/track/benchmark.py: open, open-4x-vlp16, open-8x-os1-128, corner, free-kick, "
                         "celebration, fifa-drill, basketball, screens, post-up, rebound; default open corner basketball)")
    bt.add_argument("--duration", type=float, default=60.0, help="seconds per session (default 60)")
    bt.add_argument("--players", type=int, default=None, help="people per session (default: the case's, 25 in football open play)")
    bt.add_argument("--config", default=None, help="pipeline config whose detector and tracker run, a name in configs/pipeline or a YAML "
                                                  "(default: each case's own: sparse for open-4x-vlp16, default otherwise)")
    bt.add_argument("--json", type=Path, default=None, help="also write the rows to this JSON file")
    bt.set_defaults(func=_bench_tracking)
