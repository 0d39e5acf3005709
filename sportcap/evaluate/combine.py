"""Scores of several sequences combined into one, as TrackEval and MOTChallenge combine them.

HOTA and its parts, per alpha (TrackEval's `HOTA.combine_sequences`): the counts HOTA_TP, HOTA_FN
and HOTA_FP are summed; AssA, AssRe and AssPr are the sequences' values weighted by their HOTA_TP
(sum of AssA x TP over sum of TP, at least 1); LocA the same with TrackEval's 1e-10 floors; then
DetRe, DetPr, DetA and HOTA = sqrt(DetA x AssA) from those, and each field's mean over the 19
alphas. So a long sequence weighs by its matches, not as one sequence among others.

CLEAR and identity (motmetrics' OVERALL row, TrackEval's CLEAR / Identity `combine_sequences`):
the counts are summed (FN, FP, IDSW, Frag, MT, PT, ML, GT and predicted detections, frames,
GT identities) and the ratios computed from the sums: MOTA = 1 - (FN + FP + IDSW) / GT, MOTP
the matched-distance mean weighted by matches, IDF1 = 2 IDTP / (GT + predicted), where a
sequence's IDTP is IDR x its GT detections (exact: IDR is IDTP / GT). A ratio whose denominator
is 0 is None, as motmetrics' NaN becomes in the JSON.
"""

from __future__ import annotations

import math

import numpy as np

from sportcap.errors import InputError
from sportcap.evaluate import hota as hota_mod

SUMMED = ("num_switches", "num_false_positives", "num_misses", "num_fragmentations", "mostly_tracked",
          "partially_tracked", "mostly_lost", "num_unique_objects", "num_objects", "num_predictions", "num_frames",
          "num_gt_frames", "num_pred_frames", "num_scored_frames", "num_pred_frames_dropped", "num_gt_frames_outside_pred")
SETTINGS = ("kind", "gate_m", "hota_scale_m", "iou_threshold")


def combine(sequences: dict[str, dict]) -> dict:
    """{name: `summary_json` of one sequence} -> the combined summary, with the same keys."""
    if not sequences:
        raise InputError("no sequences to combine")
    seqs = list(sequences.values())
    for key in SETTINGS:
        values = {s[key] for s in seqs}
        if len(values) > 1:
            raise InputError(f"the sequences were scored with different {key} ({', '.join(map(str, sorted(values)))})")
    out = {key: seqs[0][key] for key in SETTINGS}
    out.update({key: sum(s[key] for s in seqs) for key in SUMMED})
    out.update(_clear(seqs, out))
    h = combine_hota([s["hota_alpha"] for s in seqs])
    out.update({("locA" if f == "LocA" else f.lower()): float(np.mean(h[f])) for f in hota_mod.FIELDS})
    out["hota0"], out["loca0"] = float(h["HOTA"][0]), float(h["LocA"][0])
    out["alphas"] = list(seqs[0]["alphas"])
    out["hota_alpha"] = {k: [float(x) for x in v] for k, v in h.items()}
    return out


def combine_hota(per_alpha: list[dict]) -> dict[str, np.ndarray]:
    """Each sequence's HOTA fields per alpha ({field: (A,) values}, with HOTA_TP, HOTA_FN and
    HOTA_FP) -> the combined fields per alpha, TrackEval's way (module docstring)."""
    arr = [{k: np.asarray(v, np.float64) for k, v in s.items()} for s in per_alpha]
    res = {k: sum(s[k] for s in arr) for k in ("HOTA_TP", "HOTA_FN", "HOTA_FP")}
    tp = res["HOTA_TP"]
    weighted = lambda f: sum(s[f] * s["HOTA_TP"] for s in arr) / np.maximum(1.0, tp)
    res["LocA"] = np.maximum(1e-10, sum(s["LocA"] * s["HOTA_TP"] for s in arr)) / np.maximum(1e-10, tp)
    return hota_mod._final(res, weighted("AssA"), weighted("AssRe"), weighted("AssPr"))


def _clear(seqs: list[dict], sums: dict) -> dict:
    gt, pred = sums["num_objects"], sums["num_predictions"]
    matches = [s["num_objects"] - s["num_misses"] for s in seqs]
    tp = sum(matches)
    idtp = sum(round((s["idr"] or 0.0) * s["num_objects"]) for s in seqs)
    motp = sum(s["motp"] * m for s, m in zip(seqs, matches) if m)  # a sequence without matches has no MOTP
    return {
        "mota": _ratio(gt - sums["num_misses"] - sums["num_false_positives"] - sums["num_switches"], gt),
        "motp": _ratio(motp, tp),
        "idf1": _ratio(2 * idtp, gt + pred), "idp": _ratio(idtp, pred), "idr": _ratio(idtp, gt),
        "precision": _ratio(tp, pred), "recall": _ratio(tp, gt),
    }


def _ratio(a: float, b: float) -> float | None:
    v = a / b if b else math.nan
    return v if math.isfinite(v) else None


def sequences_asked(parser, args) -> bool:
    """Whether an eval command was given --manifest and --results (True) or --gt and --pred
    (False); anything else is a usage error."""
    one, many = (args.gt, args.pred), (args.manifest, args.results)
    if not ((all(one) and not any(many)) or (all(many) and not any(one))):
        parser.error("give --gt and --pred, or --manifest and --results")
    return all(many)
