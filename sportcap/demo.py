"""`sportcap demo`: simulate a short football session, process it, score it, say where everything is.

With a Sparkle checkpoint at the default path, the session plays held-out motion (trials of the
validation split, never trained on), the pipeline captures bodies, and eval-pose scores them.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path


def run_demo(out: Path, players: int = 25, duration_s: float = 20.0, seed: int = 0) -> int:
    from sportcap import evaluate
    from sportcap.atomic import atomic_path
    from sportcap.evaluate.pose import (
        evaluate_pose,
        format_table,
        read_ground_truth,
        sensor_positions,
    )
    from sportcap.export.bodies import read_bodies
    from sportcap.pipeline import PipelineConfig, process
    from sportcap.sim.session import SimConfig, simulate

    t0 = time.time()
    out = Path(out)
    session, result = out / "session", out / "result"
    cfg = PipelineConfig.load()
    pose = cfg.pose.enabled and cfg.pose.checkpoint_path.is_file()
    if not pose:
        cfg = dataclasses.replace(cfg, pose=dataclasses.replace(cfg.pose, enabled=False))
    steps = 4 if pose else 3
    split = "val" if pose else None
    print(f"1/{steps} simulating {duration_s:g} s of football: {players} people, four OS1-128 (seed {seed})"
          + (", held-out motion" if pose else ""))
    sim = simulate(SimConfig(players=players, duration_s=duration_s, seed=seed, motion_split=split), session)
    print(f"    {sim.frames} frames, {sim.points / max(sim.sweeps, 1):.0f} points a sweep, {sim.frames / sim.seconds:.1f} frames/s")
    print(f"2/{steps} processing the log: detection, tracking, " + ("body capture, " if pose else "") + "exports"
          + ("" if pose else f" (no body capture: no checkpoint at {cfg.pose.checkpoint_path})"))
    summary = process(session / "session.mcap", result, cfg)
    print(f"    {summary['frames']} frames, {summary['tracks']} tracks, {summary['frames_per_s']} frames/s")
    print(f"3/{steps} scoring the tracks against the ground truth")
    gt = evaluate.read(session / "gt.npz")
    pred = evaluate.read(result / "tracks.csv")
    scores = evaluate.evaluate(gt, pred)
    report = result / "report.md"
    evaluate.write_report(scores, gt, pred, report)
    s = evaluate.summary_json(scores)
    (result / "scores.json").write_text(json.dumps(s, indent=1))
    print(f"    MOTA {s['mota']:.3f}  IDF1 {s['idf1']:.3f}  HOTA {s['hota']:.3f}  ID switches {s['num_switches']}")
    if pose:
        print(f"4/{steps} scoring the bodies against the ground truth")
        ps = evaluate_pose(read_ground_truth(session / "gt.npz"), read_bodies(result / "bodies.npz"), sensor_positions(session / "gt.npz"))
        with atomic_path(result / "pose_scores.json") as tmp:
            tmp.write_text(json.dumps(ps, indent=1))
        with atomic_path(result / "pose_report.md") as tmp:
            tmp.write_text(f"# Pose evaluation\n\n{format_table(ps)}\n")
        a, near = ps["all"], ps["within_30m"]
        fmt = lambda r: " ".join(f"{k} {r[m]:.0f}" for k, m in (("J Err(L)", "j_err_l"), ("J Err(G)", "j_err_g"), ("V Err(L)", "v_err_l"), ("Ang", "ang_err"))) if r["n"] else "n/a"  # noqa: E731
        print(f"    {ps['matched_tracks']} of {ps['tracks']} tracks matched; all players: {fmt(a)} (mm, deg); "
              f"within 30 m of a sensor: {fmt(near)}")
    print(f"done in {time.time() - t0:.0f} s:")
    print(f"  rerun recording   {result / 'session.rrd'}   (rerun {result / 'session.rrd'})")
    print(f"  Foxglove MCAP     {result / 'result.mcap'}")
    print(f"  tracks            {result / 'tracks.csv'}")
    if pose:
        print(f"  bodies            {result / 'bodies.npz'} (scores {result / 'pose_report.md'})")
    print(f"  report            {report}")
    print(f"  simulated log     {session / 'session.mcap'} (ground truth {session / 'gt.npz'})")
    return 1 if summary["damaged"] else 0
