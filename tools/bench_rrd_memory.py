"""Memory of the rerun writer alone over a long run, with and without session.rrd's footer.

    python tools/bench_rrd_memory.py SESSION_DIR [--repeat 20] [--points 2000]

The frames come from the session's ground truth (gt.npz, read with sportcap.evaluate.pose):
every player a confirmed track with its true skeleton, `--points` moving points a frame spread
over the players, played `repeat` times back to back with new track ids each time (as the looped
log of tools/bench_memory.py gives them). Each variant runs in a fresh process; printed: the
resident memory, the least sample of each tenth of the run (sampled after every frame), and its
growth over the second half in kB a frame (as bench_memory measures it). rerun's file sink keeps
each chunk's entry of the footer's manifest in memory until the file closes; the difference of
the two rows is what that costs.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench_memory import floor, growth_kb_per_frame, resident_mb  # noqa: E402


def _child(gt_path: str, repeat: int, points: int, footer: bool, samples_path: str) -> None:
    """In the child: write the frames to a temporary session.rrd, an RSS sample after each."""
    from sportcap.allocator import keep_freed_memory
    from sportcap.evaluate.pose import read_ground_truth
    from sportcap.export.rerun_log import RerunWriter
    from sportcap.records import FrameResult

    keep_freed_memory()  # as sportcap process has it
    gt = read_ground_truth(gt_path)
    joints, stamps = gt["joints"], gt["timestamps_ns"]  # P x T x 24 x 3, T
    P, T = joints.shape[:2]
    period = int(stamps[-1] - stamps[0]) + int(np.median(np.diff(stamps)))
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp, RerunWriter(Path(tmp) / "session.rrd", write_footer=footer) as w, \
            open(samples_path, "w") as f:
        for r in range(repeat):
            ids = np.arange(P, dtype=np.int64) + 1 + r * P
            for t in range(T):
                pelvis = joints[:, t, 0].astype(np.float64)
                owner = rng.integers(0, P, points)
                w.write(FrameResult(
                    frame=r * T + t, stamp_ns=int(stamps[t]) + r * period,
                    moving_points=(joints[owner, t, rng.integers(0, 24, points)] + rng.normal(0, 0.05, (points, 3))).astype(np.float32),
                    point_track=ids[owner].astype(np.int32), track_ids=ids, position=pelvis, velocity=np.zeros((P, 2)),
                    size=np.tile([0.6, 0.5, 1.8], (P, 1)), n_points=np.bincount(owner, minlength=P), confidence=np.ones(P),
                    skeletons=joints[:, t]))
                f.write(f"{resident_mb():.2f}\n")


def main() -> int:
    if sys.argv[1:2] == ["--child"]:
        gt, repeat, points, footer, samples = sys.argv[2:7]
        _child(gt, int(repeat), int(points), footer == "1", samples)
        return 0
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("session", type=Path, help="folder written by sportcap simulate (its gt.npz)")
    ap.add_argument("--repeat", type=int, default=20, help="how many times the session's frames are played (default 20)")
    ap.add_argument("--points", type=int, default=2000, help="moving points a frame (default 2000, the writer's cap)")
    args = ap.parse_args()
    print(f"{'footer':>6s} {'frames':>7s} {'seconds':>8s}  resident MB, the least in each tenth; growth over the second half")
    for footer in (True, False):
        with tempfile.TemporaryDirectory() as tmp:
            samples = f"{tmp}/samples"
            t = time.perf_counter()
            subprocess.run([sys.executable, __file__, "--child", str(args.session / "gt.npz"), str(args.repeat), str(args.points),
                            "1" if footer else "0", samples], check=True)
            seconds = time.perf_counter() - t
            mb = np.loadtxt(samples)
        x = np.arange(1, len(mb) + 1, dtype=np.float64)  # frames stand in for time: one sample a frame
        tenths = " ".join(f"{floor(x, mb, k / 10, (k + 1) / 10):.0f}" for k in range(10))
        print(f"{'on' if footer else 'off':>6s} {len(mb):7d} {seconds:8.0f}  {tenths}; {growth_kb_per_frame(x, mb, len(mb)):.2f} kB a frame")
    return 0


if __name__ == "__main__":
    sys.exit(main())
