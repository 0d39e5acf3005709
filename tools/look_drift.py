"""How far each look of the offline pass drifts for one player from one window to the next.

The offline pass (sportcap.track.offline) compares what two tracks looked like before a contact
with what they look like after it, each look a median over offline_window_s, in units of its
sigma (offline_intensity_sigma, offline_head_sigma, offline_height_sigma_m). A sigma smaller
than a player's own drift between windows turns that drift into evidence of a swap. This script
measures the drift on simulated sessions, where the truth says who each track is.

Per session folder (session.mcap, scene.json, gt.npz: what `sportcap bench tracking` writes),
detection and tracking run as in the benchmark. Each reported track is labelled with the player
whose pelvis is nearest it at the frame's time (within --match-m, and that player's nearest
track), and only the frames the offline pass would use count: no other track within
offline_clean_m, a detection of Stitcher.LOOK_POINTS points or more. Per player and look, a
window's median needs 3 values; the differences between consecutive windows of one player give
the look's sigma per window, 1.4826 MAD / sqrt(2) (robust to the window whose track briefly
followed someone else), and the 90th and 99th percentiles of the absolute difference (its tail).

    python tools/look_drift.py out/bench/corner-22p-30s-seed50{0,1,2,3,4,5,6,7,8,9}
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

LOOKS = (("intensity", "offline_intensity_sigma"), ("head intensity", "offline_head_sigma"),
         ("top", "offline_height_sigma_m"))


def session_looks(folder: Path, match_m: float) -> dict[int, list[tuple[float, np.ndarray]]]:
    """{player: [(seconds, (3,) look)]} over the clean frames of one simulated session."""
    from sportcap.detect import Detector
    from sportcap.ingest import frames
    from sportcap.pipeline import PipelineConfig
    from sportcap.track import Tracker
    from sportcap.track.offline import Stitcher
    from sportcap.track.tracker import log_intensity
    from sportcap.venue import load_venue

    venue = json.loads((folder / "scene.json").read_text())["config"]["venue"]
    gt = np.load(folder / "gt.npz")
    pelvis, gt_ns = gt["joints"][:, :, 0, :2], gt["timestamps_ns"].astype(np.float64)
    cfg = PipelineConfig.load()
    detector, tracker = Detector(load_venue(venue), cfg.detector), Tracker(cfg.tracker)
    if cfg.detector.background_warmup_s > 0:
        detector.warm_up(frames(folder / "session.mcap"))
    out: dict[int, list[tuple[float, np.ndarray]]] = {}
    for k, frame in enumerate(frames(folder / "session.mcap")):
        predicted = tracker.predict(frame.observed_ns)[1] if k else None
        tracks = tracker.update(detector.detect(frame, predicted).detections)
        if not tracks:
            continue
        xy = np.array([t.position[:2] for t in tracks])
        here = np.stack([np.interp(frame.observed_ns, gt_ns, pelvis[p, :, c]) for p in range(len(pelvis))
                         for c in range(2)]).reshape(len(pelvis), 2)
        d = np.linalg.norm(xy[:, None] - here[None], axis=-1)  # (K, P)
        apart = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(len(xy)) * 1e9
        clean = apart.min(1) >= cfg.tracker.offline_clean_m
        for i, t in enumerate(tracks):
            p = int(d[i].argmin())
            if not clean[i] or t.n_points < Stitcher.LOOK_POINTS or d[i, p] > match_m or int(d[:, p].argmin()) != i:
                continue
            look = np.array([log_intensity(np.array([t.intensity]))[0], log_intensity(np.array([t.head_intensity]))[0],
                             t.top])
            out.setdefault(p, []).append((frame.observed_ns * 1e-9, look))
    return out


def window_steps(samples: list[tuple[float, np.ndarray]], window_s: float) -> np.ndarray:
    """(N, 3) differences of each look's median between consecutive windows of one player (NaN
    where either window has fewer than 3 values of that look)."""
    t = np.array([s for s, _ in samples])
    v = np.array([x for _, x in samples]).reshape(-1, 3)
    w = np.floor((t - t.min()) / window_s).astype(np.int64)
    med = {}
    for k in np.unique(w):
        x = v[w == k]
        med[int(k)] = np.array([np.median(x[np.isfinite(x[:, c]), c]) if np.isfinite(x[:, c]).sum() >= 3 else np.nan
                                for c in range(3)])
    return np.array([med[k + 1] - med[k] for k in med if k + 1 in med]).reshape(-1, 3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--window-s", type=float, default=None, help="window length (default: offline_window_s)")
    ap.add_argument("--match-m", type=float, default=0.5, help="a track further from every pelvis is nobody's")
    args = ap.parse_args()
    from sportcap.pipeline import PipelineConfig

    cfg = PipelineConfig.load().tracker
    window = args.window_s or cfg.offline_window_s
    steps = []
    for folder in args.folders:
        for samples in session_looks(folder, args.match_m).values():
            steps.append(window_steps(samples, window))
        print(f"{folder.name}: done", flush=True)
    s = np.concatenate(steps) if steps else np.zeros((0, 3))
    print(f"{len(args.folders)} sessions, windows of {window:g} s")
    print(f"{'look':16s} {'pairs':>6s} {'sigma':>7s} {'p90 |step|':>10s} {'p99 |step|':>10s} {'config':>8s}")
    for c, (name, key) in enumerate(LOOKS):
        x = s[np.isfinite(s[:, c]), c]
        sigma = 1.4826 * np.median(np.abs(x - np.median(x))) / np.sqrt(2) if len(x) else np.nan
        p90, p99 = np.percentile(np.abs(x), [90, 99]) if len(x) else (np.nan, np.nan)
        print(f"{name:16s} {len(x):6d} {sigma:7.3f} {p90:10.3f} {p99:10.3f} {getattr(cfg, key):8.3f}")


if __name__ == "__main__":
    main()
