"""`sportcap bench tracking`: the detector and tracker, per scenario and rig, against the naive
baseline (DBSCAN + frame-to-frame Hungarian, sportcap.track.baseline), on simulated sessions,
scored against their ground truth (MOTA, IDF1, HOTA; identity switches by cause).

Sessions are simulated once into a work folder and reused while the simulator's version is the
same. Both trackers see the same frames and foreground points; frames/s counts detection and
tracking only.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Case:
    """A benchmark case: a simulator scenario on a venue, seen by a rig, with so many people; config:
    the pipeline config the rig needs (configs/pipeline/<config>.yaml; None: the default)."""

    scenario: str
    venue: str
    rig: str
    players: int
    config: str | None = None


_FOOTBALL, _COURT = ("football", "football-4x-os1-128"), ("basketball", "basketball-2x-os1-64")
CASES = {
    "open": Case("open", *_FOOTBALL, 25),
    "open-4x-vlp16": Case("open", "football", "football-4x-vlp16", 25, "sparse"),
    "open-8x-os1-128": Case("open", "football", "football-8x-os1-128", 25),
    "corner": Case("corner", *_FOOTBALL, 22),
    "free-kick": Case("free-kick", *_FOOTBALL, 25),
    "celebration": Case("celebration", *_FOOTBALL, 25),
    "fifa-drill": Case("fifa-drill", *_FOOTBALL, 10),
    "basketball": Case("basketball", *_COURT, 10),
    "screens": Case("screens", *_COURT, 10),
    "post-up": Case("post-up", *_COURT, 10),
    "rebound": Case("rebound", *_COURT, 10),
}


def session(workdir: str | Path, name: str, seed: int, duration_s: float, players: int | None = None) -> Path:
    """The folder of case `name`'s session for this seed, simulated first unless it is current."""
    from sportcap.sim.session import SimConfig, is_current, simulate

    case = CASES[name]
    n = players or case.players
    out = Path(workdir) / f"{name}-{n}p-{duration_s:g}s-seed{seed}"
    if not is_current(out):
        print(f"simulating {out.name} ...", flush=True)
        simulate(SimConfig(venue=case.venue, sensors=case.rig, players=n, duration_s=duration_s, seed=seed,
                           scenario=case.scenario), out, progress=False)
    return out


def track_session(folder: Path, venue: str, config=None, baseline: bool = True) -> dict:
    """Detection and tracking of a simulated session: per tracker ("ours"; "offline", ours through
    the offline pass; and "baseline" if asked), (timestamps_ns, ids per frame, positions per frame,
    seconds spent)."""
    from sportcap.detect import Detector
    from sportcap.ingest import frames
    from sportcap.pipeline import PipelineConfig
    from sportcap.track import Tracker
    from sportcap.track.baseline import BaselineTracker, dbscan_detections
    from sportcap.track.offline import Stitcher
    from sportcap.venue import load_venue

    cfg = config or PipelineConfig.load()
    detector, ours, base = Detector(load_venue(venue), cfg.detector), Tracker(cfg.tracker), BaselineTracker()
    if cfg.detector.background_warmup_s > 0:  # as sportcap process does
        detector.warm_up(frames(folder / "session.mcap"))
    out = {name: ([], [], [], 0.0) for name in ("ours", "offline", "baseline")[:3 if baseline else 2]}
    stitcher = Stitcher(cfg.tracker)

    def offline(done, seconds):
        ts, ids, pos, total = out["offline"]
        for (stamp, tracks), rename in done:
            shown = [t for t in tracks if rename[t.track_id] is not None]  # None: a ghost, withheld
            ts.append(stamp)
            ids.append(np.array([rename[t.track_id] for t in shown], np.int64))
            pos.append(np.array([t.position for t in shown], np.float64).reshape(-1, 3))
        out["offline"] = (ts, ids, pos, total + seconds)

    for k, frame in enumerate(frames(folder / "session.mcap")):
        t0 = time.perf_counter()
        predicted = ours.predict(frame.observed_ns)[1] if k else None
        det = detector.detect(frame, predicted)
        t1 = time.perf_counter()
        mine = ours.update(det.detections)
        runs = [("ours", mine, time.perf_counter() - t0)]
        t2 = time.perf_counter()
        offline(stitcher.push(frame.observed_ns, mine, (frame.observed_ns, mine)), time.perf_counter() - t2 + runs[0][2])
        if baseline:
            t2 = time.perf_counter()
            runs.append(("baseline", base.update(dbscan_detections(det.moving_points, frame.observed_ns)),
                         (t1 - t0) + time.perf_counter() - t2))
        for name, tracks, dt in runs:
            ts, ids, pos, total = out[name]
            ts.append(frame.observed_ns)
            ids.append(np.array([t.track_id for t in tracks], np.int64))
            pos.append(np.array([t.position for t in tracks], np.float64).reshape(-1, 3))
            out[name] = (ts, ids, pos, total + dt)
    offline(stitcher.flush(), 0.0)
    return out


def score(folder: Path, venue: str, ts, ids, pos) -> dict:
    """sportcap.evaluate's summary of tracks against the session's gt.npz, with the identity
    switches by cause (sportcap.track.causes) under "switches_<cause>"."""
    from sportcap import evaluate
    from sportcap.track.causes import CAUSES, switch_causes
    from sportcap.venue import load_venue

    gt = evaluate.read(folder / "gt.npz")
    result = evaluate.evaluate(gt, evaluate.TrackSet(np.array(ts, np.int64), ids, pos, "points"))
    causes = switch_causes(result, gt, np.asarray(load_venue(venue).activity_zone, np.float64))
    return {**evaluate.summary_json(result), **{f"switches_{c}": causes[c] for c in CAUSES}}


def bench_tracking(workdir, seeds=(101, 102), cases=("open", "corner", "basketball"), duration_s: float = 60.0,
                   players: int | None = None, config: str | None = None) -> list[dict]:
    """Rows of scores per case, seed and tracker (see the module docstring), printed as a table;
    config: the pipeline config whose detector and tracker run (default: each case's own, see Case)."""
    import torch

    from sportcap.pipeline import PipelineConfig
    from sportcap.track.causes import CAUSES

    torch.set_num_threads(1)
    rows = []
    for name in cases:
        case = CASES[name]
        cfg = PipelineConfig.load(config or case.config)
        print(f"{name}: pipeline config {config or case.config or 'default'}", flush=True)
        for seed in seeds:
            folder = session(workdir, name, seed, duration_s, players)
            for tracker, (ts, ids, pos, seconds) in track_session(folder, case.venue, cfg).items():
                rows.append({"case": name, "seed": seed, "tracker": tracker, "config": config or case.config or "default",
                             **score(folder, case.venue, ts, ids, pos),
                             "frames_per_s": len(ts) / seconds})
    print(f"{'case':16s} {'seed':>5s} {'tracker':9s} {'MOTA':>6s} {'IDF1':>6s} {'HOTA':>6s} {'DetA':>6s} {'AssA':>6s} "
          f"{'IDs':>5s} {'(contact occl. zone other)':>27s} {'FP':>6s} {'FN':>6s} {'fps':>6s}")
    for r in rows:
        why = " ".join(f"{r[f'switches_{c}']:d}" for c in CAUSES)
        print(f"{r['case']:16s} {r['seed']:5d} {r['tracker']:9s} {r['mota']:6.3f} {r['idf1']:6.3f} {r['hota']:6.3f} "
              f"{r['deta']:6.3f} {r['assa']:6.3f} {r['num_switches']:5d} {why:>27s} {r['num_false_positives']:6d} "
              f"{r['num_misses']:6d} {r['frames_per_s']:6.1f}")
    return rows
