"""Pairs of tracks that stay closer than two bodies can stand, and whether one of them is a ghost.

Two players' centres rarely stay within a torso's depth (0.3-0.35 m) of each other for long: a
post-up holds them about 0.45 m apart. A track that does stay that close to another for seconds
is usually a ghost: a prediction left without a body of its own (a fallen player's, or one that
drifted off its player), given part of a neighbour's cluster by the split among predictions. This
script finds such runs in the offline output of simulated sessions and says, from the ground
truth, what share of each track's frames in the run matched nobody (false positives).

Per session folder (session.mcap, scene.json, gt.npz: what `sportcap bench tracking` writes),
detection, tracking and the offline pass run as in the benchmark.

    python tools/glued_tracks.py out/bench/corner-22p-30s-seed5{00,01,02,03,04,05,06,07,08,09,10,11}
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def glued_runs(ids: list[np.ndarray], pos: list[np.ndarray], max_m: float, min_frames: int,
               gap: int = 2) -> list[tuple[int, int, int, int]]:
    """(a, b, first frame, last frame) of each run of at least min_frames frames in which tracks
    a < b are closer than max_m, a run going on over at most `gap` frames without it.

    ids: per frame (K,) track ids; pos: per frame (K, >= 2) positions, x, y first.
    """
    hits: dict[tuple[int, int], list[int]] = {}
    for f, (i, p) in enumerate(zip(ids, pos)):
        if len(i) < 2:
            continue
        d = np.linalg.norm(p[:, None, :2] - p[None, :, :2], axis=-1)
        for x, y in zip(*np.nonzero(np.triu(d < max_m, 1))):
            a, b = sorted((int(i[x]), int(i[y])))
            hits.setdefault((a, b), []).append(f)
    runs = []
    for (a, b), frames in sorted(hits.items()):
        f = np.array(frames)
        for seg in np.split(f, np.flatnonzero(np.diff(f) > gap + 1) + 1):
            if seg[-1] - seg[0] + 1 >= min_frames:
                runs.append((a, b, int(seg[0]), int(seg[-1])))
    return runs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--max-m", type=float, default=0.35, help="closer than this is closer than two bodies")
    ap.add_argument("--min-s", type=float, default=1.5, help="for at least this long")
    args = ap.parse_args()
    from sportcap import evaluate
    from sportcap.track.benchmark import track_session

    total = ghosts = 0
    for folder in args.folders:
        venue = json.loads((folder / "scene.json").read_text())["config"]["venue"]
        ts, ids, pos, _ = track_session(folder, venue, baseline=False)["offline"]
        stamps = np.array(ts, np.int64)
        r = evaluate.evaluate(evaluate.read(folder / "gt.npz"), evaluate.TrackSet(stamps, ids, pos, "points"))
        pf = r["per_frame"]
        matched = set(zip(np.asarray(pf["match_frame"]).tolist(), np.asarray(pf["match_pred"]).tolist()))
        rate = 1e9 / np.median(np.diff(stamps)) if len(stamps) > 1 else 10.0
        # the scored frames, numbered as the evaluation's matches are (-1: no prediction there)
        scored_ids = [ids[k] if k >= 0 else np.zeros(0, np.int64) for k in pf["pred_frames"]]
        scored_pos = [pos[k] if k >= 0 else np.zeros((0, 3)) for k in pf["pred_frames"]]
        for a, b, f0, f1 in glued_runs(scored_ids, scored_pos, args.max_m, round(args.min_s * rate)):
            share = [np.mean([(f, t) not in matched for f in range(f0, f1 + 1) if t in scored_ids[f]]) for t in (a, b)]
            total += 1
            ghosts += max(share) >= 0.9
            print(f"{folder.name}: tracks {a} and {b}, {f0 / rate:.1f}-{f1 / rate:.1f} s, "
                  f"unmatched {share[0]:.2f} / {share[1]:.2f}", flush=True)
    print(f"{total} runs closer than {args.max_m:g} m for {args.min_s:g} s or more; "
          f"{ghosts} with a track unmatched in 90 % of its frames or more")


if __name__ == "__main__":
    main()
