"""The static scene each sensor sees: the farthest stable return per beam over its first sweeps.

Calibration needs what does not move (floor, goals, walls, trees), not the players. Each cell of
a sensor's range image (sportcap.detect.background's layout: one beam direction) keeps, over the
first `sweeps` sweeps, the farthest range it returned at least `min_fraction` of the time (within
`tolerance_m`): a player crossing a beam is nearer than the floor behind him, so his returns lose
to the floor's; a player who stands still through every sweep stays (a static object, which
registration between sensors may use and the venue fit rejects as an outlier).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from tqdm import tqdm

from sportcap.detect.background import cell_index, learn_layout
from sportcap.records import SensorFrame


def static_points(
    sweeps: Iterable[SensorFrame],
    n_sweeps: int = 20,
    tolerance_m: float = 0.1,
    min_fraction: float = 0.6,
    progress: bool = False,
) -> dict[str, np.ndarray]:
    """Per sensor, (N, 3) float64 sensor-frame points of its static scene from its first n_sweeps.

    Reading stops once every sensor seen has n_sweeps (sensors that start late are included as
    soon as they appear). Memory: n_sweeps range images per sensor.

    1. the range-image layout is learned from a sensor's first sweep;
    2. each sweep fills its cells' range and point (the mean where several returns share a cell);
    3. per cell the farthest range seen in at least min_fraction of the sweeps (within
       tolerance_m) is kept, and its point is the mean of those returns.
    """
    by: dict[str, list[SensorFrame]] = {}
    bar = tqdm(unit="sweep", desc="reading static scene", disable=not progress)
    for f in sweeps:
        got = by.setdefault(f.sensor, [])
        if len(got) < n_sweeps:
            got.append(f)
            bar.update(1)
        if all(len(v) >= n_sweeps for v in by.values()) and len(got) >= n_sweeps:
            break
    bar.close()
    return {s: _farthest_stable(fs, tolerance_m, min_fraction) for s, fs in by.items()}


def _farthest_stable(sweeps: list[SensorFrame], tol: float, min_fraction: float) -> np.ndarray:
    valid = [f for f in sweeps if len(f.points)]
    if not valid:
        return np.zeros((0, 3))
    first = valid[0]
    ok0 = np.isfinite(first.points).all(1) & (np.linalg.norm(first.points, axis=1) > 0)
    layout = learn_layout(first.points[ok0], first.ring[ok0])
    K = len(valid)
    rng = np.zeros((K, layout.cells), np.float32)
    pts = np.zeros((K, layout.cells, 3), np.float64)
    for k, f in enumerate(valid):
        ok = np.isfinite(f.points).all(1)
        cell, r = cell_index(layout, f.points[ok], f.ring[ok])
        good = r > 0
        cell, r, p = cell[good], r[good], f.points[ok][good].astype(np.float64)
        n = np.bincount(cell, minlength=layout.cells)
        rng[k] = np.bincount(cell, r, layout.cells) / np.maximum(n, 1)
        for j in range(3):
            pts[k, :, j] = np.bincount(cell, p[:, j], layout.cells) / np.maximum(n, 1)
    seen = rng > 0
    # candidate = the farthest range whose support (returns within tol of it) is large enough:
    # try the farthest, then the next farthest, ... (players only ever shorten a beam)
    order = np.sort(np.where(seen, rng, -np.inf), axis=0)[::-1]
    need = max(1, int(np.ceil(min_fraction * K)))
    chosen = np.full(layout.cells, -np.inf, np.float32)
    for cand in order:
        free = ~np.isfinite(chosen) & np.isfinite(cand)
        if not free.any():
            continue
        support = (np.abs(rng[:, free] - cand[free]) < tol) & seen[:, free]
        good = support.sum(0) >= need
        idx = np.flatnonzero(free)[good]
        chosen[idx] = cand[idx]
    keep = np.isfinite(chosen)
    use = (np.abs(rng - chosen) < tol) & seen & keep
    w = use.sum(0)
    out = (pts * use[..., None]).sum(0)[keep] / w[keep, None]
    return out
