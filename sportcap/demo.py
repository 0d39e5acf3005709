"""`sportcap demo`: simulate a short football session, process it, score it, say where everything is."""

from __future__ import annotations

import json
import time
from pathlib import Path


def run_demo(out: Path, players: int = 25, duration_s: float = 20.0, seed: int = 0) -> int:
    from sportcap import evaluate
    from sportcap.process import PipelineConfig, process
    from sportcap.sim.session import SimConfig, simulate

    t0 = time.time()
    out = Path(out)
    session, result = out / "session", out / "result"
    print(f"1/3 simulating {duration_s:g} s of football: {players} people, four OS1-128 (seed {seed})")
    sim = simulate(SimConfig(players=players, duration_s=duration_s, seed=seed), session)
    print(f"    {sim.frames} frames, {sim.points / max(sim.sweeps, 1):.0f} points a sweep, {sim.frames / sim.seconds:.1f} frames/s")
    print("2/3 processing the log: detection, tracking, exports")
    summary = process(session / "session.mcap", result, PipelineConfig.load())
    print(f"    {summary['frames']} frames, {summary['tracks']} tracks, {summary['frames_per_s']} frames/s")
    print("3/3 scoring against the ground truth")
    gt = evaluate.read(session / "gt.npz")
    pred = evaluate.read(result / "tracks.csv")
    scores = evaluate.evaluate(gt, pred)
    report = result / "report.md"
    evaluate.write_report(scores, gt, pred, report)
    s = evaluate.summary_json(scores)
    (result / "scores.json").write_text(json.dumps(s, indent=1))
    print(f"    MOTA {s['mota']:.3f}  IDF1 {s['idf1']:.3f}  HOTA {s['hota']:.3f}  ID switches {s['num_switches']}")
    print(f"done in {time.time() - t0:.0f} s:")
    print(f"  rerun recording   {result / 'session.rrd'}   (rerun {result / 'session.rrd'})")
    print(f"  Foxglove MCAP     {result / 'result.mcap'}")
    print(f"  tracks            {result / 'tracks.csv'}")
    print(f"  report            {report}")
    print(f"  simulated log     {session / 'session.mcap'} (ground truth {session / 'gt.npz'})")
    return 1 if summary["damaged"] else 0
