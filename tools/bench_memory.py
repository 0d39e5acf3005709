"""Memory of `sportcap process` on a short and a 10x longer log (it must not grow with length).

    python tools/bench_memory.py SESSION_DIR [--repeat 10] [--thin 2] [--work out/bench_memory] [--reuse]
        [--pose [--checkpoint PT]] [--config default | PATH.yaml]

The long log is the session's sweeps played `repeat` times back to back (stamps shifted by the
session's length; every `thin`-th point kept, for disk space), written with the project's own
writer. Both logs are processed in a fresh process each; printed: the peak resident memory of
each run with their ratio, and for the long run its resident memory sampled once a second from
/proc, at each tenth of the run, with its growth over the second half in kB a frame (frames
counted by the run's time, at its mean rate; see growth_kb_per_frame).

The peak ratio overstates the growth: where the log starts again every player vanishes and a new
one appears at once, so the network windows there hold about twice the usual number of tracks,
and the memory freed after that peak is kept for reuse (sportcap/allocator.py). The second
half's growth is what grows with log length.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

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


@dataclass
class Run:
    peak_mb: float
    seconds: float
    samples: list[tuple[float, float]]  # (seconds since start, RSS MB)


def _rss_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            return next(int(line.split()[1]) / 1024 for line in f if line.startswith("VmRSS:"))
    except (OSError, StopIteration):  # the child has exited
        return None


def run_process(log: Path, out: Path, pose: bool, checkpoint: Path | None = None, config: str | None = None) -> Run:
    """One `sportcap process` run in a child process: its peak RSS, seconds and RSS samples."""
    t = time.perf_counter()
    code = (
        "import resource, sys; from sportcap.cli import main; rc = main(sys.argv[1:]); "
        "print('PEAK', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss); sys.exit(rc)"
    )
    args = ["process", str(log), "--out", str(out), "--quiet"] + ([] if pose else ["--no-pose"])
    args += ["--checkpoint", str(checkpoint)] if pose and checkpoint else []
    args += ["--config", config] if config else []
    samples = []
    # files, not pipes: nothing reads a pipe while the child runs, and a full one would stall it
    with tempfile.TemporaryFile("w+") as out_f, tempfile.TemporaryFile("w+") as err_f:
        child = subprocess.Popen([sys.executable, "-c", code, *args], stdout=out_f, stderr=err_f, text=True)
        while child.poll() is None:
            mb = _rss_mb(child.pid)
            if mb is not None:
                samples.append((time.perf_counter() - t, mb))
            time.sleep(1.0)
        out_f.seek(0), err_f.seek(0)
        stdout, stderr = out_f.read(), err_f.read()
    if child.returncode != 0:
        raise SystemExit(f"process failed on {log}: {stderr.strip().splitlines()[-1:]}")
    peak_kb = int(next(line.split()[1] for line in stdout.splitlines() if line.startswith("PEAK")))
    return Run(peak_kb / 1024, time.perf_counter() - t, samples)


def growth_kb_per_frame(run: Run, frames: int) -> float:
    """RSS growth over the run's second half in kB a frame: the median RSS of the samples at 85-95 %
    of the run less that at 45-55 %, over the frames between (the last 5 % is left out, as it
    holds the writers' closing, bodies.npz's assembly among them)."""
    t, mb = np.array(run.samples).T
    at = lambda lo, hi: np.median(mb[(t >= lo * t[-1]) & (t <= hi * t[-1])])  # noqa: E731
    return (at(0.85, 0.95) - at(0.45, 0.55)) * 1024 / (0.4 * frames)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("session", type=Path, help="folder written by sportcap simulate")
    ap.add_argument("--repeat", type=int, default=10, help="how many times longer the long log is (default 10)")
    ap.add_argument("--thin", type=int, default=2, help="keep every n-th point in both logs (default 2)")
    ap.add_argument("--work", type=Path, default=Path("out/bench_memory"))
    ap.add_argument("--reuse", action="store_true", help="keep the logs already in --work (made by an earlier run)")
    ap.add_argument("--pose", action="store_true", help="with body capture (default: --no-pose, the tracking pipeline)")
    ap.add_argument("--checkpoint", type=Path, default=None, help="Sparkle checkpoint for --pose (default: the shipped one)")
    ap.add_argument("--config", default=None, help="pipeline config for both runs (default: sportcap process's)")
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    short, long_ = args.work / "short.mcap", args.work / "long.mcap"
    count = lambda p: sum(1 for _ in lidar_mcap.read(p))  # noqa: E731
    n1 = count(short) if args.reuse and short.exists() else loop_log(args.session / "session.mcap", short, 1, args.thin)
    n2 = count(long_) if args.reuse and long_.exists() else loop_log(args.session / "session.mcap", long_, args.repeat, args.thin)
    a = run_process(short, args.work / "short_out", args.pose, args.checkpoint, args.config)
    b = run_process(long_, args.work / "long_out", args.pose, args.checkpoint, args.config)
    print(f"{'log':6s} {'sweeps':>7s} {'peak RSS MB':>12s} {'seconds':>8s}")
    print(f"{'short':6s} {n1:7d} {a.peak_mb:12.0f} {a.seconds:8.0f}")
    print(f"{'long':6s} {n2:7d} {b.peak_mb:12.0f} {b.seconds:8.0f}")
    print(f"long / short peak memory: {b.peak_mb / a.peak_mb:.3f} ({args.repeat}x the sweeps)")
    if len(b.samples) >= 10:
        tenths = [next(mb for t, mb in b.samples if t >= b.samples[-1][0] * k / 10) for k in range(1, 11)]
        print("long run's RSS MB at each tenth: " + " ".join(f"{mb:.0f}" for mb in tenths))
        # a frame holds a sweep of each sensor: the run's own summary counts them
        frames = json.loads((args.work / "long_out" / "summary.json").read_text())["frames"]
        print(f"growth over the second half: {growth_kb_per_frame(b, frames):.2f} kB a frame ({frames} frames)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
