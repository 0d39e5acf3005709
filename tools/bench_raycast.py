"""Benchmark the LiDAR ray caster: one moving frame = refit of 22 bodies + 4 OS1-128 sweeps.

Prints medians (never asserts). Usage: python tools/bench_raycast.py [--bodies 22] [--columns 1024]
[--repeats 10] [--device cpu]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
import torch

from sportcap.body.model import load_body_model
from sportcap.sim.raycast import Raycaster
from sportcap.sim.sensors import load_rig, scan_pattern
from sportcap.venue import load_venue


def standing_bodies(model, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, V, 3) float32 bodies in varied arm/leg poses, z up, feet on z = 0, at the origin."""
    pose = torch.zeros(n, 69)
    pose[:, 3 * 15 + 2], pose[:, 3 * 16 + 2] = -1.2, 1.2  # shoulders: arms down from the T-pose
    pose += torch.as_tensor(rng.normal(0, 0.15, (n, 69)), dtype=torch.float32)
    z_up = torch.tensor([[np.pi / 2, 0.0, 0.0]]).expand(n, 3)
    with torch.no_grad():
        v = model(global_orient=z_up, body_pose=pose).vertices.numpy()
    return v - np.array([0, 0, 1.0]) * v[..., 2].min(axis=1)[:, None, None]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bodies", type=int, default=22)
    ap.add_argument("--columns", type=int, default=1024, choices=(1024, 2048))
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    model = load_body_model()
    venue = load_venue("football")
    rig = load_rig("football-4x-os1-128")
    rig = [replace(s, spec=replace(s.spec, columns=args.columns)) for s in rig]
    rays = [(s.position, s.venue_directions(scan_pattern(s.spec, 0)), s.spec.max_range_m) for s in rig]
    base = standing_bodies(model, args.bodies, rng)
    start = rng.uniform([-50, -32], [50, 32], (args.bodies, 2))
    heading = rng.uniform(0, 2 * np.pi, args.bodies)
    caster = Raycaster(venue, model.faces.numpy(), args.bodies, device=args.device)

    def frame(k: int) -> np.ndarray:
        # players run at ~6 m/s: 0.6 m per 10 Hz frame, turning as they go
        a = heading + 0.1 * k
        xy = start + 0.6 * k * np.stack([np.cos(heading), np.sin(heading)], 1)
        c, s = np.cos(a)[:, None], np.sin(a)[:, None]
        x, y = base[..., 0], base[..., 1]
        return np.stack([c * x - s * y + xy[:, :1], s * x + c * y + xy[:, 1:], base[..., 2]], -1).astype(np.float32)

    t = time.perf_counter()
    caster.set_bodies(frame(0))
    build_ms = (time.perf_counter() - t) * 1e3
    caster.cast(*rays[0])  # compiles / loads the kernel
    refit, cast, points = [], [], []
    for k in range(1, args.repeats + 1):
        verts = frame(k)
        t0 = time.perf_counter()
        caster.set_bodies(verts)
        t1 = time.perf_counter()
        hits = [caster.cast(*r) for r in rays]
        t2 = time.perf_counter()
        refit.append(t1 - t0)
        cast.append(t2 - t1)
        body = np.concatenate([h.body for h in hits])
        points.append(np.bincount(body[body >= 0], minlength=args.bodies))
    ms = lambda x: float(np.median(x) * 1e3)  # noqa: E731
    per_body = np.concatenate(points)
    print(f"{args.bodies} bodies x {model.num_vertices} vertices ({args.bodies * len(model.faces)} body + "
          f"{len(venue.faces)} venue triangles), 4 x OS1-128 at {args.columns} columns, device {caster.device}, "
          f"median of {args.repeats} moving frames")
    print(f"  first set_bodies (BVH build): {build_ms:.1f} ms")
    print(f"  refit: {ms(refit):.1f} ms   4 casts: {ms(cast):.1f} ms ({ms(cast) / 4:.1f} ms per sweep of "
          f"{len(rays[0][1])} rays)   frame: {ms(np.add(refit, cast)):.1f} ms")
    print(f"  points per body (4 sensors): median {np.median(per_body):.0f}, min {per_body.min()}, "
          f"max {per_body.max()}")


if __name__ == "__main__":
    main()
