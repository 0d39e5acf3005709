"""`sportcap process --no-pose` of this tree against another copy of the project (the committed
one, say), alternated on the same log so that the machine's drifts fall on both.

    git archive HEAD | tar -x -C /tmp/head
    python tools/bench_track_speed.py out/bench/open-25p-60s-seed500/session.mcap --other /tmp/head --repeats 3

Each run is a child process (`python -m sportcap.cli process LOG --out TMP --no-pose --quiet`,
one torch thread) with the other copy first on PYTHONPATH for its runs; prints each run's
frames/s and detect and track ms a frame (summary.json), the medians, and the median of the
paired ratios (this tree's run against the other's right after it).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def run(log: Path, out: Path, pythonpath: str | None, extra: list[str]) -> dict:
    env = os.environ | {"OMP_NUM_THREADS": "1"}
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    r = subprocess.run([sys.executable, "-m", "sportcap.cli", "process", str(log), "--out", str(out), "--no-pose",
                        "--quiet", *extra], env=env, capture_output=True, text=True, cwd=pythonpath or None, check=False)
    if r.returncode != 0:
        raise SystemExit(f"bench_track_speed: process failed: {(r.stderr.strip().splitlines() or ['?'])[-1]}")
    return json.loads((out / "summary.json").read_text())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", type=Path)
    ap.add_argument("--other", required=True, type=Path, help="root of the other copy of the project")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--venue", default=None)
    ap.add_argument("--this-args", default="", help="options for this tree's runs only, e.g. '--no-analytics' "
                    "against a copy that has no analytics stage")
    a = ap.parse_args(argv)
    extra = ["--venue", a.venue] if a.venue else []
    log = a.log.resolve()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.repeats):
            for name, path in (("this", None), ("other", str(a.other.resolve()))):
                s = run(log, Path(tmp) / f"{name}{i}", path, extra + (a.this_args.split() if path is None else []))
                ms = s["per_stage_ms"]
                rows.append((name, s["frames_per_s"]))
                print(f"{name:>6s} run {i}: {s['frames_per_s']:7.2f} frames/s, detect {ms['detect']:.1f} ms, "
                      f"track {ms['track']:.1f} ms a frame, {s['tracks']} tracks", flush=True)
    this = [f for n, f in rows if n == "this"]
    other = [f for n, f in rows if n == "other"]
    print(f"median frames/s: this {np.median(this):.2f}, other {np.median(other):.2f}; "
          f"median of the paired ratios {np.median(np.array(this) / np.array(other)):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
