"""CLEAR MOT and identity metrics through motmetrics, and `evaluate`, which adds the HOTA family.

motmetrics 1.4.0 on NumPy 2 / pandas 2+: `distances.iou_matrix` calls `np.asfarray` (removed) and
`norm2squared_matrix` gates and reports squared distances, so the distance matrices are built here;
only one accumulator is computed at a time, because merging accumulators (`compute_many` with an
overall row) needs `DataFrame.append` (removed).
"""

from __future__ import annotations

import numpy as np

from sportcap.errors import InputError
from sportcap.evaluate import hota as hota_mod
from sportcap.evaluate.tracks_io import TrackSet, align

CLEAR_METRICS = (
    "mota", "motp", "idf1", "idp", "idr", "num_switches", "num_false_positives", "num_misses",
    "mostly_tracked", "partially_tracked", "mostly_lost", "num_fragmentations", "num_frames",
    "num_objects", "num_predictions", "num_unique_objects", "precision", "recall",
)
_EPS = np.finfo(float).eps


def iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 4), (M, 4) left, top, width, height -> (N, M) IoU, as TrackEval computes it."""
    a_lo, a_hi = a[:, None, :2], a[:, None, :2] + a[:, None, 2:]
    b_lo, b_hi = b[None, :, :2], b[None, :, :2] + b[None, :, 2:]
    wh = np.maximum(np.minimum(a_hi, b_hi) - np.maximum(a_lo, b_lo), 0)
    inter = wh[..., 0] * wh[..., 1]
    area_a = a[:, 2] * a[:, 3]
    area_b = b[:, 2] * b[:, 3]
    union = area_a[:, None] + area_b[None, :] - inter
    # Degenerate boxes overlap nothing (TrackEval's guards, which also keep 0 / 0 away).
    inter[area_a <= _EPS, :] = 0
    inter[:, area_b <= _EPS] = 0
    inter[union <= _EPS] = 0
    union[union <= _EPS] = 1
    return inter / union



def ground_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 3), (M, 3) venue-frame points -> (N, M) distance on the ground plane (x, y), metres."""
    return np.linalg.norm(a[:, None, :2] - b[None, :, :2], axis=2)


def frame_matrices(gt_pos: np.ndarray, pred_pos: np.ndarray, kind: str, gate_m: float, hota_scale_m: float,
                   iou_threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """One frame's (N, M) CLEAR distances (NaN where pairing is not allowed) and HOTA similarities.

    Points: distance in metres, allowed where d <= gate_m (so an object exactly at the gate matches);
    similarity max(0, 1 - d / hota_scale_m). Boxes: distance 1 - IoU, allowed where
    1 - IoU <= 1 - iou_threshold (motmetrics' `max_iou` rule); similarity IoU.
    """
    if kind == "points":
        d = ground_distance(gt_pos, pred_pos)
        sim = np.maximum(0.0, 1.0 - d / hota_scale_m)
        dist = np.where(d <= gate_m, d, np.nan)
    else:
        sim = iou(gt_pos, pred_pos)
        d = 1.0 - sim
        dist = np.where(d <= 1.0 - iou_threshold, d, np.nan)
    return dist, sim


def clear(gt_ids: list[np.ndarray], pred_ids: list[np.ndarray], dists: list[np.ndarray]) -> tuple[dict, dict]:
    """CLEAR + identity metrics over K frames with motmetrics.

    gt_ids, pred_ids: per frame (n_t,), (m_t,) ids; dists: per frame (n_t, m_t), NaN = no pairing.
    Returns (metrics, events): metrics maps each of CLEAR_METRICS to a float or int; events holds
    (K,) int arrays misses, false_positives, switches, matches per frame and the matched pairs as
    (P,) arrays match_frame, match_gt, match_pred.
    """
    import motmetrics as mm  # here: it imports pandas, which only this function needs

    acc = mm.MOTAccumulator(auto_id=False)
    for k, (g, p, d) in enumerate(zip(gt_ids, pred_ids, dists)):
        acc.update(g, p, d, frameid=k)
    raw = mm.metrics.create().compute(acc, metrics=list(CLEAR_METRICS), return_dataframe=False)
    metrics = {k: (int(v) if isinstance(v, (int, np.integer)) else float(v)) for k, v in raw.items()}

    ev = acc.mot_events
    frame = ev.index.get_level_values("FrameId").to_numpy(np.int64)
    kind = ev["Type"].astype(str).to_numpy()
    num_k = len(gt_ids)
    count = lambda *types: np.bincount(frame[np.isin(kind, types)], minlength=num_k)  # noqa: E731
    # A SWITCH event is also the frame's match for that pair; TRANSFER/ASCEND/MIGRATE only annotate it.
    paired = np.isin(kind, ("MATCH", "SWITCH"))
    events = {
        "misses": count("MISS"),
        "false_positives": count("FP"),
        "switches": count("SWITCH"),
        "matches": count("MATCH", "SWITCH"),
        "match_frame": frame[paired],
        "match_gt": ev["OId"].to_numpy()[paired].astype(np.int64),
        "match_pred": ev["HId"].to_numpy()[paired].astype(np.int64),
    }
    return metrics, events


def evaluate(gt: TrackSet, pred: TrackSet, gate_m: float = 1.0, hota_scale_m: float = 2.0,
             iou_threshold: float = 0.5, tolerance_ns: int | None = None) -> dict:
    """Score `pred` against `gt`: CLEAR MOT, identity (IDF1) and HOTA metrics for one sequence.

    Frames are paired by time (`tracks_io.align`). Points are matched on the ground plane within
    `gate_m` metres (inclusive) for CLEAR/identity, with HOTA similarity max(0, 1 - d / hota_scale_m);
    boxes by IoU >= iou_threshold and HOTA similarity IoU. MOTP is the mean matched distance:
    metres for points, 1 - IoU for boxes (motmetrics' convention; LocA is the similarity version).

    Returns a flat dict of scalars (CLEAR_METRICS; hota, deta, assa, detre, detpr, assre, asspr,
    loca as means over the 19 alphas; alignment counts), plus "hota_alpha" (field -> (A,) list),
    "alphas", and "per_frame" (the events of `clear` with the scored timestamps_ns).
    """
    if gt.kind != pred.kind:
        raise InputError(f"ground truth holds {gt.kind} but the prediction holds {pred.kind}")
    gt_frames, pred_frames = align(gt, pred, tolerance_ns)
    if gt_frames.size == 0:
        raise InputError("no prediction frame lies within the time tolerance of a ground-truth frame")
    width = 3 if gt.kind == "points" else 4
    no_ids, no_pos = np.zeros(0, np.int64), np.zeros((0, width))
    gt_ids = [gt.frame_ids[i] for i in gt_frames]
    pred_ids = [pred.frame_ids[j] if j >= 0 else no_ids for j in pred_frames]
    dists, sims = zip(*(
        frame_matrices(gt.positions[i], pred.positions[j] if j >= 0 else no_pos, gt.kind, gate_m, hota_scale_m, iou_threshold)
        for i, j in zip(gt_frames, pred_frames)
    ))

    metrics, events = clear(gt_ids, pred_ids, list(dists))
    h = hota_mod.hota(gt_ids, pred_ids, list(sims))
    t_lo, t_hi = pred.timestamps_ns[[0, -1]]
    result = dict(metrics)
    result.update({f.lower(): float(np.mean(h[f])) for f in hota_mod.FIELDS})
    result.update({
        "hota0": float(h["HOTA"][0]),
        "loca0": float(h["LocA"][0]),
        "kind": gt.kind,
        "gate_m": gate_m,
        "hota_scale_m": hota_scale_m,
        "iou_threshold": iou_threshold,
        "num_gt_frames": gt.num_frames,
        "num_pred_frames": pred.num_frames,
        "num_scored_frames": int(gt_frames.size),
        "num_pred_frames_dropped": int(pred.num_frames - np.count_nonzero(pred_frames >= 0)),
        "num_gt_frames_without_pred": int(np.count_nonzero(pred_frames < 0)),
        "num_gt_frames_outside_pred": int(np.sum((gt.timestamps_ns < t_lo) | (gt.timestamps_ns > t_hi))),
        "alphas": hota_mod.ALPHAS.tolist(),
        "hota_alpha": {f: h[f].tolist() for f in (*hota_mod.FIELDS, "HOTA_TP", "HOTA_FN", "HOTA_FP")},
        "per_frame": {"timestamps_ns": gt.timestamps_ns[gt_frames], "gt_frames": gt_frames,
                      "pred_frames": pred_frames, **events},
    })
    return result
