"""Speed and accuracy of sportcap.detect on a simulated session, against its ground truth.

    python tools/bench_detect.py                                   # 22 players, open play, 6 s (simulated first)
    python tools/bench_detect.py --scenario corner --players 12 --compare-split
    python tools/bench_detect.py --session out/sim                 # an existing `sportcap simulate` folder
    python tools/bench_detect.py --predicted 0.15                  # feed truth + 0.15 m noise as tracker predictions

Prints the median (and 90th percentile) milliseconds per stage per frame, points per stage, the
point-level recall (player points kept as moving) and background share of the moving points,
and detection recall / precision (Hungarian matching to the pelvis within 1 m, each detection
against the truth at its mean point time) over the frames after the warm-up.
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
from sportcap.venue import load_venue  # noqa: E402


def run(session: Path, configs: dict[str, DetectorConfig], warmup: int, predicted_noise: float | None, venue: str):
    """Per config name: stage ms per frame, counts per frame, detection scores, point counts."""
    gt = np.load(session / "gt.npz")
    pel, stamps = gt["joints"][:, :, 0, :2].astype(np.float64), gt["timestamps_ns"]
    v = load_venue(venue)
    dets = {k: Detector(v, c) for k, c in configs.items()}
    res = {k: {"ms": [], "stats": [], "score": np.zeros(3, int), "err": [], "pts": np.zeros(3, int)} for k in configs}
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
            r["err"].extend(sc.error.tolist())
            if lab is not None:
                ml = lab[out.moving_index]
                r["pts"] += [(ml >= 0).sum(), (lab >= 0).sum(), (ml < 0).sum()]
    return res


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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--session", type=Path, help="a `sportcap simulate` output folder (default: simulate one)")
    ap.add_argument("--players", type=int, default=22)
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--scenario", default="open", choices=("open", "corner", "basketball"))
    ap.add_argument("--sensors", default="football-4x-os1-128")
    ap.add_argument("--venue", default="football")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--warmup", type=int, default=10, help="frames skipped while the background is learned")
    ap.add_argument("--compare-split", action="store_true", help="also run without the head-peak split")
    ap.add_argument("--predicted", type=float, help="pass the truth plus this noise (m) as tracker predictions")
    a = ap.parse_args(argv)
    configs = {"default": DetectorConfig()}
    if a.compare_split:
        configs["no head-peak split"] = DetectorConfig(peak_split=False)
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
