"""Write and read throughput of sportcap.formats.lidar_mcap.

    python tools/bench_mcap.py                    # 4 sensors x 60k points, 60 frames, zstd and lz4
    python tools/bench_mcap.py --frames 200 --points 130000 --sensors 2

A frame is one sweep of every sensor. Sweeps are synthetic but LiDAR-like (a 64-beam spinning
sensor over a ground plane with some upright clutter, 1 cm range noise), because compression speed
and ratio depend on the data: random floats would flatter neither.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from sportcap.formats.lidar_mcap import LidarMcapWriter, read  # noqa: E402
from sportcap.records import SensorFrame, SensorPose


def sweep(sensor: str, stamp_ns: int, n_points: int, seed: int) -> SensorFrame:
    """One 64-beam sweep of about n_points points, 4 m above a ground plane, 100 ms long."""
    rng = np.random.default_rng(seed)
    beams = 64
    n_az = n_points // beams
    el = np.deg2rad(np.linspace(-22.5, 22.5, beams))[:, None]
    az = np.linspace(0, 2 * np.pi, n_az, endpoint=False)[None, :] + rng.uniform(0, 0.01)
    ground = 4.0 / np.maximum(np.sin(-el), 1e-3)
    clutter = 30.0 + 20.0 * np.abs(np.sin(5 * az)) + rng.normal(0, 2.0, (1, n_az))
    r = np.where(el < -0.05, np.minimum(ground, clutter), clutter) + rng.normal(0, 0.01, (beams, n_az))
    pts = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)], -1)
    return SensorFrame(
        sensor=sensor,
        stamp_ns=stamp_ns,
        points=pts.reshape(-1, 3),
        intensity=rng.gamma(2.0, 20.0, beams * n_az),
        time_offset_ns=np.broadcast_to(az / (2 * np.pi) * 1e8, (beams, n_az)).reshape(-1).astype(np.uint32),
        ring=np.repeat(np.arange(beams, dtype=np.uint16)[:, None], n_az, 1).reshape(-1),
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--sensors", type=int, default=4)
    ap.add_argument("--points", type=int, default=60_000, help="points per sweep")
    ap.add_argument("--compression", nargs="+", default=["zstd", "lz4"])
    ap.add_argument("--dir", default=None, help="where to write (default: a temporary folder)")
    args = ap.parse_args(argv)

    names = [f"lidar{i}" for i in range(args.sensors)]
    poses = [SensorPose(s, [10.0 * i, 0.0, 4.0], np.eye(3)) for i, s in enumerate(names)]
    # A few distinct sweeps per sensor, reused with new stamps: generation stays out of the timing.
    bank = {s: [sweep(s, 0, args.points, seed=10 * i + k) for k in range(4)] for i, s in enumerate(names)}
    print(f"{args.sensors} sensors x {len(bank[names[0]][0].points)} points, {args.frames} frames, {os.cpu_count()} CPUs")

    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        for comp in args.compression:
            path = os.path.join(tmp, f"bench_{comp}.mcap")
            t0, c0 = time.perf_counter(), time.process_time()
            with LidarMcapWriter(path, poses, {"bench": "1"}, compression=comp) as w:
                for f in range(args.frames):
                    for s in names:
                        src = bank[s][f % 4]
                        w.write(SensorFrame(s, f * 100_000_000, src.points, src.intensity, src.time_offset_ns, src.ring))
            t_write, cpu_write = time.perf_counter() - t0, time.process_time() - c0
            raw = args.frames * sum(len(bank[s][0].points) for s in names) * 22
            size = os.path.getsize(path)

            t0, c0 = time.perf_counter(), time.process_time()
            n = sum(1 for _ in read(path))
            t_read, cpu_read = time.perf_counter() - t0, time.process_time() - c0
            assert n == args.frames * args.sensors, n
            # CPU ms a frame (all threads) says what a busy or a bigger machine would do.
            print(
                f"{comp:5s} write {args.frames / t_write:6.1f} frames/s ({1e3 * cpu_write / args.frames:5.1f} CPU ms/frame)  "
                f"read {args.frames / t_read:6.1f} frames/s ({1e3 * cpu_read / args.frames:5.1f} CPU ms/frame)  "
                f"file {size / raw:.2f} of raw ({raw / args.frames / 1e6:.1f} MB/frame)"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
