"""How the smoothing over time (sportcap.sparkle.smooth) changes a run's bodies, without running the
pipeline again: the run's bodies.npz streamed through the real Smoother at each weight and scored
as eval-pose scores them.

    python tools/smooth_study.py --gt S/gt.npz --pred R [--weights 0.1 0.25 0.5 1] [--period 8]

R must be a run without the smoothing (`pose: {seam_weight: 0}`). Prints, within 30 m of a sensor:
- J Err(L) / (G), Ang Err and Accel Err(L) as run, then smoothed at each weight;
- J Err(L) and Accel Err(L) by a frame's place in its window (frame % period; at stride = period
  the seam is between places period - 1 and 0), as run and at the first weight;
- the seams where a joint turns more than 150 degrees from its rotation just before the seam
  within the smoothed frames (where rotation vectors would wrap without unwrapping).
The frames carry only what the Smoother reads (bodies, skeletons, track ids), so this reproduces
the pipeline's smoothed scores as long as bodies.npz keeps every track's row each frame.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from sportcap.body.model import load_body_model
from sportcap.evaluate import pose as P
from sportcap.export.bodies import read_bodies
from sportcap.records import Bodies, FrameResult
from sportcap.sparkle.smooth import Smoother

FIELDS = ("sparkle_joints", "anchors", "global_orient", "body_pose", "betas", "transl", "joint_confidence")


def frames(pred: dict) -> list[FrameResult]:
    """bodies.npz arrays (K tracks x T frames) as the T FrameResults Capture would emit (every track a row)."""
    K, T = pred["transl"].shape[:2]
    z = np.zeros((K, 3))
    out = []
    for t in range(T):
        b = Bodies(**{n: pred[n] if n == "betas" else pred[n][:, t] for n in FIELDS})
        out.append(FrameResult(frame=t, stamp_ns=int(pred["timestamps_ns"][t]), moving_points=np.zeros((0, 3), np.float32),
                               point_track=np.zeros(0, np.int32), track_ids=pred["track_ids"].astype(np.int64), position=z,
                               velocity=z[:, :2], size=z, n_points=np.zeros(K, int), confidence=np.zeros(K),
                               skeletons=pred["joints"][:, t], bodies=b))
    return out


def smoothed(pred: dict, period: int, weight: float, body) -> dict:
    """pred with its bodies streamed through Smoother(period, weight)."""
    s = Smoother(period, weight, body)
    out = [g for f in frames(pred) for g in s.push(f)] + s.flush()
    new = dict(pred)
    for n in ("global_orient", "body_pose", "transl"):
        new[n] = np.stack([getattr(f.bodies, n) for f in out], 1)
    new["joints"] = np.stack([f.skeletons for f in out], 1)
    return new


def per_frame_errors(gt: dict, pred: dict, sensors: np.ndarray, body) -> tuple[dict, np.ndarray, np.ndarray]:
    """eval-pose's per player-frame errors of the matched tracks, their frames and distances."""
    i, w, inside = P.interpolation(gt["timestamps_ns"].astype(np.int64), pred["timestamps_ns"].astype(np.int64))
    with torch.no_grad():
        rest = body.rest_joints(torch.as_tensor(np.nan_to_num(gt["betas"]), dtype=torch.float32))[:, 0].numpy()
    gt_transl = P.lerp(gt["transl"].astype(np.float64), i, w)
    gt_transl[:, ~inside] = np.nan
    gt_pelvis = rest[:, None] + gt_transl
    match, scored = P.match_tracks(pred["joints"][:, :, 0].astype(np.float64), gt_pelvis, 1.0)
    pairs = [(k, p, t) for k, p in match.items() for t in np.flatnonzero(
        scored[k] & np.isfinite(pred["joints"][k]).all((1, 2)) & np.isfinite(pred["body_pose"][k]).all(1) & np.isfinite(gt_pelvis[p]).all(1))]
    k, p, t = (np.array(x, np.int64) for x in zip(*pairs))
    dist = np.linalg.norm(gt_pelvis[p, t][:, None] - sensors[None], axis=-1).min(1)
    return P._errors(body, gt, pred, k, p, t, i, w), t, dist


def wrapping_seams(pred: dict, period: int, half: int) -> tuple[int, int]:
    """(seams of tracks with a body in all of the span's frames, those with a joint > 150 deg from its
    rotation in the frame before the seam)."""
    rot = np.concatenate([pred["global_orient"], pred["body_pose"]], -1)
    K, T = rot.shape[:2]
    n = wrapped = 0
    for k in range(K):
        for s in range(period, T - half - 1, period):
            seg = rot[k, s - half - 2:s + half + 2].reshape(-1, 24, 3)
            if not np.isfinite(seg).all():
                continue
            R = Rotation.from_rotvec(seg.reshape(-1, 3)).as_matrix().reshape(len(seg), 24, 3, 3)
            rel = np.einsum("jba,fjbc->fjac", R[half + 1], R)
            n += 1
            wrapped += bool((np.linalg.norm(Rotation.from_matrix(rel.reshape(-1, 3, 3)).as_rotvec(), axis=-1) > np.radians(150)).any())
    return n, wrapped


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gt", required=True, help="the session's gt.npz")
    ap.add_argument("--pred", required=True, help="a run directory (its bodies.npz), processed with pose.seam_weight: 0")
    ap.add_argument("--weights", type=float, nargs="+", default=[0.1, 0.25, 0.5, 1.0])
    ap.add_argument("--period", type=int, default=8, help="frames between seams: the checkpoint's window (default 8)")
    a = ap.parse_args(argv)
    body = load_body_model()
    gt, pred = P.read_ground_truth(a.gt), read_bodies(f"{a.pred}/bodies.npz")
    sensors = P.sensor_positions(a.gt)
    cols = ("j_err_l", "j_err_g", "ang_err", "accel_err_l")
    print(f"{'run':>16s}  " + "  ".join(f"{P._NAMES[c]:>18s}" for c in cols) + f"   (within {P.HEADLINE_M:g} m)")
    by_place = {}
    for name, w in [("as run", None)] + [(f"weight {w:g}", w) for w in a.weights]:
        p = pred if w is None else smoothed(pred, a.period, w, body)
        e, t, dist = per_frame_errors(gt, p, sensors, body)
        s = P._summary(e, dist < P.HEADLINE_M)
        print(f"{name:>16s}  " + "  ".join(f"{s[c]:18.2f}" for c in cols))
        if w is None or w == a.weights[0]:
            by_place[name] = [P._summary(e, (t % a.period == ph) & (dist < P.HEADLINE_M)) for ph in range(a.period)]
    for name, rows in by_place.items():
        for c in ("j_err_l", "accel_err_l"):
            print(f"by place in the window, {name}, {P._NAMES[c]}: " + " ".join(f"{r[c]:.1f}" for r in rows))
    n, wrapped = wrapping_seams(pred, a.period, Smoother(a.period, 1.0, body).half)
    print(f"seams with a joint more than 150 deg from its rotation before the seam: {wrapped} of {n} ({100 * wrapped / max(n, 1):.1f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
