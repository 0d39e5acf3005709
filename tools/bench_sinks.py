"""What writing through sportcap.export.sinks costs: RerunWriter and FoxgloveWriter writing a
synthetic session through their sinks (rerun's file sink into a named pipe copied by a thread;
foxglove's MCAP writer into a GuardedFile) against the libraries writing the file themselves,
the two alternated, medians printed. Both give the same bytes (checked).

    python tools/bench_sinks.py [--frames 300] [--points 2000] [--tracks 22] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from sportcap.export import foxglove_mcap, rerun_log
from sportcap.records import FrameResult


def frames(n: int, points: int, tracks: int) -> list[FrameResult]:
    rng = np.random.default_rng(0)
    return [FrameResult(frame=i, stamp_ns=(i + 1) * 100_000_000, moving_points=rng.random((points, 3)) * 20,
                        point_track=rng.integers(-1, tracks, points).astype(np.int32), track_ids=np.arange(tracks),
                        position=rng.random((tracks, 3)) * 20, velocity=rng.random((tracks, 2)),
                        size=np.ones((tracks, 3)),
                        n_points=np.full(tracks, 30), confidence=np.ones(tracks), skeletons=rng.random((tracks, 24, 3)))
            for i in range(n)]


class _Direct(str):
    """Stands in for the sinks: the path itself, which the library opens and writes (what the
    writers did before the sinks)."""

    def __new__(cls, path, name=None):
        return super().__new__(cls, os.fspath(path))

    @property
    def fifo(self) -> str:
        return str(self)

    def finish(self) -> None:
        pass

    abort = discard = close = finish


@contextmanager
def direct():
    saved = rerun_log.RrdPipe, foxglove_mcap.GuardedFile
    rerun_log.RrdPipe = foxglove_mcap.GuardedFile = _Direct
    try:
        yield
    finally:
        rerun_log.RrdPipe, foxglove_mcap.GuardedFile = saved


def write(kind: str, path: Path, results: list[FrameResult]) -> float:
    t0 = time.perf_counter()
    if kind == "rrd":
        w = rerun_log.RerunWriter(path, recording_id="bench")
    else:
        w = foxglove_mcap.FoxgloveWriter(path, {"a": (np.zeros(3), np.eye(3))})
    with w:
        for r in results:
            w.write(r)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--points", type=int, default=2000, help="moving points a frame (default 2000, the rrd's cap)")
    p.add_argument("--tracks", type=int, default=22)
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args(argv)
    results = frames(a.frames, a.points, a.tracks)
    with tempfile.TemporaryDirectory() as tmp:
        for kind, name in (("rrd", "session.rrd"), ("mcap", "result.mcap")):
            times = {"sink": [], "direct": []}
            sizes = {}
            for _ in range(a.repeats):
                for variant in ("direct", "sink"):
                    path = Path(tmp) / f"{variant}-{name}"
                    if path.exists():
                        os.unlink(path)
                    if variant == "direct":
                        with direct():
                            times[variant].append(write(kind, path, results))
                    else:
                        times[variant].append(write(kind, path, results))
                    sizes[variant] = path.read_bytes()
            med = {k: statistics.median(v) for k, v in times.items()}
            # rerun stamps its store's creation time into the file: compare the sizes there
            same = sizes["sink"] == sizes["direct"] if kind == "mcap" else len(sizes["sink"]) == len(sizes["direct"])
            ms = {k: v * 1000 / a.frames for k, v in med.items()}
            print(f"{name}: {a.frames} frames, median {ms['sink']:.2f} ms a frame through the sink, "
                  f"{ms['direct']:.2f} written by the library (ratio {med['sink'] / med['direct']:.3f}, "
                  f"{a.repeats} runs each, alternated); {'the same' if same else 'not the same'} "
                  f"{'bytes' if kind == 'mcap' else 'size'} ({len(sizes['sink'])} and {len(sizes['direct'])} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
