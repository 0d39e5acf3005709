"""Memory of `sportcap process` on a short and a 10x longer log (it must not grow with length).

    python tools/bench_memory.py SESSION_DIR [--repeat 10] [--thin 2] [--work out/bench_memory] [--reuse]
        [--pose [--checkpoint PT]] [--config default | PATH.yaml]

The long log is the session's sweeps played `repeat` times back to back (stamps shifted by the
session's length; every `thin`-th point kept, for disk space), written with the project's own
writer. Both logs are processed in a fresh process each; printed: the peak resident memory of
each run with their ratio, and for the long run its resident memory and the memory glibc's
malloc has in use (`mallinfo2`; not on other C libraries), sampled once a second inside the run,
the least of them in each tenth of the run, with their growth over the second half in kB a frame
(frames counted by the run's time, at its mean rate; see growth_kb_per_frame).

The peak ratio overstates the growth: where the log starts again every player vanishes and a new
one appears at once, so the network windows there hold about twice the usual number of tracks,
and the memory freed after that peak is kept for reuse (sportcap/allocator.py). The resident
memory then steps up at each new peak of the heap while the memory in use does not; what grows
with log length is the second half's growth, and in use, what the project's own code and the
libraries on glibc's malloc hold (rerun's bindings bring their own allocator, which only the
resident memory sees).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from sportcap.formats import lidar_mcap  # noqa: E402
from sportcap.records import SensorFrame  # noqa: E402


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
                w.write(SensorFrame(f.sensor, f.stamp_ns + r * period, f.points[k], f.intensity[k], f.time_offset_ns[k], f.ring[k]))
                n += 1
    return n


@dataclass
class Run:
    peak_mb: float
    seconds: float
    samples: np.ndarray  # S x 3: seconds since the start, RSS MB, glibc's in-use MB (NaN: not glibc)


def resident_mb() -> float:
    """This process's resident memory now, MB (/proc/self/statm)."""
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _child(samples_path: str, argv: list[str]) -> int:
    """In the child: `sportcap process argv` with a thread writing a sample a second to
    samples_path, then the peak RSS (kB) on stdout."""
    import resource

    from sportcap.allocator import in_use_bytes
    from sportcap.cli import main as cli_main

    t0 = time.perf_counter()
    done = threading.Event()

    def sample(f) -> None:
        while not done.is_set():
            in_use = in_use_bytes()
            f.write(f"{time.perf_counter() - t0:.2f} {resident_mb():.2f} {in_use / 2**20 if in_use is not None else float('nan'):.2f}\n")
            f.flush()
            done.wait(1.0)

    with open(samples_path, "w") as f:
        sampler = threading.Thread(target=sample, args=(f,), daemon=True)
        sampler.start()
        try:
            rc = cli_main(argv)
        finally:
            done.set()
            sampler.join()  # before the file closes under it
    print("PEAK", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    return rc


def run_process(log: Path, out: Path, pose: bool, checkpoint: Path | None = None, config: str | None = None) -> Run:
    """One `sportcap process` run in a child process: its peak RSS, seconds and samples."""
    t = time.perf_counter()
    args = ["process", str(log), "--out", str(out), "--quiet"] + ([] if pose else ["--no-pose"])
    args += ["--checkpoint", str(checkpoint)] if pose and checkpoint else []
    args += ["--config", config] if config else []
    # files, not pipes: nothing reads a pipe while the child runs, and a full one would stall it
    with tempfile.TemporaryDirectory() as tmp:
        with open(f"{tmp}/out", "w+") as out_f, open(f"{tmp}/err", "w+") as err_f:
            rc = subprocess.run([sys.executable, __file__, "--child", f"{tmp}/samples", *args], stdout=out_f, stderr=err_f).returncode
            out_f.seek(0), err_f.seek(0)
            stdout, stderr = out_f.read(), err_f.read()
        samples = np.loadtxt(f"{tmp}/samples", ndmin=2) if os.path.getsize(f"{tmp}/samples") else np.zeros((0, 3))
    if rc != 0:
        raise SystemExit(f"process failed on {log}: {stderr.strip().splitlines()[-1:]}")
    peak_kb = int(next(line.split()[1] for line in stdout.splitlines() if line.startswith("PEAK")))
    return Run(peak_kb / 1024, time.perf_counter() - t, samples)


def growth_kb_per_frame(t: np.ndarray, mb: np.ndarray, frames: int) -> float:
    """Growth of a series (S,) of MB sampled at t (S,) seconds over the run's second half, in kB a
    frame: the least of the samples at 85-95 % of the run less the least at 45-55 %, over the
    frames between. The least, because a sample may land while a network batch's activations are
    held (tens of MB in use for a moment); the last 5 % is left out, as it holds the writers'
    closing, bodies.npz's assembly among them."""
    return (floor(t, mb, 0.85, 0.95) - floor(t, mb, 0.45, 0.55)) * 1024 / (0.4 * frames)


def floor(t: np.ndarray, mb: np.ndarray, lo: float, hi: float) -> float:
    """The least of the samples between fractions lo and hi of the run."""
    return float(mb[(t >= lo * t[-1]) & (t <= hi * t[-1])].min())


def main() -> int:
    if sys.argv[1:2] == ["--child"]:
        return _child(sys.argv[2], sys.argv[3:])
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
    if len(b.samples) >= 20:
        t = b.samples[:, 0]
        # a frame holds a sweep of each sensor: the run's own summary counts them
        frames = json.loads((args.work / "long_out" / "summary.json").read_text())["frames"]
        for column, name in ((1, "resident"), (2, "in use (glibc)")):
            mb = b.samples[:, column]
            print(f"long run, {name} MB, the least in each tenth: " + " ".join(f"{floor(t, mb, k / 10, (k + 1) / 10):.0f}" for k in range(10))
                  + f"; growth over the second half {growth_kb_per_frame(t, mb, frames):.2f} kB a frame ({frames} frames)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
