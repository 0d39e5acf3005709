"""Benchmarks: print measured numbers (medians of repeats), never assert."""

from __future__ import annotations

import itertools
import time

import numpy as np
import torch

from sportcap.body.lbs import rotation_angle_deg
from sportcap.body.model import load_body_model
from sportcap.body.swing_twist import SolverLayout, solve_pose
from sportcap.errors import ConfigError


def _median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times) * 1000)


def bench_body(threads: int = 1, repeats: int = 20, sizes=(1, 25, 256)) -> list[dict]:
    """Body forward (float32, no grad) and swing-twist solve times per batch size, and the solve's
    mean rotation error on exact joints and anchors of random poses (float32)."""
    torch.set_num_threads(threads)
    model = load_body_model()
    s = model.data.sparkle
    layout = SolverLayout.build(s.anchor_joints)
    aw = torch.as_tensor(model.data.weights[s.anchor_vertices], dtype=torch.float32)
    g = torch.Generator().manual_seed(0)
    rows = []
    print(f"body model: {model.num_vertices} vertices, {threads} thread(s), median of {repeats}")
    print(f"{'bodies':>7s} {'forward ms':>11s} {'bodies/s':>9s} {'solve ms':>9s} {'solve err deg':>15s}")
    for B in sizes:
        go, bp = torch.randn(B, 3, generator=g) * 0.3, torch.randn(B, 69, generator=g) * 0.3
        be = torch.randn(B, 10, generator=g)
        with torch.no_grad():
            f_ms = _median_ms(lambda: model(go, bp, be), repeats)
            out, rest = model(go, bp, be), model(betas=be)
            a, ra = out.vertices[:, s.anchor_vertices], rest.vertices[:, s.anchor_vertices]
            s_ms = _median_ms(lambda: solve_pose(out.joints, a, rest.joints, ra, layout, aw), repeats)
            go2, bp2, _, _ = solve_pose(out.joints, a, rest.joints, ra, layout, aw)
        err = float(rotation_angle_deg(torch.cat([go, bp], 1).double(), torch.cat([go2, bp2], 1).double()).mean())
        rows.append({"bodies": B, "forward_ms": f_ms, "solve_ms": s_ms, "solve_error_deg": err})
        print(f"{B:7d} {f_ms:11.2f} {B / f_ms * 1000:9.0f} {s_ms:9.2f} {err:15.4f}")
    return rows


def bench_samples(seconds: float = 20.0, workers=(0, 2)) -> list[dict]:
    """Sparkle training samples per second, in-process and with DataLoader worker processes."""
    from torch.utils.data import DataLoader

    from sportcap.sim.samples import PersonWindows, SampleConfig

    torch.set_num_threads(1)
    rows = []
    print(f"{'workers':>7s} {'windows':>8s} {'person-frames/s':>16s}")
    for w in workers:
        cfg = SampleConfig(seed=0)
        loader = DataLoader(PersonWindows(cfg), batch_size=None, num_workers=w)
        it = iter(loader)
        next(it)  # start-up (workers, warp kernels) is not throughput
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            next(it)
            n += 1
        rate = n * cfg.window / (time.perf_counter() - t0)
        rows.append({"workers": w, "person_frames_per_s": rate})
        print(f"{w:7d} {n:8d} {rate:16.0f}")
        del it, loader
    return rows


def bench_tracking(workdir, seeds=(101, 102), scenarios=("open", "corner", "basketball"), duration_s: float = 60.0,
                   players: int | None = None, config: str | None = None) -> list[dict]:
    """Our detector + tracker against the naive baseline per case (scenario and rig), on
    simulated sessions of seeds the tests never use: sportcap.track.benchmark."""
    from sportcap.errors import ConfigError
    from sportcap.track import benchmark

    unknown = [c for c in scenarios if c not in benchmark.CASES]
    if unknown:
        raise ConfigError(f"bench tracking: unknown case {unknown[0]!r} (known: {', '.join(benchmark.CASES)})")
    return benchmark.bench_tracking(workdir, tuple(seeds), tuple(scenarios), duration_s, players, config)


CONFIG_BASELINE = "config:"  # + a pipeline config's name or path
_NAMED_BASELINES = ("main-thread", "system-allocator")
PIPELINE_BASELINES = (*_NAMED_BASELINES, CONFIG_BASELINE + "NAME")


def bench_pipeline(workdir, players: int = 22, duration_s: float = 10.0, seed: int = 201, repeats: int = 5,
                   config: str | None = None, threads: int = 2, baseline: str = "main-thread") -> list[dict]:
    """`sportcap process` (the pipeline config `config`, default: default) on one simulated
    session of held-out motion against a baseline, the two alternated `repeats` times so that the
    machine's drifts fall on both. Baselines: "main-thread", the same config reading the log in the
    main thread (`ingest.read_ahead: 0`), both run in this process; "system-allocator", the same
    config in a child process each, with freed memory kept for reuse (sportcap.allocator, what the
    CLI does) against the C library's allocator as it is (SPORTCAP_ALLOCATOR=system);
    "config:NAME", another pipeline config (a name in configs/pipeline or a YAML), both run in
    this process. Prints each run's frames/s and per-stage ms, the medians and their ratio, the
    median of each pair's ratio (a run against the baseline run after it), and whether every run
    of a variant gave the same tracks.csv and bodies.npz bytes as its first (and, but for a
    config baseline, as the other variant's). The session is simulated once into workdir and
    reused while the simulator's version is the same."""
    import dataclasses
    import json
    import os
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from sportcap.allocator import ENV
    from sportcap.pipeline import IngestConfig, PipelineConfig, process
    from sportcap.sim.session import SimConfig, is_current, simulate

    other = baseline.removeprefix(CONFIG_BASELINE) if baseline.startswith(CONFIG_BASELINE) else None
    if other is None and baseline not in _NAMED_BASELINES:
        raise ConfigError(f"bench pipeline: unknown baseline {baseline!r} (known: {', '.join(PIPELINE_BASELINES)})")
    torch.set_num_threads(threads)
    session = Path(workdir) / f"open-{players}p-{duration_s:g}s-seed{seed}-val"
    if not is_current(session):
        print(f"simulating {session.name} ...")
        simulate(SimConfig(players=players, duration_s=duration_s, seed=seed, motion_split="val"), session, progress=False)
    log = session / "session.mcap"
    cfg = PipelineConfig.load(config)

    def in_process(c: PipelineConfig):
        return lambda out: process(log, out, c, progress=False)

    def in_child(allocator: str):
        def run(out: Path) -> dict:
            env = os.environ | {ENV: allocator, "OMP_NUM_THREADS": str(threads)}
            cmd = [sys.executable, "-m", "sportcap.cli", "process", str(log), "--out", str(out), "--quiet"]
            r = subprocess.run(cmd + (["--config", config] if config else []), env=env, capture_output=True, text=True)
            if r.returncode != 0:
                raise RuntimeError(f"bench pipeline: sportcap process failed: {(r.stderr.strip().splitlines() or ['?'])[-1]}")
            return json.loads((out / "summary.json").read_text())
        return run

    # the variant first, its baseline second: each returns the run's summary
    if baseline == "main-thread":
        ahead = cfg.ingest.read_ahead or IngestConfig.read_ahead
        variants = {"read ahead": in_process(dataclasses.replace(cfg, ingest=dataclasses.replace(cfg.ingest, read_ahead=ahead))),
                    "main thread": in_process(dataclasses.replace(cfg, ingest=dataclasses.replace(cfg.ingest, read_ahead=0)))}
    elif baseline == "system-allocator":
        variants = {"kept memory": in_child("keep"), "system": in_child("system")}
    else:
        variants = {Path(config or "default").stem: in_process(cfg), Path(other).stem: in_process(PipelineConfig.load(other))}
        if len(variants) < 2:
            raise ConfigError(f"bench pipeline: the config and its baseline {other!r} have the same name")
    rows, outputs = [], []
    print(f"{session.name}, pipeline config {config or 'default'}, {threads} torch thread(s), baseline {baseline}, alternated {repeats} times")
    print(f"{'variant':>12s} {'run':>4s} {'frames/s':>9s}  ms a frame")
    names = list(variants)
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            for name, run in variants.items():
                out = Path(tmp) / name.replace(" ", "_")
                s = run(out)
                outputs.append((name, {f: (out / f).read_bytes() for f in ("tracks.csv", "bodies.npz") if (out / f).exists()}))
                rows.append({"variant": name, "run": i, "frames_per_s": s["frames_per_s"], "per_stage_ms": s["per_stage_ms"]})
                stages = ", ".join(f"{k} {v:.1f}" for k, v in s["per_stage_ms"].items())
                print(f"{name:>12s} {i:4d} {s['frames_per_s']:9.2f}  {stages}")
    med = {n: float(np.median([r["frames_per_s"] for r in rows if r["variant"] == n])) for n in variants}
    first = {n: next(o for m, o in outputs if m == n) for n in names}
    same = all(o == first[n] for n, o in outputs) and (other is not None or first[names[0]] == first[names[1]])
    # each run against the baseline run right after it: the machine's slow drifts cancel in a pair
    paired = float(np.median([a["frames_per_s"] / b["frames_per_s"] for a, b in zip(rows[::2], rows[1::2])]))
    a, b = names
    print(f"median frames/s: {a} {med[a]:.2f}, {b} {med[b]:.2f} (ratio {med[a] / med[b]:.3f}); "
          f"median of the paired ratios {paired:.3f}; outputs {'byte-identical' if same else 'DIFFER'}"
          f"{' (each config against its own first run)' if other is not None else ''}")
    return rows


SPEED_BANDS = (0.0, 0.5, 2.0, 4.0, 6.0, 12.0)  # m/s: standing, walking, jogging, running, sprinting


def bench_motion(seed: int = 201, scenario: str = "open", players: int = 22, duration_s: float = 30.0, split: str = "val") -> list[dict]:
    """Foot skating of the simulator's body motion against the motion capture it is built from.

    The lower foot's ground speed (sim.animate.foot_skate) per band of the pelvis's speed: for the
    library clips as captured (the floor: a planted foot does not move, running has flight
    phases), and for a session's players (`plan` of a `sportcap simulate` config)."""
    from sportcap.sim.animate import foot_skate, select_clips
    from sportcap.sim.play import SPORT
    from sportcap.sim.session import SimConfig, load_motions, plan, split_clips
    from sportcap.venue import load_venue

    torch.set_num_threads(1)
    model = load_body_model()

    def skate(global_orient, body_pose, pelvis, betas, dt):  # N x T x ... -> (N x T skate, N x T pelvis speed)
        f = lambda a: torch.as_tensor(a, dtype=torch.float64)
        with torch.no_grad():
            J = model.posed_joints(f(global_orient), f(body_pose), f(betas), f(pelvis)).numpy()
        return foot_skate(J, dt), np.linalg.norm(np.gradient(pelvis[..., :2], dt, axis=1), axis=-1)

    cfg = SimConfig(players=players, duration_s=duration_s, seed=seed, scenario=scenario, motion_split=split,
                    venue=SPORT[scenario], sensors="basketball-2x-os1-64" if SPORT[scenario] == "basketball" else "football-4x-os1-128")
    venue = load_venue(cfg.venue)
    native = [skate(c.global_orient[None], c.body_pose[None], c.transl[None], c.betas[None], 1.0 / c.fps)
              for c in select_clips(split_clips(load_motions(cfg.motions), split), venue.sport)]
    n_skate, n_speed = (np.concatenate([x[i][0] for x in native]) for i in (0, 1))
    motion, _ = plan(cfg, venue, model)
    s_skate, s_speed = skate(motion.global_orient, motion.body_pose, motion.transl, motion.betas, 1.0 / cfg.sim_rate_hz)
    rows = []
    fmt = lambda v: "n/a" if v is None else f"{v:.3f}"  # noqa: E731
    print(f"lower foot's ground speed, median m/s: {split} clips as captured against a {scenario} session "
          f"({players} players, {duration_s:g} s, seed {seed})")
    print(f"{'pelvis m/s':>11s} {'clip frames':>12s} {'captured':>9s} {'session frames':>15s} {'simulated':>10s}")
    for lo, hi in zip(SPEED_BANDS[:-1], SPEED_BANDS[1:]):
        a, b = (n_speed >= lo) & (n_speed < hi), (s_speed >= lo) & (s_speed < hi)
        row = {"band": f"{lo:g}-{hi:g}", "clip_frames": int(a.sum()), "captured": float(np.median(n_skate[a])) if a.any() else None,
               "session_frames": int(b.sum()), "simulated": float(np.median(s_skate[b])) if b.any() else None}
        rows.append(row)
        print(f"{row['band']:>11s} {row['clip_frames']:12d} {fmt(row['captured']):>9s} {row['session_frames']:15d} {fmt(row['simulated']):>10s}")
    return rows


def _network_batch(players: int, window: int, points: int):
    """A batch the network's cost is timed on: points B x T x N x 3 spread like a standing player,
    its mask, and a sensor on -x for each point (read by view-aligned models)."""
    g = torch.Generator().manual_seed(0)
    pts = torch.randn(players, window, points, 3, generator=g) * torch.tensor([0.25, 0.25, 0.5]) + torch.tensor([0.0, 0.0, 1.0])
    return pts, torch.ones(players, window, points, dtype=torch.bool), torch.tensor([-20.0, 0.0]).expand(players, window, points, 2)


def bench_pose(players: int = 22, window: int = 8, points: int = 150, repeats: int = 5, threads: int = 1,
               configs=("cpu", "paper"), bf16: bool = False) -> list[dict]:
    """Sparkle inference (estimate: FPS, network, swing-twist, SMPL outputs) for one batch of
    `players` windows, per model config and device (the GPU too when there is one), without and with
    the mirror pass (estimate's `mirror`, which `sportcap process` runs), and with bf16 also with
    the perception in bfloat16 on the CPU (`pose.bf16`). Random weights: the cost does not depend
    on them. Person-frames/s = players x window / time."""
    from sportcap.config import find_config
    from sportcap.sparkle.estimate import estimate
    from sportcap.sparkle.train import TrainConfig

    torch.set_num_threads(threads)
    body = load_body_model().data
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    pts, mask, sensor_xy = _network_batch(players, window, points)
    rows = []
    print(f"{players} players x {window} frames x {points} points, {threads} CPU thread(s), median of {repeats}")
    print(f"{'config':>7s} {'params':>11s} {'device':>7s} {'mirror':>7s} {'bf16':>5s} {'ms/batch':>9s} {'person-frames/s':>16s} {'frames/s (all players)':>23s}")
    for name in configs:
        model = TrainConfig.load(find_config("model", name)).build_model(body)
        n = sum(p.numel() for p in model.parameters())
        for dev in devices:
            m, p, k, at = model.to(dev), pts.to(dev), mask.to(dev), sensor_xy.to(dev)
            for mirror, half in itertools.product((False, True), (False, True) if bf16 and dev == "cpu" else (False,)):

                def run(mirror=mirror, half=half):
                    estimate(m, p, k, sensor_xy=at, mirror=mirror, bf16=half)
                    if dev == "cuda":
                        torch.cuda.synchronize()

                ms = _median_ms(run, repeats)
                pf = players * window / ms * 1000
                rows.append({"config": name, "parameters": n, "device": dev, "mirror": mirror, "bf16": half, "ms": ms,
                             "person_frames_per_s": pf})
                print(f"{name:>7s} {n:11,d} {dev:>7s} {'yes' if mirror else 'no':>7s} {'yes' if half else 'no':>5s} {ms:9.1f} {pf:16.0f} "
                      f"{pf / players:23.1f}")
    return rows


def bench_fit(players: int = 22, window: int = 8, points=(30, 64), iterations=(3, 5), basis=(None,), vertices=(None,),
              refresh=(None,), repeats: int = 3, threads: int = 2, config: str = "fit", network_points: int = 256) -> list[dict]:
    """The fit of bodies to their points (sportcap.sparkle.fit) for one batch of `players`
    windows: ms a batch and a frame at the pipeline's stride (half the window), per points per
    person-frame, Gauss-Newton iterations, temporal basis size, body vertices and iterations
    between searches (None: the config's), the other settings from configs/pipeline/<config>.yaml;
    beside it, as the baseline, the network's estimate on the same batch (cpu config, mirror pass,
    `network_points` points a frame as the pipeline samples them). The points are a scan of the
    mean body's front; the cost does not depend on where they lie."""
    import dataclasses

    from sportcap.config import find_config
    from sportcap.pipeline import PipelineConfig
    from sportcap.sparkle import fit as F
    from sportcap.sparkle.estimate import estimate
    from sportcap.sparkle.train import TrainConfig

    torch.set_num_threads(threads)
    body = load_body_model()
    base = PipelineConfig.load(config).pose.fit
    R = torch.eye(3).expand(players, window, 24, 3, 3).clone()
    betas, pelvis = torch.zeros(players, 10), torch.zeros(players, window, 3)
    model = TrainConfig.load(find_config("model", "cpu")).build_model(body.data)
    cloud, full, seen_from = _network_batch(players, window, network_points)
    net = _median_ms(lambda: estimate(model, cloud, full, sensor_xy=seen_from, mirror=True), repeats)
    rows = []
    print(f"{players} players x {window} frames, {threads} CPU thread(s), median of {repeats}; configs/pipeline/{config}.yaml otherwise")
    print(f"baseline: the network (cpu config, mirror pass, {network_points} points) {net:.1f} ms a batch")
    print(f"{'vertices':>8s} {'basis':>6s} {'refresh':>7s} {'points':>7s} {'iters':>6s} {'ms/batch':>9s} {'ms/frame (stride ' + str(window // 2) + ')':>20s} {'x network':>10s}")
    for nv in vertices:
        fb = F.fit_body(body, nv or base.vertices)
        with torch.no_grad():  # the mean body's front, as a sensor on -x sees it
            v, nrm = F.pose_vertices(fb, R[:1, :1], betas[:1], pelvis[:1, :1])
        front = torch.nonzero(nrm[0, 0, :, 0] < -0.3)[:, 0]
        for n in points:
            pick = front[torch.linspace(0, len(front) - 1, n).long()]
            pts = v[0, 0, pick].expand(players, window, n, 3)
            mask = torch.ones(players, window, n, dtype=torch.bool)
            at = torch.tensor([-20.0, 0.0]).expand(players, window, n, 2)
            for nb, nr, k in itertools.product(basis, refresh, iterations):
                cfg = dataclasses.replace(base, iterations=k, basis=nb or base.basis, vertices=nv or base.vertices,
                                          refresh=nr or base.refresh)
                ms = _median_ms(lambda: F.fit(fb, R, betas, pelvis, pts, mask, at, cfg), repeats)
                rows.append({"vertices": cfg.vertices, "basis": cfg.basis, "refresh": cfg.refresh, "points": n, "iterations": k,
                             "ms_batch": ms, "ms_frame": ms / (window // 2), "network_ms_batch": net})
                print(f"{cfg.vertices:8d} {cfg.basis:6d} {cfg.refresh:7d} {n:7d} {k:6d} {ms:9.1f} {ms / (window // 2):20.1f} {ms / net:10.2f}")
    return rows
