"""Frames per second of sportcap.track: `Tracker.update`, `Tracker.predict` and the naive baseline.

    python tools/bench_tracker.py                       # 25 players, 300 frames, 5 repeats
    python tools/bench_tracker.py --players 50 --frames 600 --repeats 7

Players move smoothly at 0-9 m/s on a football pitch at 10 Hz; detections carry 0.1 m noise,
3% misses and a few false positives, so every association pass and the life cycle do real work.
Each repeat runs a fresh tracker over the whole sequence; the median repeat is reported. The
baseline's DBSCAN clustering is timed on synthetic point clouds of the same players.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from sportcap.records import Detections
from sportcap.track import Tracker  # noqa: E402
from sportcap.track.baseline import BaselineTracker, dbscan_detections  # noqa: E402

STEP_NS = 100_000_000


def scene(players: int, frames: int, seed: int = 0) -> tuple[np.ndarray, list[Detections]]:
    """(frames, players, 2) smooth paths and their per-frame noisy Detections."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform([-45, -28], [45, 28], (players, 2))
    vel = np.zeros((players, 2))
    truth, dets = np.zeros((frames, players, 2)), []
    for k in range(frames):
        vel = 0.95 * vel + rng.normal(0, 0.45, (players, 2))  # an OU velocity: bounded, smooth
        vel *= np.minimum(1.0, 9.0 / np.maximum(np.linalg.norm(vel, axis=1, keepdims=True), 1e-9))
        pos = np.clip(pos + 0.1 * vel, [-52, -34], [52, 34])
        truth[k] = pos
        keep = rng.random(players) >= 0.03
        fp = rng.poisson(0.5)
        xy = np.vstack([pos[keep] + rng.normal(0, 0.1, (keep.sum(), 2)), rng.uniform([-50, -32], [50, 32], (fp, 2))])
        d = len(xy)
        dets.append(Detections(k * STEP_NS, np.column_stack([xy, np.full(d, 1.8)]), np.tile([0.5, 0.4, 1.8], (d, 1)),
                               rng.integers(20, 200, d), rng.uniform(0.3, 1.0, d)))
    return truth, dets


def player_points(truth_xy: np.ndarray, per_player: int, rng: np.random.Generator) -> np.ndarray:
    """(P * per_player, 3) points on upright 0.25 m-radius cylinders at (P, 2) positions."""
    r = 0.25 * np.sqrt(rng.random((len(truth_xy), per_player)))
    a = rng.uniform(0, 2 * np.pi, (len(truth_xy), per_player))
    z = rng.uniform(0.0, 1.8, (len(truth_xy), per_player))
    xyz = np.stack([truth_xy[:, None, 0] + r * np.cos(a), truth_xy[:, None, 1] + r * np.sin(a), z], -1)
    return xyz.reshape(-1, 3)


def frames_per_second(step, inputs, repeats: int) -> tuple[float, float, float]:
    """(median, min, max) frames/s of calling a fresh step() over inputs, over repeats."""
    rates = []
    for _ in range(repeats):
        fn = step()
        t0 = time.perf_counter()
        for x in inputs:
            fn(x)
        rates.append(len(inputs) / (time.perf_counter() - t0))
    return float(np.median(rates)), float(min(rates)), float(max(rates))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--players", type=int, default=25)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--points-per-player", type=int, default=128, help="for the DBSCAN timing")
    a = ap.parse_args(argv)

    truth, dets = scene(a.players, a.frames)
    print(f"{a.players} players, {a.frames} frames at 10 Hz, median of {a.repeats} repeats")

    def tracker_with_predict():
        t = Tracker()
        return lambda d: (t.predict(d.stamp_ns), t.update(d))

    rows = [
        ("Tracker.update", frames_per_second(lambda: Tracker().update, dets, a.repeats)),
        ("Tracker.predict + update", frames_per_second(tracker_with_predict, dets, a.repeats)),
        ("BaselineTracker.update", frames_per_second(lambda: BaselineTracker().update, dets, a.repeats)),
    ]
    rng = np.random.default_rng(1)
    clouds = [player_points(truth[k], a.points_per_player, rng) for k in range(0, a.frames, max(1, a.frames // 30))]
    rows.append((f"dbscan_detections ({a.players * a.points_per_player} points)",
                 frames_per_second(lambda: lambda p: dbscan_detections(p, 0), clouds, a.repeats)))
    for name, (med, lo, hi) in rows:
        print(f"  {name:<40} {med:9.0f} frames/s  ({1e3 / med:6.2f} ms/frame; repeats {lo:.0f}-{hi:.0f})")


if __name__ == "__main__":
    main()
