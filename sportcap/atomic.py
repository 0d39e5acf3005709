"""Write files under a temporary name and rename, so a crash never leaves a half file that looks whole."""

from __future__ import annotations

import os
import zipfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

NPZ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile)  # np.load on a missing, damaged or truncated .npz


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it replaces `path`, on error it is removed.

    The temporary name keeps the suffix (writers such as matplotlib pick the format from it).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def read_npz(path: str | os.PathLike, error: type[Exception], what: str) -> dict:
    """All arrays of an .npz, never unpickling; an unreadable file raises `error` naming it."""
    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except NPZ_ERRORS as e:
        raise error(f"{path}: not a readable {what} ({e})") from None


def check_shapes(data: dict, expected: dict, error: type[Exception], path) -> None:
    """Raise `error` naming `path` and the first array whose shape is not `expected[name]`, and
    when `timestamps_ns` (if expected) does not strictly increase."""
    import numpy as np

    for name, shape in expected.items():
        if data[name].shape != tuple(shape):
            raise error(f"{path}: {name} has shape {data[name].shape}, expected {tuple(shape)}")
    ts = data.get("timestamps_ns")
    if "timestamps_ns" in expected and len(ts) > 1 and np.any(np.diff(ts) <= 0):
        raise error(f"{path}: timestamps_ns do not increase")
