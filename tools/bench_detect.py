"""Speed and accuracy of sportcap.detect on a simulated session, against its ground truth.

    python tools/bench_detect.py                                   # 22 players, open play, 6 s (simulated first)
    python tools/bench_detect.py --scenario corner --players 12 --compare-split
    python tools/bench_detect.py --session out/sim                 # an existing `sportcap simulate` folder
    python tools/bench_detect.py --predicted 0.15                  # feed truth + 0.15 m noise as tracker predictions
    python tools/bench_detect.py --session DIR --compare-mask      # also without the flicker mask, same frames
    python tools/bench_detect.py --blob 10000                      # cost on a vegetated slope of 10,000 moving points

Prints the median (and 90th percentile) milliseconds per stage per frame, points per stage, the
point-level recall (player points kept as moving) and background share of the moving points,
and detection recall / precision (Hungarian matching to the pelvis within 1 m, each detection
against the truth at its mean point time) over the frames after the warm-up, the recall also by
how crowded each player was (alone, one other within a metre, two or more: a heap).

--blob N: the clustering and rejection stages (find_players, one thread) on synthetic frames of a
vegetated slope beside the pitch that the background model keeps as moving (bushes 0.4-1.6 m high
on ground rising 1.5 m, seen by two sensors, N points, a new random patch each frame), against the
same frames without the head-peak split in the same run: median and 90th percentile ms a frame,
and the split's candidate head pairs evaluated a frame.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from sportcap.detect import Detector, DetectorConfig  # noqa: E402
from sportcap.detect.detector import score_frame, truth_at  # noqa: E402
from sportcap.ingest import frames  # noqa: E402
from sportcap.sim.scenarios import SCENARIOS  # noqa: E402
from sportcap.venue import load_venue  # noqa: E402


def run(session: Path, configs: dict[str, DetectorConfig], warmup: int, predicted_noise: float | None, venue: str):
    """Per config name: stage ms per frame, counts per frame, detection scores, point counts."""
    gt = np.load(session / "gt.npz")
    pel, stamps = gt["joints"][:, :, 0, :2].astype(np.float64), gt["timestamps_ns"]
    v = load_venue(venue)
    dets = {k: Detector(v, c) for k, c in configs.items()}
    res = {k: {"ms": [], "stats": [], "score": np.zeros(3, int), "err": [], "pts": np.zeros(3, int),
               "crowd": np.zeros((len(CROWD), 2), int)} for k in configs}
    rng = np.random.default_rng(0)
    n_sensors = 0
    for f in frames(session / "session.mcap"):
        n_sensors = max(n_sensors, len(f.scans))
        pred = None
        if predicted_noise is not None:
            # what a tracker would predict: the truth near the frame's mean point time, with noise
            t = int(np.median(np.concatenate([s.time_ns for s in f.scans]))) if f.scans else f.stamp_ns
            pred = truth_at(pel, stamps, np.array([t]))[0]
            pred = pred[np.isfinite(pred).all(1)] + rng.normal(0, predicted_noise, (np.isfinite(pred).all(1).sum(), 2))
        outs = {k: d.detect(f, pred) for k, d in dets.items()}
        if f.index < warmup or len(f.scans) < n_sensors:  # the log's last frame lacks sweeps
            continue
        lab = np.concatenate([s.labels[:, 0] for s in f.scans]) if f.scans[0].labels is not None else None
        for k, out in outs.items():
            r = res[k]
            r["ms"].append(out.stats["ms"])
            r["stats"].append(out.stats)
            sc = score_frame(out, pel, stamps)
            r["score"] += sc[:3]
            r["crowd"] += crowding(sc, truth_at(pel, stamps, np.array([f.observed_ns]))[0])
            r["err"].extend(sc.error.tolist())
            if lab is not None:
                ml = lab[out.moving_index]
                r["pts"] += [(ml >= 0).sum(), (lab >= 0).sum(), (ml < 0).sum()]
    return res


CROWD = ("alone", "one other within 1 m", "two or more within 1 m")


def crowding(sc, where: np.ndarray) -> np.ndarray:
    """(len(CROWD), 2) players present and matched, by how many others stand within a metre of
    each; where: (P, 2) their positions."""
    out = np.zeros((len(CROWD), 2), int)
    xy = where[sc.present]
    others = (np.linalg.norm(xy[:, None] - xy[None], axis=-1) < 1.0).sum(1) - 1
    level = np.minimum(others, len(CROWD) - 1)
    np.add.at(out, (level, 0), 1)
    np.add.at(out, (level[sc.matched[sc.present]], 1), 1)
    return out


def vegetation(rng, n_points: int, length_m: float = 24.0, depth_m: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) points of a vegetated slope and (N,) the sensor (0 or 1) that saw each: bushes of
    0.3-1.2 m radius and 0.4-1.6 m height packed over a length_m x depth_m patch whose ground
    rises 1.5 m across it, sampled on their domes with 5 cm of noise."""
    n_bush = int(length_m * depth_m / 1.5)
    centre = rng.uniform([0, 0], [length_m, depth_m], (n_bush, 2))
    radius, height = rng.uniform(0.3, 1.2, n_bush), rng.uniform(0.4, 1.6, n_bush)
    k = rng.integers(n_bush, size=n_points)
    r = radius[k] * np.sqrt(rng.random(n_points))
    a = rng.uniform(0, 2 * np.pi, n_points)
    xy = centre[k] + r[:, None] * np.column_stack([np.cos(a), np.sin(a)])
    ground = 1.5 * xy[:, 1] / depth_m
    z = ground + height[k] * np.sqrt(np.clip(1 - (r / radius[k]) ** 2, 0, 1)) + rng.normal(0, 0.05, n_points)
    return np.column_stack([xy + [-length_m / 2, 36.0], z]).astype(np.float32), rng.integers(2, size=n_points)


def bench_blob(n_points: int, frames: int = 30) -> None:
    """find_players on `frames` vegetation frames of n_points, with and without the head-peak split."""
    import time

    import torch

    from sportcap.detect.detector import find_players

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    patches = [vegetation(rng, n_points) for _ in range(frames)]
    configs = {"default": DetectorConfig(), "no head-peak split": DetectorConfig(peak_split=False)}
    print(f"vegetated slope, {n_points} moving points a frame, {frames} frames, {os.cpu_count()} CPUs")
    print("wall: elapsed ms; cpu: this thread's CPU ms (what other processes on the machine do not inflate)")
    print(f"{'config':>20s} {'wall median':>12s} {'wall p90':>9s} {'cpu median':>11s} {'cpu p90':>8s} {'split pairs':>12s} "
          f"{'detections':>11s}")
    for name, cfg in configs.items():
        wall, cpu, pairs, dets = [], [], [], []
        for pts, sensor in patches:
            counts: dict = {}
            t, c = time.perf_counter(), time.thread_time()
            found = find_players(pts, cfg, sensor, counts=counts)
            wall.append((time.perf_counter() - t) * 1e3)
            cpu.append((time.thread_time() - c) * 1e3)
            pairs.append(counts.get("split_pairs", 0))
            dets.append(len(found.detections))
        print(f"{name:>20s} {np.median(wall):12.1f} {np.percentile(wall, 90):9.1f} {np.median(cpu):11.1f} "
              f"{np.percentile(cpu, 90):8.1f} {np.median(pairs):12.0f} {np.median(dets):11.0f}")


def report(name: str, r: dict) -> None:
    ms = r["ms"]
    print(f"\n== {name}: {len(ms)} frames after warm-up")
    stages = list(ms[0])
    print("stage        median ms   p90 ms")
    for s in stages:
        v = np.array([m[s] for m in ms])
        print(f"{s:<12} {np.median(v):9.2f} {np.percentile(v, 90):8.2f}")
    tot = np.array([sum(m.values()) for m in ms])
    print(f"{'total':<12} {np.median(tot):9.2f} {np.percentile(tot, 90):8.2f}")
    keys = ("points_in", "cropped", "ground", "background", "moving", "clusters", "rejected", "detections")
    print("per frame (median): " + ", ".join(f"{k} {np.median([s[k] for s in r['stats']]):.0f}" for k in keys))
    kept, player, bg = r["pts"]
    if player:
        print(f"point recall {kept / player:.4f} (player points kept as moving); "
              f"background share of moving points {bg / max(kept + bg, 1):.4f}")
    tp, fp, fn = r["score"]
    err = np.array(r["err"])
    print(f"detections: recall {tp / max(tp + fn, 1):.4f}, precision {tp / max(tp + fp, 1):.4f} "
          f"(tp {tp}, fp {fp}, fn {fn}); position error median {np.median(err):.3f} m, "
          f"p95 {np.percentile(err, 95):.3f} m")
    print("detection recall by crowding: " + "; ".join(
        f"{what} {hit / max(n, 1):.4f} ({n} player-frames)" for what, (n, hit) in zip(CROWD, r["crowd"])))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--session", type=Path, help="a `sportcap simulate` output folder (default: simulate one)")
    ap.add_argument("--players", type=int, default=22)
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--scenario", default="open", choices=SCENARIOS)
    ap.add_argument("--sensors", default="football-4x-os1-128")
    ap.add_argument("--venue", default="football")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--warmup", type=int, default=10, help="frames skipped while the background is learned")
    ap.add_argument("--compare-split", action="store_true", help="also run without the head-peak split")
    ap.add_argument("--compare-mask", action="store_true", help="also run without the background's flicker mask")
    ap.add_argument("--predicted", type=float, help="pass the truth plus this noise (m) as tracker predictions")
    ap.add_argument("--blob", type=int, metavar="N", help="only time a vegetated slope of N moving points (see above)")
    a = ap.parse_args(argv)
    if a.blob:
        bench_blob(a.blob)
        return 0
    configs = {"default": DetectorConfig()}
    if a.compare_split:
        configs["no head-peak split"] = DetectorConfig(peak_split=False)
    if a.compare_mask:
        configs["no flicker mask"] = DetectorConfig(background_flicker_max=1e9)
    with tempfile.TemporaryDirectory() as tmp:
        session = a.session
        if session is None:
            from sportcap.sim.session import SimConfig, simulate

            session = Path(tmp)
            cfg = SimConfig(venue=a.venue, sensors=a.sensors, players=a.players, duration_s=a.duration, seed=a.seed,
                            scenario=a.scenario)
            print(f"simulating {cfg} ...")
            simulate(cfg, session, progress=False)
        print(f"session {session}, {os.cpu_count()} CPUs")
        for name, r in run(session, configs, a.warmup, a.predicted, a.venue).items():
            report(name, r)
    return 0


if __name__ == "__main__":
    sys.exit(main())
