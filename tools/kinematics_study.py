"""Which filter turns tracks into speeds best: every candidate of sportcap.analytics.kinematics
on simulated sessions, scored against the simulator's ground truth.

For each session folder (gt.npz of `sportcap simulate` and a result folder of `sportcap process`
inside it) the tracks are stitched per player as `sportcap eval --physical` does, and for each
candidate filter this prints, over all sessions' matched player-frames:

- speed RMSE against the true speed: central differences of the true pelvis at the ground
  truth's frames (no filter; the pelvis's sway within a stride stays in it, a floor no filter
  of the tracks goes below);
- speed RMSE, mean |distance error| % and mean |top-speed error| against the same filter run
  on the true pelvis (what `sportcap eval --physical` reports for the configured filter).

    python tools/kinematics_study.py /tmp/s400 /tmp/s404 [--result res]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from sportcap.analytics.config import KinematicsConfig, PhysicalConfig
from sportcap.analytics.physical import physical_metrics
from sportcap.atomic import read_npz
from sportcap.errors import InputError
from sportcap.evaluate.physical import sample_speed, stitch

CANDIDATES = (
    [("raw", {}), ("tracker", {})]
    + [(f"savgol {w:g} s / 2", {"window_s": w, "polyorder": 2}) for w in (0.5, 0.7, 0.9, 1.1, 1.5)]
    + [(f"savgol {w:g} s / 3", {"window_s": w, "polyorder": 3}) for w in (0.9, 1.1, 1.5)]
    + [(f"rts {a:g} m/s2", {"accel_sigma_mps2": a, "pos_sigma_m": 0.1}) for a in (2.0, 3.0, 5.0)]
)


def true_speed(gt_path: Path, st) -> np.ndarray:
    """(P, T) the true pelvis's ground speed by central differences at the ground truth's own
    frames, at the stitched frames (NaN off them)."""
    gt = read_npz(gt_path, InputError, "ground-truth file")
    pelvis = gt["joints"][:, :, 0, :2].astype(np.float64)
    t = gt["timestamps_ns"] * 1e-9
    v = np.gradient(pelvis, t, axis=1)
    speed = np.linalg.norm(v, axis=-1)[st.players][:, st.g_idx]
    return np.where(st.on, speed, np.nan)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("sessions", nargs="+", type=Path, help="session folders (gt.npz and a result folder inside)")
    p.add_argument("--result", default="res", help="the result folder's name inside each session (default res)")
    args = p.parse_args(argv)
    stitched = [(s, stitch(s / "gt.npz", s / args.result)) for s in args.sessions]
    truths = [true_speed(s / "gt.npz", st) for s, st in stitched]
    phys = PhysicalConfig()
    print(f"{len(stitched)} sessions, {sum(int(st.on.sum()) for _, st in stitched)} matched player-frames")
    print(f"{'filter':18s} {'RMSE vs true':>12s} {'RMSE vs same':>12s} {'|dist err| %':>12s} {'|top err| m/s':>13s}")
    for name, extra in CANDIDATES:
        cfg = dataclasses.replace(KinematicsConfig(), filter=name.split()[0], **extra)
        e_true, e_same, dist, top = [], [], [], []
        for (_, st), truth in zip(stitched, truths):
            mp, mg = st.motion(st.pred_xy, cfg, st.pred_v), st.motion(st.gt_xy, cfg)
            sp, sg = sample_speed(mp, st.players, st.t), sample_speed(mg, st.players, st.t)
            ok = np.isfinite(sp) & np.isfinite(truth)
            e_true.append((sp - truth)[ok])
            ok = np.isfinite(sp) & np.isfinite(sg)
            e_same.append((sp - sg)[ok])
            pp, pg = physical_metrics(mp, phys), physical_metrics(mg, phys)
            dist.append(100 * np.abs(pp["distance_m"] - pg["distance_m"]) / np.maximum(pg["distance_m"], 1e-9))
            top.append(np.abs(pp["top_speed_mps"] - pg["top_speed_mps"]))
        rms = lambda e: float(np.sqrt(np.mean(np.square(np.concatenate(e)))))
        print(
            f"{name:18s} {rms(e_true):12.4f} {rms(e_same):12.4f} {np.concatenate(dist).mean():12.3f} "
            f"{np.concatenate(top).mean():13.3f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
