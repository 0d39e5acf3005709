"""CPU time and file size per frame of session.rrd's writer, against the writer of a git revision.

    python tools/bench_rerun_writer.py [--baseline HEAD] [--frames 300] [--players 22] [--repeats 3]

The frames are tests/test_export.py's synthetic ones (players running in circles, a skeleton
each every frame, 2,000 moving points); each repeat writes them once with this tree's RerunWriter
and once with the one in `--baseline` (its sportcap/export/rerun_log.py loaded from git, with
this tree's other modules), alternated. Printed: the median CPU milliseconds a frame
(time.process_time) and the file's kB a frame of each, and their ratio.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _writer_of(rev: str, folder: Path):
    source = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:sportcap/export/rerun_log.py"], check=True,
                            capture_output=True, text=True).stdout
    path = folder / "rerun_log_baseline.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("rerun_log_baseline", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.RerunWriter


def _run(writer, frames, path: Path) -> tuple[float, float]:
    t = time.process_time()
    with writer(path, None, np.array([[-52.5, -34], [52.5, 34]], np.float32)) as w:
        for r in frames:
            w.write(r)
    return (time.process_time() - t) / len(frames) * 1e3, path.stat().st_size / len(frames) / 1e3


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="HEAD", help="git revision of the baseline writer (default HEAD)")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--players", type=int, default=22)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "tests"))
    from test_export import synthetic

    from sportcap.export.rerun_log import RerunWriter

    frames = list(synthetic(args.frames, n_tracks=args.players, n_points=2000, skeleton_every=1))
    with tempfile.TemporaryDirectory(prefix="bench-rrd-") as tmp:
        tmp = Path(tmp)
        writers = {"this tree": RerunWriter, f"baseline {args.baseline}": _writer_of(args.baseline, tmp)}
        got: dict[str, list] = {k: [] for k in writers}
        for i in range(args.repeats):
            for name, writer in writers.items():
                got[name].append(_run(writer, frames, tmp / f"{i}-{len(got[name])}.rrd"))
                os.sync()
    rows = {k: (statistics.median(c for c, _ in v), statistics.median(s for _, s in v)) for k, v in got.items()}
    for name, (cpu, size) in rows.items():
        print(f"{name:>16s}: {cpu:6.2f} ms CPU a frame, {size:6.1f} kB a frame")
    (a_cpu, a_size), (b_cpu, b_size) = rows.values()
    print(f"ratio this tree / baseline: CPU {a_cpu / b_cpu:.2f}, size {a_size / b_size:.2f} "
          f"({args.frames} frames, {args.players} players, median of {args.repeats})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
