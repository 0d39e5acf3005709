"""The commands of the motion library and the network: motions import / list / render, train."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from sportcap.commands import refuse_overwriting


def _motions_import(args) -> int:
    from tqdm import tqdm

    from sportcap.motion import library
    from sportcap.motion.importer import ImportFailure, find_files, import_paths

    files = find_files(args.paths)
    refuse_overwriting([args.out], *files, args.body)
    if not files:
        print(f"sportcap motions import: no mocap files found in {' '.join(map(str, args.paths))}", file=sys.stderr)
        return 1
    clips, failures = [], []
    t0 = time.time()
    for r in tqdm(import_paths(args.paths, fps=args.fps, jobs=args.jobs, body_path=args.body), total=len(files), unit="file", desc="importing"):
        if isinstance(r, ImportFailure):
            failures.append(r)
            tqdm.write(f"error: {r.reason}", file=sys.stderr)
        else:
            clips.append(r)
    if args.mirror:
        clips += [library.mirror(c) for c in clips]
    if clips:
        library.write(args.out, clips)
    minutes = sum(c.duration_s for c in clips) / 60
    errs = sorted(c.retarget_error_mm for c in clips)
    med = errs[len(errs) // 2] if errs else float("nan")
    print(
        f"imported {len(clips)} clips ({minutes:.1f} min, median retarget error {med:.1f} mm) from {len(files)} files "
        f"in {time.time() - t0:.0f} s; {len(failures)} failed" + (f"; wrote {args.out}" if clips else "; nothing written")
    )
    return 1 if failures or not clips else 0


def _motions_list(args) -> int:
    from sportcap.motion import library

    clips = library.read(args.library or library.DEFAULT_LIBRARY)
    rows = [c.summary() for c in clips]
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print(f"{'name':14s} {'trial':8s} {'frames':>6s} {'fps':>5s} {'dur s':>6s} {'err mm':>6s}  tags")
    for r in rows:
        print(f"{r['name']:14s} {r['trial']:8s} {r['frames']:6d} {r['fps']:5.0f} {r['duration_s']:6.1f} {r['retarget_error_mm']:6.1f}  {','.join(r['tags'])}")
    print(f"{len(rows)} clips, {sum(r['duration_s'] for r in rows) / 60:.1f} min")
    return 0


def _find_clip(clips, name: str):
    for c in clips:
        if c.name == name or c.trial == name:
            return c
    raise SystemExit(f"sportcap: no clip named {name!r} (see `sportcap motions list`)")


def _motions_render(args) -> int:
    from sportcap.body.model import load_body_model
    from sportcap.motion import library
    from sportcap.motion.render import render

    refuse_overwriting([args.out], args.library or library.DEFAULT_LIBRARY, args.body)
    clip = _find_clip(library.read(args.library or library.DEFAULT_LIBRARY), args.clip)
    out = render(load_body_model(args.body), clip, args.out, n_frames=args.frames)
    print(f"wrote {out}")
    return 0


def _train(args) -> int:
    from sportcap.sparkle.train import TrainConfig, train

    overrides = []
    for item in args.set:
        key, eq, value = item.partition("=")
        if not eq or not key:
            print(f"sportcap train: --set {item!r}: expected KEY=VALUE (e.g. model.heads=8)", file=sys.stderr)
            return 2
        overrides.append((key, value))
    if args.steps is not None:
        overrides.append(("train.steps", str(args.steps)))
    cfg = TrainConfig.load(args.config, tuple(overrides))
    if args.restart_schedule and not args.init:
        print("sportcap train: --restart-schedule needs --init", file=sys.stderr)
        return 2
    from sportcap.device import resolve_device

    device = resolve_device(args.device) if args.device else None  # None: cuda where there is one, else cpu
    refuse_overwriting([Path(args.out) / n for n in ("last.pt", "model.pt", "log.jsonl", "val.json")], args.config, args.init)
    train(cfg, args.out, data_dir=args.data, resume=not args.restart, device=device, init=args.init,
          restart_schedule=args.restart_schedule)
    return 0


def add_parsers(sub) -> None:
    """motions (import, list, render), train."""
    m = sub.add_parser("motions", help="the motion library: import, list, render").add_subparsers(dest="action", required=True)
    mi = m.add_parser("import", help="retarget BVH / DeepMimic files or folders onto the body model into a library")
    mi.add_argument("paths", nargs="+", help="mocap files or folders (searched recursively for .bvh and DeepMimic .txt)")
    mi.add_argument("--out", required=True, type=Path, help="library file to write (.npz)")
    mi.add_argument("--fps", type=float, default=30.0, help="frame rate of the stored clips (default 30)")
    mi.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    mi.add_argument("--mirror", action="store_true", help="also store the left-right mirror of every clip")
    mi.add_argument("--body", default=None, help="body model file (default: the built-in model)")
    mi.set_defaults(func=_motions_import)
    ml = m.add_parser("list", help="print the clips of a library")
    ml.add_argument("--library", default=None, type=Path, help="library file (default: the built-in CMU library)")
    ml.add_argument("--json", action="store_true", help="print a JSON array, one object per clip")
    ml.set_defaults(func=_motions_list)
    mr = m.add_parser("render", help="draw a clip's posed mesh at a few frames to PNG")
    mr.add_argument("clip", help="clip name or CMU trial (e.g. 02_01)")
    mr.add_argument("--out", required=True, type=Path, help="PNG file to write")
    mr.add_argument("--library", default=None, type=Path, help="library file (default: built-in)")
    mr.add_argument("--frames", type=int, default=5, help="number of frames drawn (default 5)")
    mr.add_argument("--body", default=None, help="body model file (default: the built-in model)")
    mr.set_defaults(func=_motions_render)

    t = sub.add_parser("train", help="train Sparkle (or the direct-regression baseline) on simulated windows")
    t.add_argument("--config", default="cpu", help="model config: cpu, paper, direct (configs/model/) or a YAML path")
    t.add_argument("--out", required=True, help="run folder: data/ cache, last.pt (resumable), model.pt, log.jsonl, val.json")
    t.add_argument("--data", default=None, help="window cache folder to use or fill (default OUT/data); share it between runs")
    t.add_argument("--steps", type=int, default=None, help="override the config's training steps")
    t.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config value (dotted key, YAML value), e.g. --set model.swing_twist_init=false; repeatable")
    t.add_argument("--device", default=None, help="torch device (default: cuda when available, else cpu); "
                   "a named device that is not there is an error")
    t.add_argument("--restart", action="store_true", help="ignore OUT/last.pt instead of resuming from it")
    t.add_argument("--init", default=None, help="start from this checkpoint's weights and step count (fine-tuning; fresh optimiser)")
    t.add_argument("--restart-schedule", action="store_true",
                   help="with --init: count steps from 0 (fresh warm-up and cosine over --steps), e.g. after the anchors changed")
    t.set_defaults(func=_train)
