"""`sportcap eval-pose`: captured bodies (bodies.npz) against WorldPose-style ground truth (gt.npz).

Time: the ground truth is interpolated to each predicted frame's stamp (positions linearly,
rotations by slerp per joint), since frames are stamped when they were observed, between the
ground truth's samples; both use the log's clock (the simulator's starts at 0). Frames outside
the ground truth's span (beyond half a sample) are not scored.

Matching: each predicted track's pelvis against each player's over the frames both exist; tracks
and players are paired by the Hungarian algorithm on the mean distance (at most `gate_m`), then
each left-over track (a fragment after an identity switch) joins the nearest player whose frames
it extends, scored on the frames no earlier track of that player covers, so a player's frames
count whichever track followed them (a fragment that overlapped its successor for a few frames
was dropped whole before, so which frames were scored depended on the bodies' accuracy).

Per matched player-frame, as in Sparkle and LiveHPS (millimetres, degrees):

- J Err(G): mean joint position error of the SMPL body (the predicted pose, shape and transl
  posed through the body model) in the venue frame; J Err(L): after subtracting each body's own
  pelvis (root-relative MPJPE);
- V Err(G) / V Err(L): the same over the mesh vertices;
- skeleton J Err(G) / (L): the same for `bodies.npz`'s `sparkle_joints` (the network's skeleton
  after the temporal step), which the SMPL body is solved from (`joints` in files from before it);
- Ang Err: mean geodesic angle over the 24 local joint rotations (global orientation included);
- heading: the ground-plane angle between where the body faces and where the player faces, and
  the share of player-frames more than 90 degrees off (% facing flipped: front and back confused);
- Accel Err(L): jitter, as VIBE and TCMR define it, the mean over the joints of the difference
  between the predicted and the true root-relative joints' accelerations (second differences
  over the track's frames t - 1, t, t + 1 at their stamps), in m/s^2 (not per frame squared, so
  logs of other rates compare); a frame scores it only when its track is scored on both
  neighbouring frames. A seam between windows that disagree shows here, not in J Err.

Identity: a track matched to a player may follow another for a while (an identity switch in
contact); those frames are scored against the matched player, as a user of the track would see
them, and broken down apart: "on its player" where the frame's own Hungarian pairing of tracks
and players (pelvis distance, at most `gate_m`) pairs the track with its matched player, "off its
player" elsewhere. The first is body capture's accuracy, the difference the tracker's cost.

Breakdowns: the player's distance to the nearest sensor (pelvis to sensor origin) and occlusion.
Occlusion, from the ground truth only: a sensor's view of a player is blocked when another
player's pelvis lies between them on the ground plane within `OCCLUDER_RADIUS_M` of the sight
line (a body's half width plus a margin); the breakdown is by the number of sensors with a clear
view. "Within 30 m" (of some sensor) is the headline row. With the result folder's tracks.csv
beside bodies.npz, also by the points the detector gave the track in that frame: how well the
player was actually seen (distance alone overstates it near a pole, whose field of view passes
over a close player's head).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from scipy.spatial.transform import Rotation

from sportcap.atomic import atomic_path, check_not_inputs, check_shapes, read_npz
from sportcap.body.lbs import batch_rodrigues, heading_error_deg, rotation_angle_deg
from sportcap.body.model import load_body_model
from sportcap.errors import InputError, OutputError
from sportcap.evaluate.combine import sequences_asked
from sportcap.export.bodies import BodiesFormatError, read_bodies
from sportcap.export.tables import read_tracks_csv

DISTANCE_BINS_M = (0.0, 10.0, 20.0, 30.0, 50.0, np.inf)
POINT_BINS = (0, 10, 25, 50, 100, 200, np.inf)
HEADLINE_M = 30.0
OCCLUDER_RADIUS_M = 0.4
METRICS = ("j_err_l", "j_err_g", "v_err_l", "v_err_g", "ang_err", "accel_err_l", "heading_err", "heading_flip", "skeleton_j_err_l", "skeleton_j_err_g")
_NAMES = {"j_err_l": "J Err(L) mm", "j_err_g": "J Err(G) mm", "v_err_l": "V Err(L) mm", "v_err_g": "V Err(G) mm", "ang_err": "Ang Err deg", "accel_err_l": "Accel Err(L) m/s²",
          "heading_err": "heading err deg", "heading_flip": "facing flipped %",
          "skeleton_j_err_l": "skeleton J Err(L) mm", "skeleton_j_err_g": "skeleton J Err(G) mm"}
_GT_KEYS = ("betas", "global_orient", "body_pose", "transl", "timestamps_ns")
_CHUNK = 256  # bodies posed at a time


class PoseEvalError(InputError):
    """Files that cannot be scored together; the one-line message names the file."""


def read_ground_truth(path: str | Path) -> dict[str, np.ndarray]:
    """gt.npz's SMPL arrays (P players, T frames), checked; NaN transl marks an absent player."""
    data = read_npz(path, PoseEvalError, "ground-truth file")
    missing = [k for k in _GT_KEYS if k not in data]
    if missing:
        raise PoseEvalError(f"{path}: not a WorldPose-style ground truth (missing {', '.join(missing)})")
    P, T = data["transl"].shape[:2] if data["transl"].ndim == 3 else (-1, -1)
    expected = {"betas": (P, data["betas"].shape[-1]), "global_orient": (P, T, 3), "body_pose": (P, T, 69),
                "transl": (P, T, 3), "timestamps_ns": (T,)}
    check_shapes(data, expected, PoseEvalError, path)
    return data


def sensor_positions(gt_path: str | Path) -> np.ndarray:
    """(S, 3) sensor origins of the session beside gt.npz: scene.json's sensor_positions, else the
    poses in session.mcap."""
    folder = Path(gt_path).parent
    scene = folder / "scene.json"
    if scene.is_file():
        positions = json.loads(scene.read_text()).get("sensor_positions")
        if positions:
            return np.array(list(positions.values()), np.float64).reshape(-1, 3)
    log = folder / "session.mcap"
    if log.is_file():
        from sportcap.formats import lidar_mcap

        return np.array([p.translation for p in lidar_mcap.read_poses(log).values()], np.float64).reshape(-1, 3)
    raise PoseEvalError(f"{gt_path}: no sensor positions beside it (scene.json with sensor_positions, or session.mcap)")


def interpolation(gt_ns: np.ndarray, pred_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where each predicted stamp falls in the ground truth: (Tp,) index i, weight w in [0, 1]
    (value = (1 - w) gt[i] + w gt[i + 1]) and whether it is within half a sample of the span."""
    if len(gt_ns) == 1:
        return np.zeros(len(pred_ns), np.int64), np.zeros(len(pred_ns)), np.abs(pred_ns - gt_ns[0]) == 0
    i = np.clip(np.searchsorted(gt_ns, pred_ns, side="right") - 1, 0, len(gt_ns) - 2)
    w = (pred_ns - gt_ns[i]) / (gt_ns[i + 1] - gt_ns[i])
    half = np.median(np.diff(gt_ns)) / 2
    inside = (pred_ns >= gt_ns[0] - half) & (pred_ns <= gt_ns[-1] + half)
    return i, np.clip(w, 0.0, 1.0), inside


def lerp(a: np.ndarray, i: np.ndarray, w: np.ndarray) -> np.ndarray:
    """a P x T x ... at fractional frames -> P x Tp x ... (NaN where either neighbour is)."""
    shape = (1, -1) + (1,) * (a.ndim - 2)
    return (1 - w).reshape(shape) * a[:, i] + w.reshape(shape) * a[:, np.minimum(i + 1, a.shape[1] - 1)]


def slerp_rotvecs(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Axis-angle rotations ... x 3R from a (w = 0) towards b (w = 1), each of the R rotations by
    slerp; w broadcasts against the leading shape ... -> ... x 3R."""
    lead, R = a.shape[:-1], a.shape[-1] // 3
    r0, r1 = Rotation.from_rotvec(a.reshape(-1, 3)), Rotation.from_rotvec(b.reshape(-1, 3))
    step = (r0.inv() * r1).as_rotvec() * np.broadcast_to(np.asarray(w)[..., None], (*lead, R)).reshape(-1, 1)
    return (r0 * Rotation.from_rotvec(step)).as_rotvec().reshape(*lead, 3 * R)


def clear_views(pelvis: np.ndarray, sensors: np.ndarray, radius: float = OCCLUDER_RADIUS_M) -> np.ndarray:
    """(F, P, 3) pelvis of every player per frame (NaN: absent), (S, 3) sensors -> (F, P) number of
    sensors whose sight line to the player no other player stands on (see the module docstring)."""
    xy, s = pelvis[..., :2], sensors[:, :2]
    d = xy[:, :, None] - s[None, None]  # F P S 2: sensor -> player
    rel = xy[:, None, None] - s[None, None, :, None]  # F 1 S Q 2 (Q = the other players)
    rel = np.broadcast_to(rel, (xy.shape[0], xy.shape[1], len(s), xy.shape[1], 2))
    dd = (d * d).sum(-1)[..., None]  # F P S 1
    t = (rel * d[..., None, :]).sum(-1) / np.maximum(dd, 1e-9)  # along the sight line, F P S Q
    off = np.linalg.norm(rel - t[..., None] * d[..., None, :], axis=-1)
    q_present = np.isfinite(xy).all(-1)[:, None, None, :]
    blocked = (t > 0) & (t < 1) & (off < radius) & q_present
    P = xy.shape[1]
    blocked &= ~np.eye(P, dtype=bool)[None, :, None, :]  # not by oneself
    return (~blocked.any(-1)).sum(-1)


def match_tracks(pred_pelvis: np.ndarray, gt_pelvis: np.ndarray, gate_m: float) -> tuple[dict[int, int], np.ndarray]:
    """pred_pelvis K x T x 3, gt_pelvis P x T x 3 (NaN: absent) -> ({track row: player row},
    K x T frames each track is scored on)."""
    diff = np.linalg.norm(pred_pelvis[:, None] - gt_pelvis[None], axis=-1)  # K P T
    both = np.isfinite(diff)
    n = both.sum(-1)
    cost = np.where(n > 0, np.nansum(np.where(both, diff, 0), -1) / np.maximum(n, 1), np.inf)
    big = 1e9
    rows, cols = linear_sum_assignment(np.where(cost <= gate_m, cost, big))
    match = {int(r): int(c) for r, c in zip(rows, cols) if cost[r, c] <= gate_m}
    present = np.isfinite(pred_pelvis).all(-1)  # K T
    scored = np.zeros_like(present)
    scored[list(match)] = present[list(match)]
    covered = {p: present[k] for k, p in match.items()}
    for k in np.argsort(cost.min(1) if cost.size else np.zeros(0)):
        if k in match:
            continue
        for p in np.argsort(cost[k]):
            if cost[k, p] > gate_m:
                break
            seen = covered.get(int(p), np.zeros(present.shape[1], bool))
            new = present[k] & ~seen
            if new.any():
                match[int(k)], scored[k], covered[int(p)] = int(p), new, seen | new
                break
    return match, scored


def on_player(pred_pelvis: np.ndarray, gt_pelvis: np.ndarray, k: np.ndarray, p: np.ndarray, t: np.ndarray,
              gate_m: float) -> np.ndarray:
    """pred_pelvis K x T x 3, gt_pelvis P x T x 3 (NaN: absent), scored player-frames (n,) track
    rows k, player rows p, frames t -> (n,) bool: the frame's own Hungarian pairing of tracks and
    players (pelvis distance at most gate_m) pairs track k with player p."""
    out = np.zeros(len(k), bool)
    order = np.argsort(t, kind="stable")  # one pass over the frames, not one scan per frame
    frames, start = np.unique(t[order], return_index=True)
    for f, sel in zip(frames, np.split(order, start[1:])):
        d = np.linalg.norm(pred_pelvis[:, f, None] - gt_pelvis[None, :, f], axis=-1)  # K P
        d = np.where(np.isfinite(d), d, np.inf)
        rows, cols = linear_sum_assignment(np.where(d <= gate_m, d, 1e9))
        pair = {int(a): int(b) for a, b in zip(rows, cols) if d[a, b] <= gate_m}
        out[sel] = [pair.get(int(a)) == int(b) for a, b in zip(k[sel], p[sel])]
    return out


def track_point_counts(path: str | Path, pred: dict) -> np.ndarray:
    """K x T points per track and frame of bodies.npz arrays `pred`, from the tracks.csv at path
    (-1 where the table has no row)."""
    try:
        c = read_tracks_csv(path)
        stamp, tid, n = c["timestamp_ns"], c["track_id"], c["n_points"]
    except (ValueError, KeyError) as e:
        raise PoseEvalError(f"{path}: not a tracks table ({e})") from None
    out = np.full((len(pred["track_ids"]), len(pred["timestamps_ns"])), -1, np.int64)
    row = {int(t): k for k, t in enumerate(pred["track_ids"])}
    t = np.searchsorted(pred["timestamps_ns"], stamp)
    k = np.array([row.get(int(x), -1) for x in tid], np.int64)
    ok = (k >= 0) & (t < out.shape[1])
    ok[ok] &= pred["timestamps_ns"][t[ok]] == stamp[ok]
    out[k[ok], t[ok]] = n[ok]
    return out


def evaluate_pose(gt: dict, pred: dict, sensors: np.ndarray, gate_m: float = 1.0, body_model=None,
                  points: np.ndarray | None = None) -> dict:
    """Scores of bodies.npz arrays `pred` against gt.npz arrays `gt` (see the module docstring);
    points: K x T detector points per track and frame (track_point_counts), for `by_points`."""
    return summarise(player_frames(gt, pred, sensors, gate_m, body_model, points))


def player_frames(gt: dict, pred: dict, sensors: np.ndarray, gate_m: float = 1.0, body_model=None,
                  points: np.ndarray | None = None) -> dict:
    """evaluate_pose's matched player-frames, before they are summarised: (n,) arrays "errors"
    (per metric), "dist" (to the nearest sensor), "views" (clear sensor views), "points" (the
    track's points in the frame, None without `points`), "on" (on its player); and the counts
    players, tracks, matched_tracks, gt_frames, sensors, and the matches."""
    body = body_model or load_body_model()
    i, w, inside = interpolation(gt["timestamps_ns"].astype(np.int64), pred["timestamps_ns"].astype(np.int64))
    with torch.no_grad():
        rest = body.rest_joints(torch.as_tensor(np.nan_to_num(gt["betas"]), dtype=torch.float32))[:, 0].numpy()
    gt_transl = lerp(gt["transl"].astype(np.float64), i, w)  # P Tp 3
    gt_transl[:, ~inside] = np.nan
    gt_pelvis = rest[:, None] + gt_transl
    match, scored = match_tracks(pred["joints"][:, :, 0].astype(np.float64), gt_pelvis, gate_m)
    pairs = [(k, p, t) for k, p in match.items() for t in np.flatnonzero(
        scored[k] & np.isfinite(pred["joints"][k]).all((1, 2)) & np.isfinite(pred["body_pose"][k]).all(1) & np.isfinite(gt_pelvis[p]).all(1))]
    k, p, t = (np.array(x, np.int64) for x in zip(*pairs)) if pairs else (np.zeros(0, np.int64),) * 3
    errors = _errors(body, gt, pred, k, p, t, i, w) if len(k) else {m: np.zeros(0) for m in METRICS}
    dist = np.linalg.norm(gt_pelvis[p, t][:, None] - sensors[None], axis=-1).min(1) if len(k) else np.zeros(0)
    views = np.zeros(len(k), np.int64)
    frames = np.unique(t)
    for a in range(0, len(frames), _CHUNK):
        f = frames[a:a + _CHUNK]
        cv = clear_views(np.moveaxis(gt_pelvis[:, f], 0, 1), sensors)  # len(f) x P
        sel = np.isin(t, f)
        views[sel] = cv[np.searchsorted(f, t[sel]), p[sel]]
    return {
        "errors": errors, "dist": dist, "views": views, "points": None if points is None else points[k, t],
        "on": on_player(pred["joints"][:, :, 0].astype(np.float64), gt_pelvis, k, p, t, gate_m),
        "players": int(gt["transl"].shape[0]), "tracks": len(pred["track_ids"]), "matched_tracks": len(match),
        "gt_frames": int(np.isfinite(gt_pelvis).all(-1).sum()), "sensors": len(sensors),
        "matches": {int(pred["track_ids"][a]): int(gt["player_ids"][b]) if "player_ids" in gt else b + 1 for a, b in match.items()},
    }


def combine_player_frames(sequences: list[dict]) -> dict:
    """Several sequences' player_frames as one: the player-frames pooled (so each sequence weighs
    by its player-frames), the counts summed; points -1 (in no bin) where a sequence has none;
    matches None (they are per sequence)."""
    cat = lambda key: np.concatenate([s[key] for s in sequences])
    has_points = any(s["points"] is not None for s in sequences)
    return {
        "errors": {m: np.concatenate([s["errors"][m] for s in sequences]) for m in METRICS},
        "dist": cat("dist"), "views": cat("views"), "on": cat("on"),
        "points": np.concatenate([s["points"] if s["points"] is not None else np.full(len(s["dist"]), -1) for s in sequences])
        if has_points else None,
        **{key: sum(s[key] for s in sequences) for key in ("players", "tracks", "matched_tracks", "gt_frames")},
        "sensors": max(s["sensors"] for s in sequences), "matches": None,
    }


def summarise(f: dict) -> dict:
    """The scores (evaluate_pose's dict) of player_frames' arrays, of one sequence or combined."""
    errors, dist, n = f["errors"], f["dist"], len(f["dist"])
    bins = {}
    for lo, hi in itertools.pairwise(DISTANCE_BINS_M):
        bins[f"{lo:g}-{hi:g} m" if np.isfinite(hi) else f">{lo:g} m"] = _summary(errors, (dist >= lo) & (dist < hi))
    by_points = {}
    if f["points"] is not None:
        for lo, hi in itertools.pairwise(POINT_BINS):
            sel = (f["points"] >= lo) & (f["points"] < hi)
            by_points[f"{lo:g}-{hi:g} points" if np.isfinite(hi) else f">={lo:g} points"] = _summary(errors, sel)
    return {
        "players": f["players"], "tracks": f["tracks"], "matched_tracks": f["matched_tracks"], "matches": f["matches"],
        "player_frames": n, "coverage": round(n / f["gt_frames"], 4) if f["gt_frames"] else None,
        "all": _summary(errors, np.ones(n, bool)),
        f"within_{HEADLINE_M:g}m": _summary(errors, dist < HEADLINE_M),
        "by_distance": bins,
        "by_clear_views": {str(v): _summary(errors, f["views"] == v) for v in range(f["sensors"] + 1)},
        "by_points": by_points,
        "by_identity": {"on its player": _summary(errors, f["on"]), "off its player": _summary(errors, ~f["on"])},
        "occlusion": f"sensors with a clear view: no other player's pelvis within {OCCLUDER_RADIUS_M} m of the "
                     "ground-plane sight line from the sensor to the player, between them",
    }


def _errors(body, gt, pred, k, p, t, i, w) -> dict[str, np.ndarray]:
    """Per matched player-frame (n,) errors, mm and degrees (Accel Err NaN where not scored)."""
    gi, gw = i[t], w[t]
    g_rot = np.concatenate([gt["global_orient"], gt["body_pose"]], -1).astype(np.float64)  # P T 72
    g_aa = slerp_rotvecs(g_rot[p, gi], g_rot[p, np.minimum(gi + 1, g_rot.shape[1] - 1)], gw)  # n x 72
    g_transl = (1 - gw)[:, None] * gt["transl"][p, gi] + gw[:, None] * gt["transl"][p, np.minimum(gi + 1, gt["transl"].shape[1] - 1)]
    p_aa = np.concatenate([pred["global_orient"][k, t], pred["body_pose"][k, t]], -1).astype(np.float64)
    g_betas, p_betas, p_transl = gt["betas"][p], pred["betas"][k], pred["transl"][k, t]
    stamps = pred["timestamps_ns"].astype(np.int64)[t] * 1e-9
    # rows are each track's frames in order, so a frame's neighbours in time are the rows beside it
    seam = (k[1:] != k[:-1]) | (t[1:] != t[:-1] + 1)
    inner = np.zeros(len(k), bool)
    inner[1:-1] = ~seam[:-1] & ~seam[1:]
    out = {m: [] for m in METRICS}
    for a in range(0, len(k), _CHUNK):
        s = slice(a, a + _CHUNK)
        h = slice(max(a - 1, 0), min(a + _CHUNK + 1, len(k)))  # the chunk and a row either side, for Accel Err
        c = slice(a - h.start, a - h.start + len(k[s]))  # the chunk's rows within h
        f = lambda x: torch.as_tensor(np.asarray(x[h], np.float32))  # noqa: B023 (used in this pass)
        with torch.no_grad():
            g = body(f(g_aa[:, :3]), f(g_aa[:, 3:]), f(g_betas), f(g_transl))
            q = body(f(p_aa[:, :3]), f(p_aa[:, 3:]), f(p_betas), f(p_transl))
            ang = rotation_angle_deg(torch.as_tensor(p_aa[s]), torch.as_tensor(g_aa[s])).reshape(-1, 24).mean(1)
            heading = heading_error_deg(batch_rodrigues(torch.as_tensor(p_aa[s, :3])), batch_rodrigues(torch.as_tensor(g_aa[s, :3]))).numpy()
        gj_h, qj_h = g.joints.numpy().astype(np.float64), q.joints.numpy().astype(np.float64)
        gj, qj = gj_h[c], qj_h[c]
        sj = pred["sparkle_joints" if "sparkle_joints" in pred else "joints"][k[s], t[s]].astype(np.float64)
        gv, pv = g.vertices.numpy()[c].astype(np.float64), q.vertices.numpy()[c].astype(np.float64)
        mm = lambda x: 1000 * np.linalg.norm(x, axis=-1).mean(-1)  # noqa: E731
        for name, pj in (("j_err", qj), ("skeleton_j_err", sj)):
            out[f"{name}_g"].append(mm(pj - gj))
            out[f"{name}_l"].append(mm((pj - pj[:, :1]) - (gj - gj[:, :1])))
        out["v_err_g"].append(mm(pv - gv))
        out["v_err_l"].append(mm((pv - qj[:, :1]) - (gv - gj[:, :1])))
        out["ang_err"].append(ang.numpy())
        acc = _accel(qj_h, stamps[h]) - _accel(gj_h, stamps[h])
        out["accel_err_l"].append(np.where(inner[s], np.linalg.norm(acc[c], axis=-1).mean(-1), np.nan))
        out["heading_err"].append(heading)
        out["heading_flip"].append(100.0 * (heading > 90))
    return {m: np.concatenate(v) for m, v in out.items()}


def _accel(joints: np.ndarray, stamps_s: np.ndarray) -> np.ndarray:
    """m x 24 x 3 joints (metres) of consecutive rows at stamps_s (m,) seconds -> m x 24 x 3
    accelerations (m/s^2) of the root-relative joints by the second difference of rows r - 1, r,
    r + 1 at their stamps (the first and last rows 0, for the caller to mask)."""
    j = joints - joints[:, :1]
    out = np.zeros_like(j)
    if len(j) < 3:
        return out
    dt = np.diff(stamps_s)[:, None, None]  # (m - 1) x 1 x 1
    out[1:-1] = 2 * ((j[2:] - j[1:-1]) / dt[1:] - (j[1:-1] - j[:-2]) / dt[:-1]) / (dt[1:] + dt[:-1])
    return out


def _summary(errors: dict[str, np.ndarray], sel: np.ndarray) -> dict:
    """Means over the selected player-frames (a metric's NaN rows, which it does not score, left out)."""
    n = int(sel.sum())
    out = {"n": n}
    for m in METRICS:
        v = errors[m][sel]
        v = v[np.isfinite(v)]
        out[m] = round(float(v.mean()), 2) if len(v) else None
    return out


def format_table(s: dict) -> str:
    rows = [("all", s["all"]), (f"within {HEADLINE_M:g} m of a sensor", s[f"within_{HEADLINE_M:g}m"])]
    rows += [(f"distance {b}", v) for b, v in s["by_distance"].items()]
    rows += [(f"{v} clear sensor view(s)", r) for v, r in s["by_clear_views"].items()]
    rows += [(f"{b} on the track", r) for b, r in s["by_points"].items()]
    rows += [(f"track {b} in the frame", r) for b, r in s["by_identity"].items()]
    f = lambda v: "n/a" if v is None else f"{v:.1f}"  # noqa: E731
    lines = ["| player-frames | n | " + " | ".join(_NAMES[m] for m in METRICS) + " |", "|---" * (len(METRICS) + 2) + "|"]
    lines += [f"| {name} | {r['n']} | " + " | ".join(f(r[m]) for m in METRICS) + " |" for name, r in rows]
    cov = "n/a" if s["coverage"] is None else f"{100 * s['coverage']:.1f} %"
    head = (f"{s['matched_tracks']} of {s['tracks']} tracks matched to {s['players']} players; "
            f"{s['player_frames']} player-frames scored ({cov} of the ground truth's in the predicted span).")
    return head + "\n\n" + "\n".join(lines) + f"\n\nOcclusion: {s['occlusion']}."


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sportcap eval-pose", description="Score captured bodies (bodies.npz) against "
                                "WorldPose-style ground truth: J Err(L/G), V Err(L/G), Ang Err, by distance and occlusion.")
    p.add_argument("--gt", help="ground truth gt.npz (sensor positions from scene.json or session.mcap beside it)")
    p.add_argument("--pred", help="result folder of `sportcap process` (or its bodies.npz)")
    p.add_argument("--manifest", help="instead of --gt and --pred: every sequence of a batch manifest (its entries' gt) "
                   "against RESULTS/<name>/, each scored and all combined by player-frames")
    p.add_argument("--results", help="with --manifest: the `sportcap batch` output folder")
    p.add_argument("--json", action="store_true", help="print the scores as one JSON object")
    p.add_argument("--out", metavar="REPORT.md", help="also write a markdown report; with --manifest, the folder for "
                   "pose_metrics.json, pose_metrics.csv and pose_report.md (default RESULTS/benchmark)")
    p.add_argument("--gate", type=float, default=1.0, metavar="M", help="largest mean pelvis distance of a track-player match (default 1.0)")
    return p


def score_files(gt_path: str | Path, pred: str | Path, gate_m: float) -> dict:
    """player_frames of a result folder (or its bodies.npz, with the tracks.csv beside it) against
    gt.npz; PoseEvalError / BodiesFormatError name the file that cannot be used."""
    pred_path = Path(pred) / "bodies.npz" if Path(pred).is_dir() else Path(pred)
    if not Path(gt_path).is_file():
        raise PoseEvalError(f"{gt_path}: no such file")
    if not pred_path.is_file():
        raise PoseEvalError(f"{pred_path}: no such file (process with pose on writes bodies.npz)")
    gt, bodies = read_ground_truth(gt_path), read_bodies(pred_path)
    if gt["betas"].shape[1] != bodies["betas"].shape[1]:
        raise PoseEvalError(f"{pred_path}: {bodies['betas'].shape[1]} shape coefficients, the ground truth {gt_path} has {gt['betas'].shape[1]}")
    table = pred_path.parent / "tracks.csv"
    points = track_point_counts(table, bodies) if table.is_file() else None
    frames = player_frames(gt, bodies, sensor_positions(gt_path), gate_m, points=points)
    if not len(frames["dist"]):
        raise PoseEvalError(f"{pred_path}: no frame matches the ground truth {gt_path} in time and place")
    return frames


def main_eval_pose(argv: list[str] | None = None) -> int:
    """Run `sportcap eval-pose` with argv (without the program name); returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if sequences_asked(parser, args):
        from sportcap.evaluate.benchmark import main_pose_manifest

        return main_pose_manifest(args)
    pred_path = Path(args.pred) / "bodies.npz" if Path(args.pred).is_dir() else Path(args.pred)
    try:
        check_not_inputs([args.out] if args.out else [], [args.gt, pred_path, Path(pred_path).with_name("tracks.csv")])
        scores = summarise(score_files(args.gt, args.pred, args.gate))
    except (PoseEvalError, BodiesFormatError, OutputError) as e:
        print(f"sportcap eval-pose: {e}", file=sys.stderr)
        return 1
    text = format_table(scores)
    if args.out:
        try:
            with atomic_path(args.out) as tmp:
                tmp.write_text(f"# Pose evaluation\n\nGround truth `{args.gt}`, prediction `{pred_path}`.\n\n{text}\n")
        except OSError as e:
            print(f"sportcap eval-pose: {args.out}: cannot write the report ({e.strerror or e})", file=sys.stderr)
            return 1
    print(json.dumps(scores) if args.json else text)
    return 0
