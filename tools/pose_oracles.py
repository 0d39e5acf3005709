"""Which part of the captured bodies limits the score: eval-pose's scores with one captured part at
a time replaced by the ground truth's.

    python tools/pose_oracles.py --gt S/gt.npz --pred R [--json]

Rows (each replaces only that part, in the frames where the track has a body):
- as captured;
- true shape: the matched player's betas;
- true heading: the captured body turned about the vertical to face where the player faces (its
  lean and every local rotation kept);
- true global orientation; true local rotations (body_pose); all true rotations (both);
- all true rotations and shape: only the translation is captured;
- true pelvis: transl moved so that the captured body's pelvis lies on the true one.

The truth is taken at each captured frame's stamp, as eval-pose interpolates it (rotations by
slerp per joint, positions linearly), from the player eval-pose matched the track to. With the
true rotations and shape on the true pelvis a body scores 0 (tests/test_eval_pose.py), so each
row's gain over "as captured" is what that part costs; the parts interact (a spine rotation can
make up for a pelvis tilt), so the gains do not add up.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from sportcap.body.model import load_body_model
from sportcap.evaluate.pose import (
    HEADLINE_M,
    evaluate_pose,
    interpolation,
    lerp,
    read_ground_truth,
    sensor_positions,
    slerp_rotvecs,
)
from sportcap.export.bodies import read_bodies

ROWS = ("as captured", "true shape", "true heading", "true global orientation", "true local rotations", "all true rotations",
        "all true rotations and shape", "true pelvis")
COLUMNS = (("j_err_l", "J Err(L) mm"), ("j_err_g", "J Err(G) mm"), ("v_err_l", "V Err(L) mm"), ("ang_err", "Ang Err deg"),
           ("heading_err", "heading err deg"))


def face_like(aa: np.ndarray, aa_true: np.ndarray) -> np.ndarray:
    """N x 3 root rotations turned about the vertical (z) so that each faces (its body z axis on the
    ground plane, as eval-pose's heading) where the matching one of aa_true faces -> N x 3."""
    yaw = lambda a: np.arctan2(*Rotation.from_rotvec(a).apply([0.0, 0.0, 1.0])[:, 1::-1].T)  # noqa: E731
    turn = Rotation.from_rotvec(np.outer(yaw(aa_true) - yaw(aa), [0.0, 0.0, 1.0]))
    return (turn * Rotation.from_rotvec(aa)).as_rotvec()


def oracle_bodies(gt: dict, pred: dict, matches: dict[int, int], body) -> dict[str, dict]:
    """The prediction under each row of ROWS: bodies.npz arrays with the matched players' truth
    in place of the row's part. matches: track id -> player id (eval-pose's)."""
    i, w, _ = interpolation(gt["timestamps_ns"].astype(np.int64), pred["timestamps_ns"].astype(np.int64))
    i1 = np.minimum(i + 1, len(gt["timestamps_ns"]) - 1)
    at = lambda aa: slerp_rotvecs(aa[:, i], aa[:, i1], w[None])  # noqa: E731  P x T x 3R at the captured stamps
    orient, pose = at(np.nan_to_num(gt["global_orient"].astype(np.float64))), at(np.nan_to_num(gt["body_pose"].astype(np.float64)))
    transl = lerp(gt["transl"].astype(np.float64), i, w)  # P Tp 3
    players = {int(p): n for n, p in enumerate(gt["player_ids"])} if "player_ids" in gt else {n + 1: n for n in range(len(gt["betas"]))}
    with torch.no_grad():
        pelvis_of = lambda b: body.rest_joints(torch.as_tensor(np.nan_to_num(b), dtype=torch.float32))[:, 0].double().numpy()  # noqa: E731
        gt_rest, pred_rest = pelvis_of(gt["betas"]), pelvis_of(pred["betas"])
    out = {}
    for row in ROWS:
        q = {k: np.array(v, copy=True) for k, v in pred.items()}
        for k, tid in enumerate(pred["track_ids"]):
            if int(tid) not in matches:
                continue
            p = players[matches[int(tid)]]
            has = np.isfinite(pred["global_orient"][k]).all(1)
            if row in ("true shape", "all true rotations and shape"):
                q["betas"][k] = gt["betas"][p]
                # the captured pelvis stays where it was: only the body's proportions change
                q["transl"][k, has] += pred_rest[k] - gt_rest[p]
            if row in ("true global orientation", "all true rotations", "all true rotations and shape"):
                q["global_orient"][k, has] = orient[p, has]
            if row in ("true local rotations", "all true rotations", "all true rotations and shape"):
                q["body_pose"][k, has] = pose[p, has]
            if row == "true heading":
                q["global_orient"][k, has] = face_like(pred["global_orient"][k, has], orient[p, has])
            if row == "true pelvis":
                q["transl"][k, has] = transl[p, has] + gt_rest[p] - pred_rest[k]
        out[row] = q
    return out


def score(gt_path: str, pred_path: str) -> dict[str, dict]:
    """eval-pose's scores (all player-frames and within 30 m) of each row of ROWS."""
    gt, pred = read_ground_truth(gt_path), read_bodies(pred_path)
    sensors, body = sensor_positions(gt_path), load_body_model()
    captured = evaluate_pose(gt, pred, sensors, body_model=body)
    matches = {int(t): p for t, p in captured["matches"].items()}
    key = f"within_{HEADLINE_M:g}m"
    rows = {}
    for row, q in oracle_bodies(gt, pred, matches, body).items():
        s = captured if row == "as captured" else evaluate_pose(gt, q, sensors, body_model=body)
        rows[row] = {"all": s["all"], key: s[key]}
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--gt", required=True, help="ground truth gt.npz (sensor positions beside it, as for eval-pose)")
    p.add_argument("--pred", required=True, help="result folder of `sportcap process` (or its bodies.npz)")
    p.add_argument("--json", action="store_true", help="print the rows as one JSON object")
    args = p.parse_args(argv)
    pred = str(Path(args.pred) / "bodies.npz") if Path(args.pred).is_dir() else args.pred
    torch.set_num_threads(1)
    try:
        rows = score(args.gt, pred)
    except ValueError as e:  # eval-pose's and bodies.npz's format errors name the file
        print(f"pose_oracles: {e}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(rows))
        return 0
    key = f"within_{HEADLINE_M:g}m"
    print(f"| within {HEADLINE_M:g} m of a sensor (n = {rows['as captured'][key]['n']}) | " + " | ".join(n for _, n in COLUMNS) + " |")
    print("|---" * (len(COLUMNS) + 1) + "|")
    for row, s in rows.items():
        print(f"| {row} | " + " | ".join(f"{s[key][m]:.1f}" for m, _ in COLUMNS) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
