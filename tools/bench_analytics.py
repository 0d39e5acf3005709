"""How long the analytics take for a 90-minute match's tracks, on one core.

    python tools/bench_analytics.py [--minutes 90] [--players 22] [--repeats 3]

Writes a synthetic result folder (tracks.csv: 22 players at 10 Hz, 54,000 frames; a kick-off
formation, then smooth random running with 5 cm of noise; no bodies) under a temporary folder,
then times `sportcap.analytics.pipeline.compute` (reading tracks.csv and every metric, teams and
team shape) and `sportcap.analytics.run` (that and writing players.csv, team.csv and
report.html), each `--repeats` times, and prints the medians. Beside them, the convex hulls of
every team-frame by `sportcap.analytics.shape.hull_area` against scipy.spatial.ConvexHull called
per team-frame (timed on a sample and scaled), in the same process.
"""

from __future__ import annotations

import argparse
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # one core, before numpy loads
    os.environ.setdefault(_v, "1")

import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from sportcap.analytics import run
from sportcap.analytics.pipeline import compute
from sportcap.analytics.shape import hull_area
from sportcap.export.tables import TRACKS_CSV_COLUMNS


def synthetic_match(folder: Path, minutes: float, players: int, seed: int = 0) -> int:
    """tracks.csv and summary.json of a synthetic match in folder; returns the number of rows."""
    rng = np.random.default_rng(seed)
    T = int(minutes * 60 * 10)
    t = np.arange(T) * 0.1
    frames, ids, xy = [], [], []
    for p in range(players):
        side = -1 if p < players // 2 else 1
        start = np.array([side * rng.uniform(3, 45), rng.uniform(-30, 30)])
        moving = np.clip(t - 2.0, 0, None)
        path = start + np.zeros((T, 2))
        for f, a in zip(rng.uniform(0.005, 0.08, 6), rng.uniform(2, 12, 6)):  # smooth running about the pitch
            path += (
                a
                * np.stack(
                    [
                        np.sin(f * 2 * np.pi * moving + rng.uniform(0, 6)),
                        np.cos(f * 2 * np.pi * moving + rng.uniform(0, 6)),
                    ],
                    1,
                )
                * (moving > 0)[:, None]
            )
        path = np.clip(path, [-52, -33.5], [52, 33.5]) + rng.normal(0, 0.05, (T, 2))
        frames.append(np.arange(T))
        ids.append(np.full(T, p + 1))
        xy.append(path)
    frames, ids, xy = np.concatenate(frames), np.concatenate(ids), np.concatenate(xy)
    order = np.lexsort((ids, frames))
    n = len(order)
    df = pd.DataFrame(
        {
            "frame": frames[order],
            "timestamp_ns": frames[order].astype(np.int64) * 100_000_000,
            "track_id": ids[order],
            "x": xy[order, 0],
            "y": xy[order, 1],
            "z": 1.8,
            "vx": 0.0,
            "vy": 0.0,
            "length": 0.5,
            "width": 0.4,
            "height": 1.8,
            "n_points": 40,
            "confidence": 1.0,
        }
    )
    df[list(TRACKS_CSV_COLUMNS)].to_csv(folder / "tracks.csv", index=False, float_format="%.4f")
    (folder / "summary.json").write_text(json.dumps({"venue": "football", "first_stamp_ns": 0, "log": "synthetic"}))
    return n


def timed(fn, repeats: int) -> tuple[float, float]:
    """Median wall-clock and CPU seconds of fn() over repeats (the CPU time is the process's own:
    on a shared machine the wall clock also counts the time other programs hold the core)."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=90.0, help="match length (default 90: 54,000 frames at 10 Hz)")
    p.add_argument("--players", type=int, default=22, help="tracks (default 22)")
    p.add_argument("--repeats", type=int, default=3, help="timed runs of each, the median printed (default 3)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        rows = synthetic_match(folder, args.minutes, args.players)
        print(f"synthetic match: {args.minutes:g} min, {args.players} tracks, {rows} rows of tracks.csv")
        t_compute = timed(lambda: compute(folder), args.repeats)
        t_run = timed(lambda: run(folder), args.repeats)
        a = compute(folder)
    team_frames = len(a.team)
    pts = np.random.default_rng(1).normal(size=(team_frames, 11, 2)) * 10
    t_ours = timed(lambda: hull_area(pts), args.repeats)[1]
    from scipy.spatial import ConvexHull

    sample = min(2000, team_frames)
    c0 = time.process_time()
    for q in pts[:sample]:
        ConvexHull(q).volume  # noqa: B018
    t_qhull = (time.process_time() - c0) / sample * team_frames
    for what, (wall, cpu) in (
        ("compute (read tracks.csv, kinematics, physical metrics, teams, team shape)", t_compute),
        ("run (compute, then write players.csv, team.csv, report.html)", t_run),
    ):
        print(f"{what}: median {cpu:.2f} s CPU ({wall:.2f} s wall) of {args.repeats}")
    print(
        f"convex hulls of {team_frames} team-frames (CPU): hull_area {t_ours:.3f} s, scipy ConvexHull per frame "
        f"{t_qhull:.2f} s (from {sample}), {t_qhull / t_ours:.0f}x"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
