"""Streaming writers of the pipeline's per-frame results.

`sportcap.records.FrameResult` is one frame's output; each writer takes them one at a time with `write` and keeps
memory flat however long the session:

- `tables.TracksCsvWriter` (`tracks.csv`) and `tables.MotWriter` (MOTChallenge-3D text);
- `rerun_log.RerunWriter` (`session.rrd`, with its viewer layout, for the Rerun viewer;
  `rerun_teams` adds its team layer, analytics.rrd);
- `foxglove_mcap.FoxgloveWriter` (`result.mcap`, foxglove schemas, for Foxglove);
- `bodies.BodiesWriter` (`bodies.npz`, the captured bodies keyed by track, WorldPose-style).

Every writer is a context manager that writes under a hidden temporary name in the target's folder
and renames it onto the target only on a clean `close()`; an exception inside `with` removes it, so
a file at the target path is always complete. A write error while finishing (disk full) is an
OutputError naming the target and the OS error; `sinks` makes the viewer libraries' writers
report theirs so too. `sportcap.atomic.ResultSet` commits a folder of them as a whole. `RerunWriter` and `FoxgloveWriter` are imported on
first use (rerun alone takes half a second to import).
"""

from __future__ import annotations

import os
import secrets

import numpy as np

from sportcap.body.skeleton import NUM_JOINTS, PARENTS
from sportcap.errors import OutputError

# (23, 2) SMPL parent-child joint pairs: the bones drawn by both viewers.
SKELETON_PAIRS = np.array([(p, c) for c, p in enumerate(PARENTS.tolist()) if p >= 0], dtype=np.int32)

# Qualitative palette (Tableau 20 and two more); grey is "no track".
PALETTE = np.array([
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (188, 189, 34), (23, 190, 207), (174, 199, 232),
    (255, 187, 120), (152, 223, 138), (255, 152, 150), (197, 176, 213), (196, 156, 148),
    (247, 182, 210), (219, 219, 141), (158, 218, 229), (255, 215, 0), (0, 128, 128),
], dtype=np.uint8)
NO_TRACK_COLOR = np.array((150, 150, 150), dtype=np.uint8)


def track_colors(ids: np.ndarray) -> np.ndarray:
    """(N,) integer ids -> (N, 3) uint8 RGB, the same for an id in every writer and every run;
    negative ids (no track) are grey."""
    ids = np.asarray(ids, dtype=np.int64)
    # Fibonacci hashing: consecutive ids (the tracker counts up) spread evenly over the palette,
    # any 10 in a row all different.
    h = (ids.astype(np.uint64) * np.uint64(2654435761)) & np.uint64(0xFFFFFFFF)
    slot = (h * np.uint64(len(PALETTE))) >> np.uint64(32)
    out = PALETTE[slot.astype(np.intp)]
    out[ids < 0] = NO_TRACK_COLOR
    return out


class AtomicFileWriter:
    """Base of the writers: a hidden temporary file beside `path`, renamed onto it by `close()`.

    Subclasses write to `self._tmp` and implement `_finish()` (flush and close what writes the
    file) and `_discard()` (close it on the way out of a failure: best not to raise).
    """

    def __init__(self, path):
        self.path = os.fspath(path)
        folder, base = os.path.split(os.path.abspath(self.path))
        self._tmp = os.path.join(folder, f".{base}.{os.getpid()}-{secrets.token_hex(4)}.tmp")
        self._open = True

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def _check_open(self) -> None:
        if not self._open:
            raise ValueError(f"{self.path}: the writer is closed")

    def close(self) -> None:
        """Finish the file and rename it onto `path` (fsync first, so a crash right after leaves
        either the old file or the complete new one). Idempotent."""
        if not self._open:
            return
        try:
            self._finish()
            fd = os.open(self._tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(self._tmp, self.path)
        except OSError as e:  # disk full, ...: one line naming the file, the OS error's own words
            self.abort()
            raise OutputError(f"{self.path}: {e.strerror or e}") from None
        except BaseException:
            self.abort()
            raise
        self._open = False

    def abort(self) -> None:
        """Drop the file being written; `path` is left as it was. Idempotent."""
        try:
            if self._open:
                self._open = False
                self._discard()
        finally:
            try:
                os.unlink(self._tmp)
            except FileNotFoundError:
                pass

    def _finish(self) -> None:
        raise NotImplementedError

    def _discard(self) -> None:
        raise NotImplementedError


from sportcap.export.tables import MotWriter, TracksCsvWriter, read_mot, read_tracks_csv  # noqa: E402

_LAZY = {"RerunWriter": "sportcap.export.rerun_log", "FoxgloveWriter": "sportcap.export.foxglove_mcap",
         "BodiesWriter": "sportcap.export.bodies"}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "NUM_JOINTS", "SKELETON_PAIRS", "BodiesWriter", "FoxgloveWriter", "MotWriter", "RerunWriter",
    "TracksCsvWriter", "read_mot", "read_tracks_csv", "track_colors",
]
