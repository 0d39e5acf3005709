"""Speed and memory of `sportcap export` (tracab, metrica-epts, rerun) on a synthetic session.

    python tools/bench_exports.py [--players 22] [--minutes 1 10] [--rate 10]

For each length a result folder is made in a temporary directory: tracks.csv of `--players`
tracks moving on a 105 x 68 m pitch at `--rate` frames/s, players.csv (half home, half away,
jerseys 1..), team.csv, and a session.rrd with no frames (the team layer needs its recording
id). Each export runs in a child process; printed per format and length: wall seconds and the
child's CPU seconds (user + system; the number to compare on a shared machine), both of its whole
run with its imports, frames per CPU second, output MB and the child's peak resident memory (MB).
Peak memory that does not grow with the length is what "streams" means here.
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

CHILD = """
import resource, sys
from sportcap.cli import main
rc = main(sys.argv[1:])
print("PEAK_KB", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
sys.exit(rc)
"""


def make_result(folder: Path, players: int, frames: int, rate: int) -> None:
    """The synthetic result folder (module docstring), written a block of frames at a time."""
    from sportcap.export.rerun_log import RerunWriter

    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    period = 10**9 // rate
    centre = rng.uniform([-45, -28], [45, 28], (players, 2))
    phase = rng.uniform(0, 2 * np.pi, players)
    with open(folder / "tracks.csv", "w") as f:
        f.write("frame,timestamp_ns,track_id,x,y,z,vx,vy,length,width,height,n_points,confidence\n")
        for start in range(0, frames, 1000):
            fr = np.arange(start, min(frames, start + 1000))
            a = phase[None] + 0.02 * fr[:, None]
            x, y = centre[:, 0] + 6 * np.cos(a), centre[:, 1] + 6 * np.sin(a)
            vx, vy = -6 * 0.02 * rate * np.sin(a), 6 * 0.02 * rate * np.cos(a)
            f.write("".join(
                f"{k},{k * period},{p + 1},{x[i, p]:.4f},{y[i, p]:.4f},1.8000,{vx[i, p]:.4f},{vy[i, p]:.4f},"
                f"0.6000,0.5000,1.8000,40,0.9000\n" for i, k in enumerate(fr.tolist()) for p in range(players)))
    half = players // 2
    (folder / "players.csv").write_text("track_id,team,jersey,name\n" + "".join(
        f"{p + 1},{'home' if p < half else 'away'},{p % half + 1},\n" for p in range(players)))
    header = "frame,timestamp_ns,t_s,team,players,width_m,length_m,defensive_line_m\n"
    (folder / "team.csv").write_text(header + "".join(
        f"{k},{k * period},{k / rate},{team},{half},40,30,20\n" for k in range(frames) for team in ("away", "home")))
    with RerunWriter(folder / "session.rrd"):
        pass


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--players", type=int, default=22)
    ap.add_argument("--minutes", type=float, nargs="+", default=[1.0, 10.0], help="session lengths (default 1 10)")
    ap.add_argument("--rate", type=int, default=10, help="frames per second (default 10)")
    args = ap.parse_args()
    print(f"{'format':>13s} {'minutes':>7s} {'frames':>7s} {'wall s':>7s} {'cpu s':>7s} {'frames/cpu s':>12s} "
          f"{'out MB':>7s} {'peak MB':>8s}")
    with tempfile.TemporaryDirectory(prefix="bench-exports-") as tmp:
        for minutes in args.minutes:
            frames = int(minutes * 60 * args.rate)
            result = Path(tmp) / f"r{minutes:g}"
            make_result(result, args.players, frames, args.rate)
            for fmt in ("tracab", "metrica-epts", "rerun"):
                out = Path(tmp) / f"out-{fmt}-{minutes:g}"
                t0, c0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
                done = subprocess.run([sys.executable, "-c", CHILD, "export", str(result), "--format", fmt,
                                       "--out", str(out), "--quiet"], capture_output=True, text=True, check=False)
                seconds, c1 = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
                if done.returncode != 0:
                    print(done.stderr, file=sys.stderr)
                    return 1
                peak = int(done.stdout.split("PEAK_KB")[-1]) / 1024
                size = sum(p.stat().st_size for p in out.iterdir()) / 1e6
                print(f"{fmt:>13s} {minutes:7g} {frames:7d} {seconds:7.1f} {cpu:7.1f} {frames / cpu:12.0f} "
                      f"{size:7.1f} {peak:8.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
