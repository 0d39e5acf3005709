"""Peak memory of `sportcap process` on a short and a 10x longer log (it must not grow with length).

    python tools/bench_memory.py SESSION_DIR [--repeat 10] [--thin 2] [--work out/bench_memory] [--reuse] [--pose [--checkpoint PT]]

The long log is the session's sweeps played `repeat` times back to back (stamps shifted by the
session's length; every `thin`-th point kept, for disk space), written with the project's own
writer. Both logs are processed in a fresh process each, and the peak resident memory of each run
is printed with the ratio.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from sportcap.formats import lidar_mcap  # noqa: E402


def loop_log(src: Path, dst: Path, repeat: int, thin: int) -> int:
    poses = list(lidar_mcap.read_poses(src).values())
    last = 0
    for f in lidar_mcap.read(src):
        last = max(last, f.stamp_ns)
    period = last + 100_000_000
    n = 0
    with lidar_mcap.LidarMcapWriter(dst, poses) as w:
        for r in range(repeat):
            for f in lidar_mcap.read(src):
                k = slice(None, None, thin)
                w.write(lidar_mcap.SensorFrame(f.sensor, f.stamp_ns + r * period, f.points[k], f.intensity[k], f.time_offset_ns[k], f.ring[k]))
                n += 1
    return n


def peak_rss_mb(log: Path, out: Path, pose: bool, checkpoint: Path | None = None) -> tuple[float, float]:
    """Peak RSS (MB) and seconds of one `sportcap process` run in a child process."""
    t = time.perf_counter()
    code = (
        "import resource, sys; from sportcap.cli import main; rc = main(sys.argv[1:]); "
        "print('PEAK', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss); sys.exit(rc)"
    )
    args = ["process", str(log), "--out", str(out), "--quiet"] + ([] if pose else ["--no-pose"])
    args += ["--checkpoint", str(checkpoint)] if pose and checkpoint else []
    r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"process failed on {log}: {r.stderr.strip().splitlines()[-1:]}")
    peak_kb = int(next(line.split()[1] for line in r.stdout.splitlines() if line.startswith("PEAK")))
    return peak_kb / 1024, time.perf_counter() - t


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("session", type=Path, help="folder written by sportcap simulate")
    ap.add_argument("--repeat", type=int, default=10, help="how many times longer the long log is (default 10)")
    ap.add_argument("--thin", type=int, default=2, help="keep every n-th point in both logs (default 2)")
    ap.add_argument("--work", type=Path, default=Path("out/bench_memory"))
    ap.add_argument("--reuse", action="store_true", help="keep the logs already in --work (made by an earlier run)")
    ap.add_argument("--pose", action="store_true", help="with body capture (default: --no-pose, the tracking pipeline)")
    ap.add_argument("--checkpoint", type=Path, default=None, help="Sparkle checkpoint for --pose (default: the shipped one)")
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    short, long_ = args.work / "short.mcap", args.work / "long.mcap"
    count = lambda p: sum(1 for _ in lidar_mcap.read(p))  # noqa: E731
    n1 = count(short) if args.reuse and short.exists() else loop_log(args.session / "session.mcap", short, 1, args.thin)
    n2 = count(long_) if args.reuse and long_.exists() else loop_log(args.session / "session.mcap", long_, args.repeat, args.thin)
    m1, s1 = peak_rss_mb(short, args.work / "short_out", args.pose, args.checkpoint)
    m2, s2 = peak_rss_mb(long_, args.work / "long_out", args.pose, args.checkpoint)
    print(f"{'log':6s} {'sweeps':>7s} {'peak RSS MB':>12s} {'seconds':>8s}")
    print(f"{'short':6s} {n1:7d} {m1:12.0f} {s1:8.0f}")
    print(f"{'long':6s} {n2:7d} {m2:12.0f} {s2:8.0f}")
    print(f"long / short peak memory: {m2 / m1:.3f} ({args.repeat}x the sweeps)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
