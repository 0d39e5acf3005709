"""Benchmarks: print measured numbers (medians of repeats), never assert."""

from __future__ import annotations

import time

import numpy as np
import torch

from sportcap.body.model import load_body_model
from sportcap.body.swing_twist import SolverLayout, solve_pose


def _median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times) * 1000)


def bench_body(threads: int = 1, repeats: int = 20, sizes=(1, 25, 256)) -> list[dict]:
    """Body forward (float32, no grad) and swing-twist solve times per batch size."""
    torch.set_num_threads(threads)
    model = load_body_model()
    s = model.data.sparkle
    layout = SolverLayout.build(s.anchor_joints)
    aw = torch.as_tensor(model.data.weights[s.anchor_vertices], dtype=torch.float32)
    g = torch.Generator().manual_seed(0)
    rows = []
    print(f"body model: {model.num_vertices} vertices, {threads} thread(s), median of {repeats}")
    print(f"{'bodies':>7s} {'forward ms':>11s} {'bodies/s':>9s} {'solve ms':>9s}")
    for B in sizes:
        go, bp = torch.randn(B, 3, generator=g) * 0.3, torch.randn(B, 69, generator=g) * 0.3
        be = torch.randn(B, 10, generator=g)
        with torch.no_grad():
            f_ms = _median_ms(lambda: model(go, bp, be), repeats)
            out, rest = model(go, bp, be), model(betas=be)
            a, ra = out.vertices[:, s.anchor_vertices], rest.vertices[:, s.anchor_vertices]
            s_ms = _median_ms(lambda: solve_pose(out.joints, a, rest.joints, ra, layout, aw), repeats)
        rows.append({"bodies": B, "forward_ms": f_ms, "solve_ms": s_ms})
        print(f"{B:7d} {f_ms:11.2f} {B / f_ms * 1000:9.0f} {s_ms:9.2f}")
    return rows


def bench_samples(seconds: float = 20.0, workers=(0, 2)) -> list[dict]:
    """Sparkle training samples per second, in-process and with DataLoader worker processes."""
    from torch.utils.data import DataLoader

    from sportcap.sim.samples import PersonWindows, SampleConfig

    torch.set_num_threads(1)
    rows = []
    print(f"{'workers':>7s} {'windows':>8s} {'person-frames/s':>16s}")
    for w in workers:
        cfg = SampleConfig(seed=0)
        loader = DataLoader(PersonWindows(cfg), batch_size=None, num_workers=w)
        it = iter(loader)
        next(it)  # start-up (workers, warp kernels) is not throughput
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            next(it)
            n += 1
        rate = n * cfg.window / (time.perf_counter() - t0)
        rows.append({"workers": w, "person_frames_per_s": rate})
        print(f"{w:7d} {n:8d} {rate:16.0f}")
        del it, loader
    return rows
