"""Import mocap files and folders into motion clips: find files, read, retarget, attach metadata."""

from __future__ import annotations

import csv
import os
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

from sportcap.motion.library import MotionClip
from sportcap.motion.sources import MotionFormatError, load_source

MOCAP_SUFFIXES = {".bvh", ".txt"}


@dataclass(frozen=True)
class ImportFailure:
    path: str
    reason: str


def find_files(paths: list[str | os.PathLike]) -> list[Path]:
    """Mocap files named directly, or found under folders (BVH and DeepMimic .txt), sorted.

    In folders, folders with a leading underscore (DeepMimic's `_character/`) hold rigs, not
    motion, and a .txt file counts only if it opens like DeepMimic's JSON (licences, notes).
    A file named directly is always tried, so a bad one is reported rather than skipped.
    """
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            for f in sorted(p.rglob("*")):
                rel = f.relative_to(p).parts
                if f.is_file() and f.suffix.lower() in MOCAP_SUFFIXES and not any(x.startswith("_") for x in rel[:-1]):
                    if f.suffix.lower() == ".bvh" or _looks_like_json(f):
                        out.append(f)
        else:
            out.append(p)
    return out


def _looks_like_json(path: Path) -> bool:
    with open(path, "rb") as f:
        return f.read(256).lstrip()[:1] == b"{"


def manifest_for(path: Path) -> dict[str, dict]:
    """Rows of the nearest MANIFEST.tsv above `path` (CMU layout), keyed by absolute file path."""
    for folder in path.resolve().parents:
        m = folder / "MANIFEST.tsv"
        if m.is_file():
            return _read_manifest(m)
    return {}


@lru_cache(maxsize=8)
def _read_manifest(m: Path) -> dict[str, dict]:
    with open(m, newline="") as f:
        rows = csv.DictReader(f, delimiter="\t")
        return {str((m.parent / r["path"]).resolve()): r for r in rows if r.get("path")}


def import_file(path: Path, fps: float, body_path: str | None = None) -> MotionClip:
    """One file to one clip (raises MotionFormatError on bad input)."""
    import torch

    from sportcap.body.model import load_body_model
    from sportcap.motion.retarget import retarget

    torch.set_num_threads(1)
    clip = retarget(load_source(path), load_body_model(body_path), fps=fps)
    row = manifest_for(path).get(str(path.resolve()))
    if row:
        clip = replace(
            clip, trial=row["cmu_trial"], description=row["description"],
            tags=tuple(t for t in row["tags"].split(",") if t), source=row["path"],
        )
    return clip


def _safe(args) -> MotionClip | ImportFailure:
    path, fps, body_path = args
    try:
        return import_file(path, fps, body_path)
    except MotionFormatError as e:
        return ImportFailure(str(path), str(e))
    except (OSError, ValueError) as e:
        return ImportFailure(str(path), f"{path}: {e}")


def import_paths(paths, fps: float = 30.0, jobs: int = 1, body_path: str | None = None) -> Iterator[MotionClip | ImportFailure]:
    """Yield a clip or a failure per file, in file order; `jobs` > 1 uses worker processes."""
    work = [(f, fps, body_path) for f in find_files(paths)]
    if jobs <= 1:
        yield from map(_safe, work)
        return
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        yield from pool.map(_safe, work)
