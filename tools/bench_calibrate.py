"""Calibration accuracy on the simulator's rigs: poses recovered from a perturbed start, and MOTA
with the recovered poses against MOTA with the true ones.

For each rig a short session is simulated once (reused while the simulator's version is the
same) and tracked with its true poses. For each seed every sensor's start is moved by a random
translation of up to `--max-m` and turned about a random axis by up to `--max-deg`; `sportcap
calibrate`'s code recovers the poses, and the session is tracked again with them.

    python tools/bench_calibrate.py                      # the three rigs, seeds 1 2 3
    python tools/bench_calibrate.py --rigs basketball-2x-os1-64 --seeds 1

Columns: the largest translation (cm) and rotation (deg) error over the rig's sensors, MOTA with
the true and the estimated poses and their difference, and the calibration's wall time.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from sportcap import evaluate
from sportcap.calibrate import calibrate, write_calibration
from sportcap.formats import lidar_mcap
from sportcap.pipeline import OutputsConfig, PipelineConfig, process
from sportcap.records import SensorPose
from sportcap.sim.session import SimConfig, is_current, simulate
from sportcap.venue import load_venue

RIGS = {"football-4x-os1-128": "football", "basketball-2x-os1-64": "basketball", "football-8x-os1-128": "football"}


def perturb(poses: dict[str, SensorPose], seed: int, max_m: float, max_deg: float) -> dict[str, SensorPose]:
    """Each pose moved by a random vector of length U(0, max_m) and turned by U(0, max_deg) about a random axis."""
    rng = np.random.default_rng(seed)
    out = {}
    for s, p in sorted(poses.items()):
        d, axis = rng.normal(size=3), rng.normal(size=3)
        d *= rng.uniform(0, max_m) / np.linalg.norm(d)
        turn = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(rng.uniform(0, max_deg))).as_matrix()
        out[s] = SensorPose(s, p.translation + d, turn @ p.rotation)
    return out


def errors(est: dict[str, SensorPose], true: dict[str, SensorPose]) -> tuple[float, float]:
    """The largest translation error (cm) and rotation error (deg) over the sensors."""
    dt = max(np.linalg.norm(est[s].translation - p.translation) * 100 for s, p in true.items())
    dr = max(np.degrees(Rotation.from_matrix(est[s].rotation @ p.rotation.T).magnitude()) for s, p in true.items())
    return float(dt), float(dr)


def mota(log: Path, gt: Path, out: Path, venue: str, calibration: Path | None) -> float:
    cfg = PipelineConfig.load()
    cfg = dataclasses.replace(
        cfg, venue=venue, outputs=OutputsConfig(rrd=False, result_mcap=False), pose=dataclasses.replace(cfg.pose, enabled=False)
    )
    process(log, out, cfg, calibration=str(calibration) if calibration else None, progress=False)
    scores = evaluate.summary_json(evaluate.evaluate(evaluate.read(gt), evaluate.read(out / "tracks.csv")))
    return float(scores["mota"])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--rigs", nargs="+", default=list(RIGS), choices=list(RIGS), help="simulated rigs (default: all three)"
    )
    p.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3], help="perturbation seeds (default 1 2 3)")
    p.add_argument("--max-m", type=float, default=1.0, help="largest start translation error (default 1 m)")
    p.add_argument("--max-deg", type=float, default=5.0, help="largest start rotation error (default 5 deg)")
    p.add_argument("--players", type=int, default=4, help="players in each session (default 4)")
    p.add_argument("--duration", type=float, default=3.0, help="seconds simulated (default 3)")
    p.add_argument("--sweeps", type=int, default=20, help="sweeps per sensor the calibration uses (default 20)")
    p.add_argument(
        "--workdir",
        type=Path,
        default=Path("out/bench_calibrate"),
        help="sessions and outputs (default out/bench_calibrate)",
    )
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)  # the simulation's skinning; one thread, as the other benchmarks
    rows = []
    print(
        f"{'rig':22s} {'seed':>4s} {'max dt cm':>9s} {'max dr deg':>10s} {'MOTA true':>9s} {'MOTA est':>8s} "
        f"{'dMOTA':>7s} {'calib s':>7s}"
    )
    for rig in args.rigs:
        venue = RIGS[rig]
        session = args.workdir / f"{rig}-{args.players}p-{args.duration:g}s"
        if not is_current(session):
            scenario = "basketball" if venue == "basketball" else "open"
            simulate(
                SimConfig(
                    venue=venue, sensors=rig, players=args.players, duration_s=args.duration, seed=7, scenario=scenario
                ),
                session,
                progress=False,
            )
        log, gt = session / "session.mcap", session / "gt.npz"
        true = lidar_mcap.read_poses(log)
        m_true = mota(log, gt, session / "true", venue, None)
        for seed in args.seeds:
            t0 = time.perf_counter()
            cal = calibrate(
                lidar_mcap.read(log),
                perturb(true, seed, args.max_m, args.max_deg),
                load_venue(venue),
                n_sweeps=args.sweeps,
            )
            secs = time.perf_counter() - t0
            path = session / f"est-{seed}.yaml"
            write_calibration(path, cal)
            dt, dr = errors(cal.poses, true)
            m_est = mota(log, gt, session / f"est-{seed}", venue, path)
            rows.append((rig, seed, dt, dr, m_true, m_est))
            print(
                f"{rig:22s} {seed:4d} {dt:9.2f} {dr:10.3f} {m_true:9.4f} {m_est:8.4f} "
                f"{m_est - m_true:+7.4f} {secs:7.1f}",
                flush=True,
            )
    worst = max(rows, key=lambda r: r[2])
    print(
        f"worst translation {worst[2]:.2f} cm, worst rotation {max(r[3] for r in rows):.3f} deg, "
        f"largest |dMOTA| {max(abs(r[5] - r[4]) for r in rows):.4f} over {len(rows)} runs"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
