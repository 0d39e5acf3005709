"""Track tables: sportcap `tracks.csv` and MOTChallenge-3D text, and readers of both.

`tracks.csv` (what `sportcap.evaluate` reads back): a header, then one row per confirmed track per
frame, `frame,timestamp_ns,track_id,x,y,z,vx,vy,length,width,height,n_points,confidence`, frames
0-based, metres and m/s to 4 decimals. MOTChallenge-3D: `frame,id,-1,-1,-1,-1,conf,x,y,z`,
frames 1-based, no header (the four -1 are the unused 2D box). `FrameResult.frame` is the log's
time slot (sportcap.pipeline numbers frames so), so frames lost to damage leave a gap in both
files: MOT text, which has no times, keeps each frame at its time.
"""

from __future__ import annotations

import numpy as np

from sportcap.errors import InputError
from sportcap.export import AtomicFileWriter
from sportcap.records import FrameResult

TRACKS_CSV_COLUMNS = ("frame", "timestamp_ns", "track_id", "x", "y", "z", "vx", "vy",
                      "length", "width", "height", "n_points", "confidence")
MOT_COLUMNS = ("frame", "id", "bb_left", "bb_top", "bb_width", "bb_height", "conf", "x", "y", "z")
_INT_COLUMNS = {"frame", "timestamp_ns", "track_id", "n_points", "id"}


class _TextWriter(AtomicFileWriter):
    def __init__(self, path, header: str | None):
        super().__init__(path)
        self._file = open(self._tmp, "x", encoding="ascii", newline="\n")
        if header is not None:
            self._file.write(header + "\n")
        self._last: tuple[int, int] | None = None

    def _check_order(self, result: FrameResult) -> None:
        # Frames and stamps must go forward: the track readers reject a file where they do not.
        if self._last is not None and not (result.frame > self._last[0] and result.stamp_ns > self._last[1]):
            raise ValueError(f"{self.path}: frame {result.frame} at {result.stamp_ns} ns does not follow "
                             f"frame {self._last[0]} at {self._last[1]} ns")
        self._last = (result.frame, result.stamp_ns)

    def _finish(self) -> None:
        self._file.close()

    def _discard(self) -> None:
        try:
            self._file.close()
        except OSError:  # the buffer's last write, on the way out of a failure (disk full)
            pass


class TracksCsvWriter(_TextWriter):
    """Streams `tracks.csv`, one row per confirmed track per frame.

        with TracksCsvWriter("out/tracks.csv") as w:
            for result in results:
                w.write(result)
    """

    def __init__(self, path):
        super().__init__(path, ",".join(TRACKS_CSV_COLUMNS))

    def write(self, result: FrameResult) -> None:
        """Append one frame's tracks (none is fine). ValueError if frame or stamp does not
        increase; nothing is written then."""
        self._check_open()
        self._check_order(result)
        head = f"{int(result.frame)},{int(result.stamp_ns)},"
        p, v, s = (np.asarray(a, dtype=np.float64).reshape(-1, n) for a, n in
                   ((result.position, 3), (result.velocity, 2), (result.size, 3)))
        rows = zip(np.asarray(result.track_ids).tolist(), p.tolist(), v.tolist(), s.tolist(),
                   np.asarray(result.n_points).tolist(), np.asarray(result.confidence, dtype=np.float64).tolist())
        self._file.write("".join(
            f"{head}{tid},{x:.4f},{y:.4f},{z:.4f},{vx:.4f},{vy:.4f},{ln:.4f},{w:.4f},{h:.4f},{int(n)},{c:.4f}\n"
            for tid, (x, y, z), (vx, vy), (ln, w, h), n, c in rows
        ))


class MotWriter(_TextWriter):
    """Streams MOTChallenge-3D text, `frame,id,-1,-1,-1,-1,conf,x,y,z` with frame = result.frame + 1."""

    def __init__(self, path):
        super().__init__(path, None)

    def write(self, result: FrameResult) -> None:
        """Append one frame's tracks. ValueError if frame or stamp does not increase."""
        self._check_open()
        self._check_order(result)
        head = f"{int(result.frame) + 1},"
        p = np.asarray(result.position, dtype=np.float64).reshape(-1, 3)
        rows = zip(np.asarray(result.track_ids).tolist(), np.asarray(result.confidence, dtype=np.float64).tolist(),
                   p.tolist())
        self._file.write("".join(f"{head}{tid},-1,-1,-1,-1,{c:.4f},{x:.4f},{y:.4f},{z:.4f}\n"
                                 for tid, c, (x, y, z) in rows))


def _read_columns(path, names: tuple[str, ...] | None) -> dict[str, np.ndarray]:
    with open(path, encoding="ascii") as f:
        lines = [ln.rstrip("\n") for ln in f if ln.strip()]
    if names is None:
        if not lines:
            raise InputError(f"{path}: empty, not even a header")
        names, lines = tuple(lines[0].split(",")), lines[1:]
    cells = np.array([ln.split(",") for ln in lines], dtype=str).reshape(len(lines), len(names))
    # int64 straight from the text: epoch nanoseconds do not survive a float64.
    return {n: cells[:, i].astype(np.int64 if n in _INT_COLUMNS else np.float64) for i, n in enumerate(names)}


def read_tracks_csv(path) -> dict[str, np.ndarray]:
    """`tracks.csv` -> {column: (R,) array} for the R rows, int64 for frame, timestamp_ns,
    track_id and n_points, float64 for the rest. ValueError if a row is short or long."""
    return _read_columns(path, None)


def read_mot(path) -> dict[str, np.ndarray]:
    """MOTChallenge text -> {column: (R,) array}, columns `MOT_COLUMNS` (frame and id int64, 1-based frames)."""
    return _read_columns(path, MOT_COLUMNS)
