"""An evaluation as a markdown report with PNG plots beside it, and as a JSON-ready summary."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from sportcap.evaluate.tracks_io import TrackSet

# (result key, label, what it measures); the order of the report's table.
TABLE = (
    ("hota", "HOTA", "sqrt(DetA x AssA), mean over alpha 0.05..0.95"),
    ("deta", "DetA", "detection accuracy: TP / (TP + FN + FP)"),
    ("assa", "AssA", "association accuracy over matched detections"),
    ("detre", "DetRe", "detection recall"),
    ("detpr", "DetPr", "detection precision"),
    ("assre", "AssRe", "association recall"),
    ("asspr", "AssPr", "association precision"),
    ("loca", "LocA", "mean similarity of HOTA matches"),
    ("mota", "MOTA", "1 - (FN + FP + IDSW) / GT detections"),
    ("motp", "MOTP", "mean matched distance (m for points, 1 - IoU for boxes)"),
    ("idf1", "IDF1", "identity F1"),
    ("idp", "IDP", "identity precision"),
    ("idr", "IDR", "identity recall"),
    ("precision", "Precision", "matched / predicted detections"),
    ("recall", "Recall", "matched / ground-truth detections"),
    ("num_switches", "IDSW", "identity switches"),
    ("num_false_positives", "FP", "false positives"),
    ("num_misses", "FN", "misses"),
    ("num_fragmentations", "Frag", "track fragmentations"),
    ("mostly_tracked", "MT", "ground-truth tracks matched >= 80 % of their life"),
    ("partially_tracked", "PT", "ground-truth tracks matched 20-80 %"),
    ("mostly_lost", "ML", "ground-truth tracks matched < 20 %"),
    ("num_unique_objects", "GT tracks", "ground-truth identities scored"),
    ("num_objects", "GT dets", "ground-truth detections scored"),
    ("num_predictions", "Pred dets", "predicted detections scored"),
    ("num_frames", "Frames", "frames scored"),
)
SUMMARY_EXTRA = (
    "kind", "gate_m", "hota_scale_m", "iou_threshold", "hota0", "loca0", "num_gt_frames", "num_pred_frames",
    "num_scored_frames", "num_pred_frames_dropped", "num_gt_frames_outside_pred",
)


def summary_json(result: dict) -> dict:
    """The scalar metrics of `evaluate`'s result, JSON-ready (non-finite values become None).

    LocA is spelt "locA" here; HOTA per alpha is under "hota_alpha" with "alphas".
    """
    out = {("locA" if k == "loca" else k): _plain(result[k]) for k, _, _ in TABLE}
    out.update({k: _plain(result[k]) for k in SUMMARY_EXTRA})
    out["alphas"] = [_plain(a) for a in result["alphas"]]
    out["hota_alpha"] = {k: [_plain(v) for v in vs] for k, vs in result["hota_alpha"].items()}
    return out


def _plain(v):
    if isinstance(v, str):
        return v
    if isinstance(v, (int, np.integer)):
        return int(v)
    v = float(v)
    return v if math.isfinite(v) else None


def write_report(result: dict, gt: TrackSet, pred: TrackSet, out_md: str | os.PathLike) -> list[Path]:
    """Write `out_md` and, beside it, <stem>_frames.png, <stem>_tracks.png and <stem>_hota.png.

    Every file is written under a temporary name and renamed into place, the markdown last, so a
    reader never sees a half-written file. Returns the paths written.
    """
    out_md = Path(out_md)
    out_md.parent.mkdir(parents=True, exist_ok=True)
    pngs = {name: out_md.with_name(f"{out_md.stem}_{name}.png") for name in ("frames", "tracks", "hota")}
    figures = {"frames": _frames_figure(result), "tracks": _tracks_figure(result, gt), "hota": _hota_figure(result)}
    written = []
    for name, fig in figures.items():
        _replace_atomically(pngs[name], lambda tmp, fig=fig: fig.savefig(tmp, format="png", dpi=110))
        written.append(pngs[name])
    text = _markdown(result, gt, pred, {k: p.name for k, p in pngs.items()})
    _replace_atomically(out_md, lambda tmp: tmp.write_text(text))
    return [*written, out_md]


def _replace_atomically(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _fmt(v) -> str:
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return "n/a" if not math.isfinite(v) else f"{v:.4f}"


def _markdown(result: dict, gt: TrackSet, pred: TrackSet, pngs: dict[str, str]) -> str:
    unit = f"ground-plane distance, gate {result['gate_m']:g} m, HOTA zero-similarity distance {result['hota_scale_m']:g} m" \
        if result["kind"] == "points" else f"IoU, threshold {result['iou_threshold']:g}"
    span = lambda ts: (ts[-1] - ts[0]) / 1e9 if ts.size else 0.0  # noqa: E731
    lines = [
        "# Tracking evaluation",
        "",
        f"- Matching: {result['kind']} by {unit}.",
        f"- Ground truth: {gt.num_frames} frames over {span(gt.timestamps_ns):.1f} s, "
        f"{len(np.unique(np.concatenate(gt.frame_ids)))} identities.",
        f"- Prediction: {pred.num_frames} frames over {span(pred.timestamps_ns):.1f} s, "
        f"{len(np.unique(np.concatenate(pred.frame_ids)))} track ids.",
        f"- Scored: {result['num_scored_frames']} frame pairs (each prediction frame with the nearest ground-truth frame); "
        f"{result['num_pred_frames_dropped']} prediction frames had no ground truth within tolerance; "
        f"{result['num_gt_frames_outside_pred']} ground-truth frames lie outside the prediction's time span and are not scored.",
        "",
        "| Metric | Value | Meaning |",
        "|---|---:|---|",
        *(f"| {label} | {_fmt(result[k])} | {meaning} |" for k, label, meaning in TABLE),
        "",
        "## Per frame",
        "",
        f"![misses, false positives and switches per frame]({pngs['frames']})",
        "",
        "## Ground-truth tracks",
        "",
        "Each row is a ground-truth identity; colour and label give the predicted id matched to it, grey marks a miss.",
        "",
        f"![ground-truth tracks and matched predicted ids]({pngs['tracks']})",
        "",
        "## HOTA over the similarity threshold",
        "",
        f"![HOTA, DetA, AssA and LocA against alpha]({pngs['hota']})",
        "",
    ]
    return "\n".join(lines)


def _figure(width: float, height: float):
    from matplotlib.figure import (
        Figure,  # a bare Figure renders with Agg and leaves pyplot's state alone
    )

    return Figure(figsize=(width, height), layout="constrained")


def _seconds(result: dict) -> np.ndarray:
    ts = np.asarray(result["per_frame"]["timestamps_ns"], dtype=np.int64)
    return (ts - ts[0]) / 1e9


def _frames_figure(result: dict):
    pf = result["per_frame"]
    t = _seconds(result)
    fig = _figure(10, 3.5)
    ax = fig.add_subplot()
    ax.step(t, pf["misses"], where="mid", label=f"misses ({int(np.sum(pf['misses']))})", color="tab:orange")
    ax.step(t, pf["false_positives"], where="mid", label=f"false positives ({int(np.sum(pf['false_positives']))})", color="tab:red")
    sw = np.flatnonzero(pf["switches"])
    ax.vlines(t[sw], 0, pf["switches"][sw], color="tab:purple", lw=2, label=f"switches ({int(np.sum(pf['switches']))})")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("count per frame")
    ax.legend(loc="upper right")
    return fig


def _tracks_figure(result: dict, gt: TrackSet):
    import matplotlib

    pf = result["per_frame"]
    t = _seconds(result)
    matched = {(int(k), int(g)): int(p) for k, g, p in zip(pf["match_frame"], pf["match_gt"], pf["match_pred"])}
    ids = np.unique(np.concatenate([gt.frame_ids[i] for i in pf["gt_frames"]]))
    row = {int(g): r for r, g in enumerate(ids)}
    fig = _figure(10, min(40.0, 1.0 + 0.3 * max(len(ids), 1)))
    ax = fig.add_subplot()
    cmap = matplotlib.colormaps["tab20"]
    xs, ys, colours, labels = [], [], [], []
    last: dict[int, int | None] = {}
    for k, i in enumerate(pf["gt_frames"]):
        for g in gt.frame_ids[i]:
            g = int(g)
            p = matched.get((k, g))
            xs.append(t[k])
            ys.append(row[g])
            colours.append((0.75, 0.75, 0.75, 1.0) if p is None else cmap(p % 20))
            if p is not None and last.get(g) != p:  # label where the matched id changes
                labels.append((t[k], row[g], p))
            last[g] = p
    ax.scatter(xs, ys, c=colours, marker="|", s=60, linewidths=1.5)
    for x, y, p in labels:
        ax.annotate(str(p), (x, y), xytext=(1, 4), textcoords="offset points", fontsize=7)
    ax.set_yticks(range(len(ids)), [str(g) for g in ids], fontsize=7)
    ax.set_ylim(-0.7, len(ids) - 0.3)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("ground-truth id")
    return fig


def _hota_figure(result: dict):
    fig = _figure(5, 4)
    ax = fig.add_subplot()
    for f, style in (("HOTA", "r"), ("DetA", "b"), ("AssA", "g"), ("LocA", "m")):
        vals = result["hota_alpha"][f]
        ax.plot(result["alphas"], vals, style, label=f"{f} ({np.mean(vals):.3f})")
    ax.set_xlabel("alpha (similarity threshold)")
    ax.set_ylabel("score")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.legend(loc="lower left")
    return fig
