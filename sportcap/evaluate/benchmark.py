"""`sportcap eval --manifest`: every sequence of a manifest scored, combined, and written as a benchmark.

Each entry with ground truth (`gt`) is scored as `sportcap eval --gt GT --pred RESULTS/<name>/tracks.csv`
would score it; the sequences are then combined (sportcap.evaluate.combine). Written to OUT:

- metrics.json: {"sequences": {name: {...}}, "combined": {...}, "not_scored": {name: reason},
  "settings": {...}}, each score with the keys of the single-sequence JSON;
- metrics.csv: a row per sequence and a COMBINED row;
- report.md (with report_hota.png and report_bars.png beside it) and report.html, the same
  self-contained (the figures inlined): the table, HOTA against alpha per sequence, DetA / AssA
  bars, each sequence's errors (what MOTA lost to misses, false positives and switches, and the
  seconds with the most errors), and the settings that reproduce it (gates, thresholds, alphas,
  code version, the command).
"""

from __future__ import annotations

import base64
import csv
import hashlib
import html
import io
import json
import math
import os
import shlex
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import sportcap
from sportcap.atomic import atomic_path
from sportcap.evaluate.combine import combine
from sportcap.evaluate.mot import evaluate
from sportcap.evaluate.report import TABLE, summary_json
from sportcap.evaluate.tracks_io import read

COMBINED = "COMBINED"
CSV_KEYS = tuple("locA" if k == "loca" else k for k, _, _ in TABLE)
REPORT_KEYS = ("hota", "deta", "assa", "locA", "mota", "motp", "idf1", "num_switches", "num_false_positives",
               "num_misses", "num_fragmentations", "mostly_tracked", "mostly_lost", "num_frames")
_LABEL = {("locA" if k == "loca" else k): label for k, label, _ in TABLE}


@dataclass
class Benchmark:
    """Per-sequence summaries (summary_json) and evaluate() results, the combination, the entries
    not scored with why, and the settings."""

    sequences: dict[str, dict] = field(default_factory=dict)
    results: dict[str, dict] = field(default_factory=dict)
    not_scored: dict[str, str] = field(default_factory=dict)
    combined: dict | None = None
    settings: dict = field(default_factory=dict)

    def json(self) -> dict:
        return {"sequences": self.sequences, "combined": self.combined, "not_scored": self.not_scored, "settings": self.settings}


def score_manifest(manifest: str | os.PathLike, results: str | os.PathLike, gate_m: float = 1.0, hota_scale_m: float = 2.0,
                   iou_threshold: float = 0.5, fps: float = 10.0, kind: str | None = None, body_model=None) -> Benchmark:
    """Score RESULTS/<name>/tracks.csv of every manifest entry against its gt, and combine."""
    from sportcap.batch.manifest import load_manifest

    entries = load_manifest(manifest, check_logs=False)
    bench = Benchmark()
    for e in entries:
        pred_path = Path(results) / e.name / "tracks.csv"
        if e.gt is None:
            bench.not_scored[e.name] = "no ground truth (gt) in the manifest"
        elif not pred_path.is_file():
            bench.not_scored[e.name] = f"{pred_path}: no such file (not processed, or its run failed: see batch.json)"
        else:
            try:
                pred = read(pred_path, kind=kind, fps=fps)
                gt = read(e.gt, kind=pred.kind, fps=fps, body_model=body_model)
                result = evaluate(gt, pred, gate_m=gate_m, hota_scale_m=hota_scale_m, iou_threshold=iou_threshold)
            except ValueError as err:  # InputError / TrackFormatError name the file; evaluate's own say what
                bench.not_scored[e.name] = str(err)
                continue
            bench.results[e.name] = result
            bench.sequences[e.name] = summary_json(result)
    if bench.sequences:
        bench.combined = combine(bench.sequences)
    bench.settings = {
        "manifest": str(Path(manifest).resolve()), "manifest_sha256": _sha256(manifest), "results": str(Path(results).resolve()),
        "gate_m": gate_m, "hota_scale_m": hota_scale_m, "iou_threshold": iou_threshold, "fps": fps, "kind": kind or "auto",
        "body_model": str(body_model) if body_model else None,
        "alphas": [round(a, 2) for a in np.arange(0.05, 0.99, 0.05)],
        "code_version": code_version(), "command": "sportcap " + shlex.join(sys.argv[1:]) if sys.argv[1:] else None,
    }
    return bench


def _sha256(path) -> str | None:
    p = Path(path)
    return hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None


def code_version() -> str:
    """`git describe --always --dirty` of the checkout sportcap runs from, else the package version."""
    try:
        done = subprocess.run(["git", "describe", "--always", "--dirty", "--tags"], check=False, capture_output=True, text=True,
                              timeout=5, cwd=Path(sportcap.__file__).parent)
        if done.returncode == 0 and done.stdout.strip():
            return f"{sportcap.__version__} ({done.stdout.strip()})"
    except (OSError, subprocess.SubprocessError):
        pass
    return sportcap.__version__


def rows(bench: Benchmark) -> list[tuple[str, dict]]:
    """(name, summary) per sequence, then (COMBINED, combined)."""
    return [*bench.sequences.items(), *([(COMBINED, bench.combined)] if bench.combined else [])]


def write(bench: Benchmark, out: str | os.PathLike) -> list[Path]:
    """metrics.json, metrics.csv, report.md with its PNGs, report.html into `out` (each written
    under a temporary name and renamed); returns the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figures = {"hota": _png(_hota_figure(bench)), "bars": _png(_bars_figure(bench))}
    files = {out / "metrics.json": json.dumps(bench.json(), indent=1).encode()}
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["sequence", *CSV_KEYS])
    for name, s in rows(bench):
        w.writerow([name, *("" if s[k] is None else s[k] for k in CSV_KEYS)])
    files[out / "metrics.csv"] = buf.getvalue().encode()
    for name, png in figures.items():
        files[out / f"report_{name}.png"] = png
    files[out / "report.md"] = markdown(bench, {k: f"report_{k}.png" for k in figures}).encode()
    files[out / "report.html"] = html_report(bench, figures).encode()
    for path, data in files.items():
        with atomic_path(path) as tmp:
            tmp.write_bytes(data)
    return list(files)


def _fmt(v) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{v:.4f}" if math.isfinite(v) else "n/a"


def errors(result: dict) -> dict:
    """One sequence's error summary: its misses, false positives and switches as shares of its GT
    detections (what MOTA lost to each), and the three seconds with the most errors."""
    pf = result["per_frame"]
    gt = max(result["num_objects"], 1)
    per_frame = np.asarray(pf["misses"]) + np.asarray(pf["false_positives"]) + np.asarray(pf["switches"])
    ts = np.asarray(pf["timestamps_ns"], np.int64)
    second = (ts - ts[0]) // 1_000_000_000 if ts.size else ts
    by_second = np.bincount(second, weights=per_frame) if ts.size else np.zeros(0)
    worst = [(int(s), int(by_second[s])) for s in np.argsort(-by_second, kind="stable")[:3] if by_second[s] > 0]
    return {"misses": result["num_misses"] / gt, "false_positives": result["num_false_positives"] / gt,
            "switches": result["num_switches"] / gt, "worst_seconds": worst,
            "mostly_lost": result["mostly_lost"], "gt_tracks": result["num_unique_objects"],
            "frames_without_prediction": result["num_gt_frames_without_pred"], "frames_dropped": result["num_pred_frames_dropped"]}


def _error_lines(bench: Benchmark) -> list[str]:
    lines = []
    for name, r in bench.results.items():
        e = errors(r)
        worst = ", ".join(f"{s}-{s + 1} s ({n})" for s, n in e["worst_seconds"]) or "none"
        lines.append(f"{name}: MOTA lost {100 * e['misses']:.1f} % to misses, {100 * e['false_positives']:.1f} % to false "
                     f"positives, {100 * e['switches']:.2f} % to identity switches; {e['mostly_lost']} of {e['gt_tracks']} "
                     f"ground-truth tracks mostly lost; {e['frames_without_prediction']} ground-truth frames without a "
                     f"prediction frame; most errors in {worst}")
    return lines + [f"{name}: not scored: {why}" for name, why in bench.not_scored.items()]


def _settings_lines(bench: Benchmark) -> list[str]:
    s = bench.settings
    kind = bench.combined["kind"] if bench.combined else s["kind"]
    match = (f"points on the ground plane: CLEAR and IDF1 match within {s['gate_m']:g} m (inclusive), HOTA similarity "
             f"max(0, 1 - d / {s['hota_scale_m']:g} m)") if kind == "points" else \
        f"2D boxes: CLEAR and IDF1 match at IoU >= {s['iou_threshold']:g}, HOTA similarity IoU"
    return [
        (f"Matching: {match}; HOTA averaged over alpha = {s['alphas'][0]:g}, {s['alphas'][1]:g}, ..., {s['alphas'][-1]:g} "
         f"({len(s['alphas'])} thresholds); MOTChallenge text read at {s['fps']:g} frames per second."),
        ("Combined as TrackEval's combine_sequences: HOTA counts summed per alpha, AssA / AssRe / AssPr / LocA weighted "
         "by HOTA true positives; CLEAR and identity metrics from the summed counts (motmetrics' OVERALL row)."),
        f"Manifest: {s['manifest']} (sha256 {s['manifest_sha256']}); results: {s['results']}.",
        f"Code version: sportcap {s['code_version']}.",
        *([f"Command: `{s['command']}`"] if s["command"] else []),
    ]


def markdown(bench: Benchmark, pngs: dict[str, str]) -> str:
    head = "| sequence | " + " | ".join(_LABEL[k] for k in REPORT_KEYS) + " |"
    table = [head, "|---" + "|---:" * len(REPORT_KEYS) + "|"]
    table += [f"| {'**' + n + '**' if n == COMBINED else n} | " + " | ".join(_fmt(s[k]) for k in REPORT_KEYS) + " |"
              for n, s in rows(bench)]
    return "\n".join([
        "# Tracking benchmark", "",
        f"{len(bench.sequences)} sequences scored" + (f", {len(bench.not_scored)} not scored" if bench.not_scored else "") + ".", "",
        *table, "",
        "## HOTA over the localisation threshold alpha", "", f"![HOTA against alpha per sequence]({pngs['hota']})", "",
        "## Detection and association accuracy", "", f"![DetA and AssA per sequence]({pngs['bars']})", "",
        "## Errors per sequence", "", *(f"- {ln}" for ln in _error_lines(bench)), "",
        "## Settings", "", *(f"- {ln}" for ln in _settings_lines(bench)), "",
    ])


def html_report(bench: Benchmark, pngs: dict[str, bytes]) -> str:
    esc = html.escape
    img = lambda k, alt: f'<img alt="{alt}" src="data:image/png;base64,{base64.b64encode(pngs[k]).decode()}">'
    head = "".join(f"<th>{esc(_LABEL[k])}</th>" for k in REPORT_KEYS)
    body = "".join(f'<tr{" class=c" if n == COMBINED else ""}><td>{esc(n)}</td>' + "".join(f"<td>{_fmt(s[k])}</td>" for k in REPORT_KEYS)
                   + "</tr>" for n, s in rows(bench))
    items = lambda lines: "<ul>" + "".join(f"<li>{esc(ln)}</li>" for ln in lines) + "</ul>"
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>Tracking benchmark</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}}td:first-child{{text-align:left}}tr.c{{font-weight:bold}}
img{{max-width:100%}}</style></head><body>
<h1>Tracking benchmark</h1>
<p>{len(bench.sequences)} sequences scored{f", {len(bench.not_scored)} not scored" if bench.not_scored else ""}.</p>
<table><tr><th>sequence</th>{head}</tr>{body}</table>
<h2>HOTA over the localisation threshold alpha</h2>{img("hota", "HOTA against alpha per sequence")}
<h2>Detection and association accuracy</h2>{img("bars", "DetA and AssA per sequence")}
<h2>Errors per sequence</h2>{items(_error_lines(bench))}
<h2>Settings</h2>{items(_settings_lines(bench))}
</body></html>
"""


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})  # no version stamp: same scores, same bytes
    return buf.getvalue()


def _hota_figure(bench: Benchmark):
    from sportcap.evaluate.report import _figure

    fig = _figure(6, 4)
    ax = fig.add_subplot()
    for name, s in rows(bench):
        style = {"color": "k", "lw": 2.5} if name == COMBINED else {"lw": 1.2}
        ax.plot(s["alphas"], s["hota_alpha"]["HOTA"], label=f"{name} ({s['hota']:.3f})", **style)
    ax.set_xlabel("alpha (localisation threshold)")
    ax.set_ylabel("HOTA")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.legend(loc="lower left", fontsize=8)
    return fig


def _bars_figure(bench: Benchmark):
    from sportcap.evaluate.report import _figure

    items = rows(bench)
    fig = _figure(max(5.0, 0.9 * len(items) + 2), 3.5)
    ax = fig.add_subplot()
    x = np.arange(len(items))
    for off, key, colour in ((-0.2, "deta", "tab:blue"), (0.2, "assa", "tab:green")):
        ax.bar(x + off, [s[key] or 0.0 for _, s in items], 0.4, label=_LABEL[key], color=colour)
    ax.set_xticks(x, [n for n, _ in items], rotation=30, ha="right", fontsize=8)
    ax.set_ylim(0, 1.02)
    ax.legend(loc="upper right")
    return fig


def table(bench: Benchmark) -> str:
    """The terminal's table: a row per sequence and COMBINED."""
    keys = ("hota", "deta", "assa", "mota", "idf1", "num_switches")
    w = max([len(n) for n, _ in rows(bench)] + [8])
    lines = [f"{'sequence':{w}s} " + " ".join(f"{_LABEL[k]:>8s}" for k in keys)]
    lines += [f"{n:{w}s} " + " ".join(f"{_fmt(s[k]):>8s}" for k in keys) for n, s in rows(bench)]
    return "\n".join(lines + [f"{n}: not scored: {why}" for n, why in bench.not_scored.items()])


def main_manifest(args) -> int:
    """`sportcap eval --manifest M --results R` from eval's parsed arguments; 1 when any entry
    with ground truth could not be scored."""
    from sportcap.batch.manifest import ManifestError

    try:
        bench = score_manifest(args.manifest, args.results, gate_m=args.gate, hota_scale_m=args.hota_scale,
                               iou_threshold=args.iou, fps=args.fps, kind=None if args.kind == "auto" else args.kind,
                               body_model=args.body_model)
    except ManifestError as e:
        for problem in e.problems:
            print(f"sportcap eval: {problem}", file=sys.stderr)
        return 1
    except ValueError as e:  # the sequences cannot be combined
        print(f"sportcap eval: {args.manifest}: {e}", file=sys.stderr)
        return 1
    out = Path(args.out) if args.out else Path(args.results) / "benchmark"
    if bench.sequences:
        try:
            written = write(bench, out)
        except OSError as e:
            print(f"sportcap eval: {out}: cannot write the benchmark ({e.strerror or e})", file=sys.stderr)
            return 1
    print(json.dumps(bench.json(), indent=1) if args.json else table(bench))
    failed = [n for n, why in bench.not_scored.items() if not why.startswith("no ground truth")]
    for name in failed:
        print(f"sportcap eval: {name}: {bench.not_scored[name]}", file=sys.stderr)
    if not bench.sequences:
        print(f"sportcap eval: {args.manifest}: no sequence could be scored", file=sys.stderr)
        return 1
    if not args.json:
        print(f"wrote {', '.join(p.name for p in written)} in {out}")
    return 1 if failed else 0


def main_pose_manifest(args) -> int:
    """`sportcap eval-pose --manifest M --results R`: every entry's RESULTS/<name>/bodies.npz
    against its gt.npz, and the sequences combined by player-frames (each sequence weighs by the
    player-frames it scored). Writes pose_metrics.json ({"sequences", "combined", "not_scored"}),
    pose_metrics.csv (a row per sequence and COMBINED: the "all" and within-30 m means) and
    pose_report.md (the combined breakdown table) to --out (default RESULTS/benchmark)."""
    from sportcap.batch.manifest import ManifestError, load_manifest
    from sportcap.evaluate import pose

    try:
        entries = load_manifest(args.manifest, check_logs=False)
    except ManifestError as e:
        for problem in e.problems:
            print(f"sportcap eval-pose: {problem}", file=sys.stderr)
        return 1
    frames, not_scored = {}, {}
    for e in entries:
        if e.gt is None:
            not_scored[e.name] = "no ground truth (gt) in the manifest"
            continue
        try:
            frames[e.name] = pose.score_files(e.gt, Path(args.results) / e.name, args.gate)
        except ValueError as err:  # PoseEvalError, BodiesFormatError: one line naming the file
            not_scored[e.name] = str(err)
    failed = [n for n, why in not_scored.items() if not why.startswith("no ground truth")]
    for name in failed:
        print(f"sportcap eval-pose: {name}: {not_scored[name]}", file=sys.stderr)
    if not frames:
        print(f"sportcap eval-pose: {args.manifest}: no sequence could be scored", file=sys.stderr)
        return 1
    doc = {"sequences": {n: pose.summarise(f) for n, f in frames.items()},
           "combined": pose.summarise(pose.combine_player_frames(list(frames.values()))), "not_scored": not_scored}
    out = Path(args.out) if args.out else Path(args.results) / "benchmark"
    headline = f"within_{pose.HEADLINE_M:g}m"
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["sequence", "player_frames", *pose.METRICS, *(f"{m}_{headline}" for m in pose.METRICS)])
    for name, s in [*doc["sequences"].items(), (COMBINED, doc["combined"])]:
        w.writerow([name, s["player_frames"], *("" if s["all"][m] is None else s["all"][m] for m in pose.METRICS),
                    *("" if s[headline][m] is None else s[headline][m] for m in pose.METRICS)])
    text = (f"# Pose benchmark\n\n{len(frames)} sequences, combined by player-frames (code version sportcap "
            f"{code_version()}, gate {args.gate:g} m).\n\n" + pose.format_table(doc["combined"]) + "\n")
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name, data in (("pose_metrics.json", json.dumps(doc, indent=1)), ("pose_metrics.csv", buf.getvalue()),
                           ("pose_report.md", text)):
            with atomic_path(out / name) as tmp:
                tmp.write_text(data)
    except OSError as e:
        print(f"sportcap eval-pose: {out}: cannot write the benchmark ({e.strerror or e})", file=sys.stderr)
        return 1
    print(json.dumps(doc) if args.json else buf.getvalue() + f"wrote pose_metrics.json, pose_metrics.csv, pose_report.md in {out}")
    return 1 if failed else 0
