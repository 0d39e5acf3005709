"""Throughput of `sportcap batch` with one worker against two on the same logs, and a worker's memory
against log length.

    python tools/bench_batch.py --workdir out/bench_batch            # tracking only (--no-pose)
    python tools/bench_batch.py --workdir out/bench_batch --pose     # with body capture

Simulates `--logs` basketball sessions once (reused from --workdir), then runs `sportcap batch
--jobs 1` and `--jobs 2` on them `--repeats` times each, interleaved (the order flipped every
repeat, so a drift in the machine's load hits both alike), each run into a fresh folder, and
prints every run's wall time and frames per second, the medians and their ratio. Wall time is
the whole command's, start-up included. Then the memory: one batch per log length of
`--memory-durations`, each one log with one worker; a worker's peak resident memory
(batch.json's peak_rss_mb) should not grow with the length. Last, one log processed in this
process with its log read ahead in a thread (the default) and in the main thread: the CPU seconds
of the main thread and of the others, which bound what a second worker can add on two cores (one
worker takes about the main thread's time per log, two workers on two cores half the total CPU
time each), whatever else runs. Prints `uptime`'s load first and last: on a shared machine the
measured ratio means little under load.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path


def simulate(folder: Path, seed: int, players: int, duration: float) -> Path:
    log = folder / "session.mcap"
    if not log.is_file():
        subprocess.run([sys.executable, "-m", "sportcap.cli", "simulate", "--scenario", "basketball", "--players", str(players),
                        "--duration", str(duration), "--seed", str(seed), "--out", str(folder), "--quiet"], check=True)
    return log


def manifest(path: Path, logs: list[Path]) -> Path:
    path.write_text("logs:\n" + "".join(f"  - {{name: s{i}, log: {log.resolve()}, venue: basketball}}\n" for i, log in enumerate(logs)))
    return path


def run(manifest_path: Path, out: Path, jobs: int, pose: bool) -> dict:
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-m", "sportcap.cli", "batch", str(manifest_path), "--out", str(out), "--jobs", str(jobs), "--quiet"]
    t0 = time.perf_counter()
    subprocess.run(cmd + ([] if pose else ["--no-pose"]), check=True, capture_output=True)
    wall = time.perf_counter() - t0
    report = json.loads((out / "batch.json").read_text())
    shutil.rmtree(out, ignore_errors=True)
    return {"wall_s": wall, "frames": report["frames"], "threads": report["threads"],
            "peak_rss_mb": [r["peak_rss_mb"] for r in report["logs"]]}


def cpu_split(log: Path, pose: bool) -> None:
    """One log through process() here, read ahead (4 frames) and in the main thread: CPU seconds
    by thread, and the two-worker ceiling they imply."""
    import dataclasses

    import torch

    from sportcap.allocator import keep_freed_memory
    from sportcap.pipeline import PipelineConfig, process

    keep_freed_memory()  # as the command does
    torch.set_num_threads(1)
    cfg = PipelineConfig.load(None)
    cfg = dataclasses.replace(cfg, venue="basketball", pose=dataclasses.replace(cfg.pose, enabled=pose))
    cpu = {}
    for ahead in (4, 0):
        p0, t0 = time.process_time(), time.thread_time()
        process(log, Path(log).parent / f".cpu-split-{ahead}", dataclasses.replace(cfg, ingest=dataclasses.replace(cfg.ingest, read_ahead=ahead)), progress=False)
        total, main = time.process_time() - p0, time.thread_time() - t0
        shutil.rmtree(Path(log).parent / f".cpu-split-{ahead}", ignore_errors=True)
        cpu[ahead] = (total, main)
        print(f"cpu: read_ahead {ahead}: {total:.2f} CPU s, main thread {main:.2f} s, other threads {total - main:.2f} s")
    (t4, m4), (t0, _) = cpu[4], cpu[0]
    print(f"two workers on two cores against one, the CPU's ceiling: {2 * m4 / t4:.2f} with read-ahead in both, "
          f"{2 * m4 / t0:.2f} with the two workers reading in their main threads")


def load() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--workdir", type=Path, default=Path("out/bench_batch"))
    p.add_argument("--logs", type=int, default=4, help="sessions in the batch (default 4)")
    p.add_argument("--players", type=int, default=6, help="players per session (default 6)")
    p.add_argument("--duration", type=float, default=15.0, help="seconds per session (default 15)")
    p.add_argument("--repeats", type=int, default=3, help="runs of each worker count (default 3; 0: none)")
    p.add_argument("--pose", action="store_true", help="with body capture (default: tracking only)")
    p.add_argument("--memory-durations", type=float, nargs="*", default=[5.0, 20.0],
                   help="log lengths, in seconds, of the memory check (default 5 20; none to skip)")
    args = p.parse_args()
    args.workdir.mkdir(parents=True, exist_ok=True)
    print(f"load before: {load()}; cores: {len(os.sched_getaffinity(0))}")
    logs = [simulate(args.workdir / f"p{args.players}-d{args.duration:g}-s{seed}", seed, args.players, args.duration)
            for seed in range(1, args.logs + 1)]
    m = manifest(args.workdir / "bench.yaml", logs)
    runs: dict[int, list[dict]] = {1: [], 2: []}
    for r in range(args.repeats):
        for jobs in ((1, 2) if r % 2 == 0 else (2, 1)):
            res = run(m, args.workdir / "run", jobs, args.pose)
            runs[jobs].append(res)
            print(f"repeat {r} --jobs {jobs} ({res['threads']} threads each): {res['wall_s']:.1f} s, "
                  f"{res['frames'] / res['wall_s']:.2f} frames/s, peak RSS per worker {max(res['peak_rss_mb']):.0f} MB")
    rate = {j: statistics.median(x["frames"] / x["wall_s"] for x in rs) for j, rs in runs.items() if rs}
    if rate:
        print(f"median throughput: --jobs 1 {rate[1]:.2f} frames/s, --jobs 2 {rate[2]:.2f} frames/s; "
              f"ratio {rate[2] / rate[1]:.2f} ({args.logs} logs of {args.duration:g} s, {args.players} players, "
              f"{'with' if args.pose else 'without'} pose)")
    for d in args.memory_durations:
        log = simulate(args.workdir / f"p{args.players}-d{d:g}-s99", 99, args.players, d)
        res = run(manifest(args.workdir / f"mem{d:g}.yaml", [log]), args.workdir / "run", 1, args.pose)
        print(f"memory: a {d:g} s log ({res['frames']} frames): worker peak RSS {res['peak_rss_mb'][0]:.0f} MB")
    cpu_split(logs[0], args.pose)
    print(f"load after: {load()}")


if __name__ == "__main__":
    main()
