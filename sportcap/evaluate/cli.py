"""`sportcap eval`: score a tracker's output against ground truth from the command line."""

from __future__ import annotations

import argparse
import json
import sys

from sportcap.atomic import check_not_inputs
from sportcap.errors import InputError, OutputError
from sportcap.evaluate.combine import sequences_asked
from sportcap.evaluate.mot import evaluate
from sportcap.evaluate.report import summary_json, write_report
from sportcap.evaluate.tracks_io import TrackFormatError, check_roles, read


def _positive(s: str) -> float:
    v = float(s)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be positive, not {s}")
    return v


def _fraction(s: str) -> float:
    v = float(s)
    if not 0 < v <= 1:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], not {s}")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sportcap eval",
        description="Score predicted tracks against ground truth: CLEAR MOT (MOTA, MOTP), IDF1 and HOTA. "
        "Files: MOTChallenge text, tracks.csv (frame, timestamp_ns, track_id, x, y, z) or WorldPose .npz.",
    )
    p.add_argument("--gt", help="ground-truth file (MOTChallenge .txt, tracks.csv or WorldPose .npz)")
    p.add_argument("--pred", help="predicted tracks (MOTChallenge .txt or tracks.csv)")
    p.add_argument("--manifest", help="instead of --gt and --pred: every sequence of a batch manifest (its entries' gt) "
                   "against RESULTS/<name>/tracks.csv, each scored and all combined as TrackEval does")
    p.add_argument("--results", help="with --manifest: the `sportcap batch` output folder")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON instead of a table")
    p.add_argument("--out", metavar="REPORT.md", help="also write a markdown report with PNG plots beside it; with --manifest, "
                   "the folder for metrics.json, metrics.csv, report.md and report.html (default RESULTS/benchmark)")
    p.add_argument("--gate", type=_positive, default=1.0, metavar="M",
                   help="largest ground-plane distance, in metres, that CLEAR/IDF1 count as a match (inclusive; default 1.0)")
    p.add_argument("--hota-scale", type=_positive, default=2.0, metavar="M",
                   help="distance, in metres, at which HOTA's point similarity 1 - d / scale reaches 0 (default 2.0)")
    p.add_argument("--iou", type=_fraction, default=0.5,
                   help="smallest IoU that CLEAR/IDF1 count as a match, for 2D boxes (default 0.5)")
    p.add_argument("--fps", type=_positive, default=10.0,
                   help="frame rate of MOTChallenge text files, which carry no timestamps (default 10)")
    p.add_argument("--body-model", metavar="PATH",
                   help="body model for .npz ground truth without joints, whose pelvis is J0(betas) + transl: "
                   "official SMPL .npz/.pkl for WorldPose's SMPL betas (default: the built-in model)")
    p.add_argument("--kind", choices=("auto", "points", "boxes"), default="auto",
                   help="score 3D points or 2D boxes of MOTChallenge files; auto: what the prediction holds (default)")
    p.add_argument("--physical", action="store_true",
                   help="score a result folder's physical, body and team metrics instead (`sportcap eval --physical --help`)")
    return p


def main_eval(argv: list[str] | None = None) -> int:
    """Run `sportcap eval` with `argv` (without the program name); returns the exit status."""
    if argv is not None and "--physical" in argv:  # its own options (evaluate/physical.py)
        from sportcap.evaluate.physical import main_physical

        return main_physical([a for a in argv if a != "--physical"])
    parser = build_parser()
    args = parser.parse_args(argv)
    if sequences_asked(parser, args):
        from sportcap.evaluate.benchmark import main_manifest

        return main_manifest(args)
    try:
        check_not_inputs([args.out] if args.out else [], [args.gt, args.pred, args.body_model])
        check_roles(args.gt, args.pred)
        kind = None if args.kind == "auto" else args.kind
        pred = read(args.pred, kind=kind, fps=args.fps)
        gt = read(args.gt, kind=pred.kind, fps=args.fps, body_model=args.body_model)  # the ground truth is read the way the prediction is
        result = evaluate(gt, pred, gate_m=args.gate, hota_scale_m=args.hota_scale, iou_threshold=args.iou)
    except (TrackFormatError, OutputError) as e:
        print(f"sportcap eval: {e}", file=sys.stderr)
        return 1
    except InputError as e:  # the two files together: no common time, different kinds
        print(f"sportcap eval: {args.pred} against {args.gt}: {e}", file=sys.stderr)
        return 1
    if args.out:
        try:
            write_report(result, gt, pred, args.out)
        except OSError as e:
            print(f"sportcap eval: {args.out}: cannot write the report ({e.strerror or e})", file=sys.stderr)
            return 1
    summary = summary_json(result)
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(_table(summary))
    return 0


def _table(s: dict) -> str:
    f = lambda v: "n/a" if v is None else (f"{v:d}" if isinstance(v, int) else f"{v:.4f}")  # noqa: E731
    rows = [
        ("HOTA", s["hota"]), ("DetA", s["deta"]), ("AssA", s["assa"]), ("LocA", s["locA"]),
        ("MOTA", s["mota"]), ("MOTP", s["motp"]), ("IDF1", s["idf1"]), ("IDSW", s["num_switches"]),
        ("FP", s["num_false_positives"]), ("FN", s["num_misses"]), ("MT", s["mostly_tracked"]),
        ("ML", s["mostly_lost"]), ("Frames", s["num_frames"]),
    ]
    lines = [f"{name:8s} {f(v):>10s}" for name, v in rows]
    if s["num_pred_frames_dropped"]:
        lines.append(f"{s['num_pred_frames_dropped']} prediction frames had no ground truth within tolerance and were not scored")
    return "\n".join(lines)
