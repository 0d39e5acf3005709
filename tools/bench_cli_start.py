"""How fast the command line answers: `sportcap --help`, `sportcap process --help` and a missing
input file, each run REPEATS times in a fresh process; prints the median wall time of each.

    python tools/bench_cli_start.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="runs of each command (default 5)")
    args = ap.parse_args()
    # the installed entry point, as a user runs it (else the module)
    exe = shutil.which("sportcap", path=str(Path(sys.executable).parent))
    cmd = [exe] if exe else [sys.executable, "-m", "sportcap.cli"]
    with tempfile.TemporaryDirectory() as tmp:
        cases = {"--help": ["--help"], "process --help": ["process", "--help"],
                 "process MISSING": ["process", f"{tmp}/missing.mcap", "--out", f"{tmp}/out"]}
        for name, argv in cases.items():
            times = []
            for _ in range(args.repeats):
                t = time.perf_counter()
                subprocess.run([*cmd, *argv], capture_output=True)
                times.append(time.perf_counter() - t)
            print(f"sportcap {name}: median {statistics.median(times):.3f} s of {args.repeats} "
                  f"(min {min(times):.3f}, max {max(times):.3f})")


if __name__ == "__main__":
    main()
