"""HOTA, DetA, AssA, LocA and their recall/precision parts, as TrackEval's `metrics/hota.py` computes them.

Written here rather than imported: TrackEval itself is not on PyPI and uses `np.float` (gone from
NumPy >= 1.24), and the PyPI `trackeval` fork that runs on NumPy 2 pulls in opencv and pycocotools.
No other maintained pip package provides HOTA on NumPy 2 without them.

Reference: Luiten et al., "HOTA: A Higher Order Metric for Evaluating Multi-Object Tracking", IJCV 2021.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

# TrackEval's thresholds, float error included (0.15000000000000002, ...): 19 values, 0.05 to 0.95.
ALPHAS = np.arange(0.05, 0.99, 0.05)
_EPS = np.finfo(float).eps
FIELDS = ("HOTA", "DetA", "AssA", "DetRe", "DetPr", "AssRe", "AssPr", "LocA")


def hota(gt_ids: list[np.ndarray], pred_ids: list[np.ndarray], similarity: list[np.ndarray]) -> dict[str, np.ndarray]:
    """HOTA family for one sequence of K scored frames.

    gt_ids, pred_ids: per frame (n_t,) and (m_t,) int ids. similarity: per frame (n_t, m_t) in [0, 1]
    (IoU for boxes, max(0, 1 - d / scale) for points). Returns each of FIELDS as an (A,) array over
    ALPHAS, plus the (A,) counts HOTA_TP, HOTA_FN, HOTA_FP.
    """
    num_a = ALPHAS.size
    tp, fn, fp, loc = (np.zeros(num_a) for _ in range(4))
    num_gt_dets = sum(len(g) for g in gt_ids)
    num_pred_dets = sum(len(p) for p in pred_ids)
    if num_gt_dets == 0 or num_pred_dets == 0:  # TrackEval's early exit: LocA 1, nothing matched
        res = {"HOTA_TP": tp, "HOTA_FN": fn + num_gt_dets, "HOTA_FP": fp + num_pred_dets, "LocA": np.ones(num_a)}
        return _final(res, np.zeros(num_a), np.zeros(num_a), np.zeros(num_a))

    # Ids to dense indices: TrackEval relabels every sequence's ids to 0..n-1 the same way.
    gt_u, gt_idx = _dense(gt_ids)
    pr_u, pr_idx = _dense(pred_ids)
    potential = np.zeros((gt_u, pr_u))
    gt_count = np.zeros((gt_u, 1))
    pr_count = np.zeros((1, pr_u))
    for g, p, s in zip(gt_idx, pr_idx, similarity):
        # Soft matches of each pair, normalised like an IoU over the rows and columns of the frame.
        denom = s.sum(0)[None, :] + s.sum(1)[:, None] - s
        sim_iou = np.zeros_like(s)
        mask = denom > 0 + _EPS
        sim_iou[mask] = s[mask] / denom[mask]
        potential[g[:, None], p[None, :]] += sim_iou
        gt_count[g] += 1
        pr_count[0, p] += 1
    global_alignment = potential / (gt_count + pr_count - potential)

    matches = np.zeros((num_a, gt_u, pr_u))
    for g, p, s in zip(gt_idx, pr_idx, similarity):
        if g.size == 0 or p.size == 0:
            fp += p.size
            fn += g.size
            continue
        # TrackEval matches on alignment x similarity (not a sum), then thresholds the similarity.
        rows, cols = linear_sum_assignment(-(global_alignment[g[:, None], p[None, :]] * s))
        sim = s[rows, cols]
        ok = sim[None, :] >= ALPHAS[:, None] - _EPS  # (A, M)
        n_ok = ok.sum(axis=1)
        tp += n_ok
        fn += g.size - n_ok
        fp += p.size - n_ok
        loc += (ok * sim[None, :]).sum(axis=1)
        a_idx, m_idx = np.nonzero(ok)
        np.add.at(matches, (a_idx, g[rows[m_idx]], p[cols[m_idx]]), 1)

    denom_tp = np.maximum(1, tp)
    ass_a = (matches * (matches / np.maximum(1, gt_count + pr_count - matches))).sum(axis=(1, 2)) / denom_tp
    ass_re = (matches * (matches / np.maximum(1, gt_count))).sum(axis=(1, 2)) / denom_tp
    ass_pr = (matches * (matches / np.maximum(1, pr_count))).sum(axis=(1, 2)) / denom_tp
    res = {"HOTA_TP": tp, "HOTA_FN": fn, "HOTA_FP": fp, "LocA": np.maximum(1e-10, loc) / np.maximum(1e-10, tp)}
    return _final(res, ass_a, ass_re, ass_pr)


def _dense(ids: list[np.ndarray]) -> tuple[int, list[np.ndarray]]:
    """Per-frame ids -> (number of distinct ids, per-frame indices into the sorted distinct ids)."""
    flat = np.concatenate([np.asarray(i, np.int64) for i in ids]) if ids else np.zeros(0, np.int64)
    uniq, inv = np.unique(flat, return_inverse=True)
    bounds = np.cumsum([0] + [len(i) for i in ids])
    return uniq.size, [inv[a:b] for a, b in zip(bounds[:-1], bounds[1:])]


def _final(res: dict, ass_a, ass_re, ass_pr) -> dict[str, np.ndarray]:
    tp, fn, fp = res["HOTA_TP"], res["HOTA_FN"], res["HOTA_FP"]
    res["AssA"], res["AssRe"], res["AssPr"] = ass_a, ass_re, ass_pr
    res["DetRe"] = tp / np.maximum(1, tp + fn)
    res["DetPr"] = tp / np.maximum(1, tp + fp)
    res["DetA"] = tp / np.maximum(1, tp + fn + fp)
    res["HOTA"] = np.sqrt(res["DetA"] * ass_a)
    return res
