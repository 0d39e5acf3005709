"""Bird's-eye clustering of moving points: linked cells of a 0.1 m grid, then splits of merged players.

Cost follows the occupied area, not the pitch: points are first grouped on a coarse grid (cells
wider than the linking distance, so no fine cluster spans two groups), and only the groups'
bounding boxes are rasterised at the fine size, packed side by side with empty margins into one
small image that every filter runs on once.

Linking: far players come as a few vertical scan lines up to 0.4 m apart (0.35 degree columns at
60 m), so occupied cells are dilated by `link_cells` before 8-connected labelling. Players in
contact then share a cluster and are split by height peaks (a head each, with a dip between) or,
where the tracker predicts two or more players in the cluster and at least as many as it has
peaks, by the nearest predicted position (the predictions first moved to the centres of the
upper bodies nearest them: k-means).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

_EIGHT = np.ones((3, 3), bool)


def disk(radius: int) -> np.ndarray:
    """(2 r + 1, 2 r + 1) bool disk of cells within `radius` cells of the centre."""
    d = np.arange(-radius, radius + 1)
    return d[:, None] ** 2 + d[None, :] ** 2 <= radius * radius + radius  # + r: a rounder small disk


@dataclass(frozen=True)
class Raster:
    """Groups of points rasterised into one packed image.

    cell (M, 2) int64: each point's packed cell; occupied, height (H, W): occupancy and per-cell max
    z (0 where empty); label (H, W) int32: 8-connected components of the dilated occupancy (0 =
    none); group g occupies packed rows from start[g] on, world cell = packed cell - shift[g].
    coarse (C0, C1) int32: coarse group label + 1 per coarse cell, offset by coarse_min.
    """

    cell: np.ndarray
    occupied: np.ndarray
    height: np.ndarray
    label: np.ndarray
    components: int
    start: np.ndarray
    shift: np.ndarray
    coarse: np.ndarray
    coarse_min: np.ndarray
    coarse_cells: int
    cell_m: float


def rasterise(xy: np.ndarray, z: np.ndarray, cell_m: float, link_cells: int, pad_cells: int) -> Raster:
    """Rasterise (M, 2) ground-plane points with heights (M,), M >= 1 (see the module docstring)."""
    c = np.floor(xy / cell_m).astype(np.int64)
    S = 2 * link_cells + 2  # dilated cells further apart than 2 r + 1 cells cannot touch
    cc = c // S
    cmin = cc.min(0)
    cc -= cmin
    occ = np.zeros(tuple(cc.max(0) + 1), bool)
    occ[cc[:, 0], cc[:, 1]] = True
    coarse, G = ndimage.label(occ, _EIGHT)
    g = coarse[cc[:, 0], cc[:, 1]] - 1
    lo = np.full((G, 2), np.iinfo(np.int64).max)
    hi = np.full((G, 2), np.iinfo(np.int64).min)
    np.minimum.at(lo, g, c)
    np.maximum.at(hi, g, c)
    size = hi - lo + 1 + 2 * pad_cells
    start = np.cumsum(size[:, 0]) - size[:, 0]
    shift = np.stack([start + pad_cells, np.full(G, pad_cells)], 1) - lo
    p = c + shift[g]
    occupied = np.zeros((int(size[:, 0].sum()), int(size[:, 1].max())), bool)
    occupied[p[:, 0], p[:, 1]] = True
    height = np.zeros(occupied.shape, np.float32)
    np.maximum.at(height, (p[:, 0], p[:, 1]), z.astype(np.float32))
    label, n = ndimage.label(ndimage.binary_dilation(occupied, disk(link_cells)), _EIGHT)
    return Raster(p, occupied, height, label.astype(np.int32), int(n), start, shift, coarse.astype(np.int32), cmin, S,
                  cell_m)


def locate(r: Raster, xy: np.ndarray, radius_cells: int) -> np.ndarray:
    """Component (0-based, -1 = none) of each (K, 2) ground-plane position: the one at its cell, or
    the nearest within `radius_cells` (a prediction can be a little off its cluster)."""
    if len(xy) == 0:
        return np.zeros(0, np.int64)
    c = np.floor(xy / r.cell_m).astype(np.int64)
    d = np.arange(-radius_cells, radius_cells + 1)
    off = np.stack(np.meshgrid(d, d, indexing="ij"), -1).reshape(-1, 2)
    off = off[np.argsort((off**2).sum(1), kind="stable")]  # nearest first
    q = c[:, None, :] + off[None]  # (K, W, 2) world cells
    cc = q // r.coarse_cells - r.coarse_min
    inside = ((cc >= 0) & (cc < r.coarse.shape)).all(-1)
    g = np.where(inside, r.coarse[np.where(inside, cc[..., 0], 0), np.where(inside, cc[..., 1], 0)] - 1, -1)
    p = q + r.shift[np.maximum(g, 0)]
    inside &= (g >= 0) & ((p >= 0) & (p < r.label.shape)).all(-1)
    lab = np.where(inside, r.label[np.where(inside, p[..., 0], 0), np.where(inside, p[..., 1], 0)], 0)
    first = np.argmax(lab > 0, axis=1)
    return lab[np.arange(len(xy)), first].astype(np.int64) - 1


def height_peaks(r: Raster, radius_cells: int, min_z: float) -> np.ndarray:
    """Packed cells (P, 2) that are the highest within `radius_cells` and at least `min_z` high."""
    top = ndimage.maximum_filter(r.height, footprint=disk(radius_cells), mode="constant")
    return np.argwhere(r.occupied & (r.height >= top) & (r.height >= min_z))


def head_dip(xy: np.ndarray, z: np.ndarray, sensor: np.ndarray, a: np.ndarray, b: np.ndarray, head_r: float,
             step: float, sensors: np.ndarray, gap_m: float = 0.2, gap_points: int = 8) -> float:
    """The deepest dip any one sensor sees between two heads at ground-plane points a, b (2,).

    For each sensor in `sensors`: its highest points within `head_r` of a and of b, and the
    highest of its points in each `step`-long bin of the corridor (2 head_r wide) between them;
    the dip is the lower head minus the lowest bin that holds points. Where the sensor sees each
    head with `gap_points` points or more and the corridor has no points over `gap_m` of its
    length, the dip goes to the floor (the lower head's height): the gap between two bodies
    that their arms or shoulders link into one cluster. A far sensor's scan lines are 0.2-0.4 m
    apart, so an empty stretch is no evidence where a head shows fewer points, nor are heads that
    one sensor does not both see. xy (M, 2), z (M,), sensor (M,) small ints: the cluster's points
    (only those within head_r of the segment's bounding box count; none: -inf).
    """
    if len(z) == 0:
        return -np.inf
    seg = b - a
    L = float(np.hypot(*seg))
    d = xy - a
    t = (d @ seg) / L  # along, m
    off = np.abs(d[:, 0] * seg[1] - d[:, 1] * seg[0]) / L  # across, m
    na, nb = np.hypot(*d.T) <= head_r, np.hypot(*(xy - b).T) <= head_r
    mid = (off <= head_r) & (t >= head_r) & (t <= L - head_r)
    nbins = max(int(np.ceil((L - 2 * head_r) / step)), 1)
    bins = np.minimum(((t - head_r) / step).astype(np.int64), nbins - 1)
    best = -np.inf
    for s in sensors:  # a handful: a loop beats per-sensor scatters at a few hundred points
        on = sensor == s
        m, ha, hb = on & mid, on & na, on & nb
        if not (ha.any() and hb.any()):
            continue
        prof = np.full(nbins, -np.inf)
        np.maximum.at(prof, bins[m], z[m])
        heads = min(z[ha].max(), z[hb].max())
        if min(ha.sum(), hb.sum()) >= gap_points and _longest_empty(prof) * step >= gap_m:
            best = max(best, heads)
        elif m.any():
            best = max(best, heads - prof[np.isfinite(prof)].min())
    return float(best)


def _longest_empty(prof: np.ndarray) -> int:
    """The longest run of bins without points (-inf) in a (B,) profile."""
    edges = np.diff(np.concatenate([[0], np.isneginf(prof).astype(np.int8), [0]]))
    return int((np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)).max(initial=0))


def split_seeds(r: Raster, peaks: np.ndarray, xy: np.ndarray, z: np.ndarray, sensor: np.ndarray, comp: np.ndarray,
                min_sensor_points: int, min_sep_m: float, min_dip_m: float, head_r: float, max_peaks: int = 24,
                max_pairs: int = 200, max_pair_m: float = 1.5, counts: dict | None = None, gap_m: float = 0.2,
                gap_points: int = 8) -> dict[int, np.ndarray]:
    """Ground-plane positions (S, 2), S >= 2, of the heads of each component that holds more than one.

    Only a component that some sensor sees with `min_sensor_points` points can be split: a far
    player is a few scan lines whose tops look like heads. Its peaks are taken highest first, and
    one is kept if, against every kept one, it is `min_sep_m` away and one sensor sees a dip of
    `min_dip_m` between them (see head_dip, with `gap_m` and `gap_points`). One sensor sees a
    player at one instant, while unsynchronised sensors see a runner at places up to a metre
    apart: heads that only different sensors see are not two players. xy (M, 2), z (M,), sensor
    (M,), comp (M,): all points.

    Cost: a vegetated slope is one component of thousands of points with hundreds of peaks, and
    the search is quadratic in its peaks. So a component offers at most its `max_peaks` highest
    (a dozen players in a heap, a head and a raised hand each), peaks more than `max_pair_m` apart
    need no dip (one body reaches less far: a head and a raised hand are within a metre), each dip
    looks only at the points near its pair (found in the component's points sorted by x), and a
    frame evaluates at most
    `max_pairs` candidate pairs, components with the fewest points first: a blob that would spend
    more is left unsplit by its peaks (the tracker's predictions may still split it). `counts`,
    when given, gets "split_pairs" (pairs evaluated) and "split_unsearched" (components left).
    """
    pcomp = r.label[peaks[:, 0], peaks[:, 1]] - 1
    S = int(sensor.max()) + 1
    per = np.bincount(comp * S + sensor, minlength=r.components * S).reshape(r.components, S)
    dense = per.max(1) >= min_sensor_points
    many = np.flatnonzero((np.bincount(pcomp, minlength=r.components) >= 2) & dense)
    out: dict[int, np.ndarray] = {}
    pairs = unsearched = 0
    if len(many):
        order = np.argsort(comp, kind="stable")
        bounds = np.concatenate([[0], np.cumsum(np.bincount(comp, minlength=r.components))])
        many = many[np.argsort(np.diff(bounds)[many], kind="stable")]
    for k in many:
        p = peaks[pcomp == k]
        p = p[np.argsort(-r.height[p[:, 0], p[:, 1]], kind="stable")][:max_peaks]
        g = np.searchsorted(r.start, p[:, 0], side="right") - 1
        pxy = (p - r.shift[g] + 0.5) * r.cell_m
        idx = order[bounds[k]:bounds[k + 1]]
        idx = idx[np.argsort(xy[idx, 0], kind="stable")]
        x_sorted = xy[idx, 0]
        views = np.flatnonzero(per[k] >= max(min_sensor_points // 2, 1))
        kept: list[int] = []
        cut = False
        for i in range(len(p)):
            if kept and np.hypot(*(pxy[kept] - pxy[i]).T).min() < min_sep_m:
                continue
            apart = True
            for j in kept:
                if np.hypot(*(pxy[i] - pxy[j])) > max_pair_m:
                    continue  # farther apart than one body reaches: two players, whatever lies between
                if pairs >= max_pairs:
                    cut = True
                    break
                pairs += 1
                lo, hi = np.minimum(pxy[i], pxy[j]) - head_r, np.maximum(pxy[i], pxy[j]) + head_r
                near = idx[np.searchsorted(x_sorted, lo[0]):np.searchsorted(x_sorted, hi[0], side="right")]
                near = near[(xy[near, 1] >= lo[1]) & (xy[near, 1] <= hi[1])]
                if head_dip(xy[near], z[near], sensor[near], pxy[j], pxy[i], head_r, r.cell_m, views,
                            gap_m, gap_points) < min_dip_m:
                    apart = False
                    break
            if cut:
                break
            if apart:
                kept.append(i)
        if cut:
            unsearched += 1
        elif len(kept) >= 2:
            out[int(k)] = pxy[kept]
    if counts is not None:
        counts["split_pairs"], counts["split_unsearched"] = pairs, unsearched
    return dict(sorted(out.items()))  # in component order, which numbers the parts


def voronoi(xy: np.ndarray, z: np.ndarray, seeds: np.ndarray, min_points: int, max_bottom: float) -> np.ndarray:
    """Nearest of (S, 2) seeds for each of (M, 2) points at heights (M,), dropping (the smallest
    first) seeds whose part has fewer than `min_points` points or none below `max_bottom`: a
    part without legs is an arm or a shoulder, not a player. (M,) int64 index into the seeds
    that remain, renumbered 0.."""
    S = len(seeds)
    alive = np.ones(S, bool)
    d = (xy[:, :1] - seeds[None, :, 0]) ** 2 + (xy[:, 1:] - seeds[None, :, 1]) ** 2  # (M, S)
    near = d.argmin(1)
    low = z <= max_bottom
    while True:
        count = np.bincount(near, minlength=S)
        bad = alive & ((count < min_points) | (np.bincount(near[low], minlength=S) == 0))
        if alive.sum() == 1 or not bad.any():
            return (np.cumsum(alive) - 1)[near]
        drop = np.flatnonzero(bad)[count[bad].argmin()]
        alive[drop] = False
        d[:, drop] = np.inf
        moved = near == drop  # only the dropped seed's points change seed
        near[moved] = d[moved].argmin(1)


def cluster(
    xy: np.ndarray,
    z: np.ndarray,
    sensor: np.ndarray | None = None,
    *,
    cell_m: float = 0.1,
    link_m: float = 0.2,
    peak_split: bool = True,
    peak_radius_m: float = 0.25,
    peak_min_z_m: float = 0.7,
    peak_min_sep_m: float = 0.35,
    peak_min_dip_m: float = 0.15,
    head_radius_m: float = 0.15,
    peak_gap_m: float = 0.2,
    peak_gap_points: int = 8,
    split_min_points: int = 30,
    split_max_peaks: int = 24,
    split_max_pairs: int = 200,
    split_max_pair_m: float = 1.5,
    part_min_fraction: float = 0.2,
    part_max_bottom_m: float = 0.5,
    predicted: np.ndarray | None = None,
    predicted_radius_m: float = 0.3,
    predicted_part_min_points: int = 3,
    predicted_part_max_bottom_m: float = 1.0,
    predicted_min_extent_m: float = 0.7,
    predicted_refine: int = 10,
    predicted_refine_min_z_m: float = 1.0,
    counts: dict | None = None,
) -> tuple[np.ndarray, int]:
    """Clusters of (M, 2) ground-plane points with heights (M,) from sensors (M,) (small ints; None:
    one sensor): (M,) int32 cluster per point, count.

    A linked component that a sensor sees with `split_min_points` points and that has two or more
    separated height peaks (see split_seeds; `peak_gap_m`, `peak_gap_points`: head_dip's gap_m,
    gap_points) is split among its peaks; one with two or more (K, 2) `predicted` positions
    (within `predicted_radius_m`), at least as many as the parts its peaks gave, and that reaches
    `predicted_min_extent_m` along the line through the two farthest apart (one body does not), is
    split among those instead, by the nearest, if that gives as many parts:
    a hand held out or up beside the head passes for a second head, and a peak split of a pair in
    contact then cuts the wrong way (a body and an arm) where the tracks know two bodies. A part of
    a peak split keeps at least `part_min_fraction` of the component's points and one below
    `part_max_bottom_m`, or its seed is dropped; a part of a split among predictions needs only
    `predicted_part_min_points` points and one below `predicted_part_max_bottom_m`: the tracker
    knows two players are there, and the one behind his partner may show a few points of his
    shoulders and head. Before that split the predictions are moved by up to `predicted_refine`
    k-means steps (lloyd) over the component's points at or above `predicted_refine_min_z_m`: a
    prediction lagging its player would otherwise cut through him. The peak search is bounded by
    `split_max_peaks`, `split_max_pairs` and `split_max_pair_m` (see split_seeds, which fills
    `counts`).
    """
    M = len(xy)
    if M == 0:
        return np.zeros(0, np.int32), 0
    link = max(round(link_m / cell_m), 0)
    radius = max(round(peak_radius_m / cell_m), 1)
    r = rasterise(xy, z, cell_m, link, max(link, radius) + 1)
    comp = r.label[r.cell[:, 0], r.cell[:, 1]] - 1
    n_comp = np.bincount(comp, minlength=r.components)
    order = np.argsort(comp, kind="stable")
    bounds = np.concatenate([[0], np.cumsum(n_comp)])

    def members(k: int) -> np.ndarray:
        return order[bounds[k]:bounds[k + 1]]

    parts: dict[int, np.ndarray] = {}  # component: (its points,) part index
    if peak_split:
        sensor = np.zeros(M, np.int64) if sensor is None else sensor.astype(np.int64)
        peaks = split_seeds(r, height_peaks(r, radius, peak_min_z_m), xy, z, sensor, comp, split_min_points,
                            peak_min_sep_m, peak_min_dip_m, head_radius_m, split_max_peaks, split_max_pairs,
                            split_max_pair_m, counts, peak_gap_m, peak_gap_points)
        for k, seeds in peaks.items():
            idx = members(k)
            parts[k] = voronoi(xy[idx], z[idx], seeds, max(int(np.ceil(part_min_fraction * len(idx))), 1),
                               part_max_bottom_m)
    if predicted is not None and len(predicted):
        pred = np.asarray(predicted, np.float64).reshape(-1, 2)
        at = locate(r, pred, round(predicted_radius_m / cell_m))
        for k in np.unique(at[at >= 0]):
            here = pred[at == k]
            have = int(parts[k].max()) + 1 if k in parts else 1
            idx = members(k)
            need = max(have, 2)  # the tracker decides wherever it sees as many players as the peaks
            if len(here) >= need and _extent(xy[idx], here) >= predicted_min_extent_m:
                seeds = lloyd(xy[idx], z[idx] >= predicted_refine_min_z_m, here, predicted_refine)
                split = voronoi(xy[idx], z[idx], seeds, predicted_part_min_points, predicted_part_max_bottom_m)
                if split.max() + 1 >= need:
                    parts[k] = split
    out = comp.astype(np.int64)
    n = r.components
    for k, part in parts.items():
        idx = members(k)
        out[idx[part > 0]] = n + part[part > 0] - 1
        n += int(part.max())
    return out.astype(np.int32), int(n)


def lloyd(xy: np.ndarray, use: np.ndarray, seeds: np.ndarray, iters: int) -> np.ndarray:
    """(S, 2) seeds moved by at most `iters` Lloyd (k-means) steps over the (M, 2) points where
    `use` (M,), until no point changes seed: each seed to the centroid of the points nearest it
    (a seed with none stays where it is)."""
    # Not sklearn's KMeans: it moves a centre left without points onto the farthest point, where
    # here such a seed is a player hidden behind his partner and must stay at his prediction.
    seeds = seeds.astype(np.float64, copy=True)
    p = xy[use]
    near = np.full(len(p), -1)
    for _ in range(iters if len(p) else 0):
        now = ((p[:, None] - seeds[None]) ** 2).sum(-1).argmin(1)
        if (now == near).all():
            break
        near = now
        n = np.bincount(near, minlength=len(seeds))
        has = n > 0
        for d in range(2):
            seeds[has, d] = np.bincount(near, p[:, d], len(seeds))[has] / n[has]
    return seeds


def _extent(xy: np.ndarray, seeds: np.ndarray) -> float:
    """Extent (m) of (M, 2) points along the line through the two farthest apart of (S, 2) seeds."""
    d = np.linalg.norm(seeds[:, None] - seeds[None], axis=-1)
    i, j = np.unravel_index(d.argmax(), d.shape)
    u = (seeds[j] - seeds[i]) / max(d[i, j], 1e-9)
    t = xy @ u
    return float(t.max() - t.min())


@dataclass(frozen=True)
class ClusterShape:
    """Per cluster (D,): points, ground-plane centre (D, 2), top and bottom z, footprint length
    and width (extent of the points along and across their principal axis)."""

    n_points: np.ndarray
    centre: np.ndarray
    top: np.ndarray
    bottom: np.ndarray
    length: np.ndarray
    width: np.ndarray


def shapes(xyz: np.ndarray, label: np.ndarray, n: int) -> ClusterShape:
    """Shape of each of `n` clusters of (M, 3) points labelled (M,) 0..n-1 (all vectorised)."""
    cnt = np.bincount(label, minlength=n).astype(np.float64)
    w = np.maximum(cnt, 1)
    x, y, z = (xyz[:, i].astype(np.float64) for i in range(3))
    mx, my = np.bincount(label, x, n) / w, np.bincount(label, y, n) / w
    dx, dy = x - mx[label], y - my[label]
    cxx, cyy, cxy = (np.bincount(label, v, n) for v in (dx * dx, dy * dy, dx * dy))
    th = 0.5 * np.arctan2(2 * cxy, cxx - cyy)  # principal axis
    u = dx * np.cos(th)[label] + dy * np.sin(th)[label]
    v = -dx * np.sin(th)[label] + dy * np.cos(th)[label]
    ext = []
    for a in (u, v, z):
        lo, hi = np.full(n, np.inf), np.full(n, -np.inf)
        np.minimum.at(lo, label, a)
        np.maximum.at(hi, label, a)
        ext.append((lo, hi))
    (ulo, uhi), (vlo, vhi), (zlo, zhi) = ext
    return ClusterShape(cnt.astype(np.int64), np.stack([mx, my], 1), zhi, zlo, uhi - ulo, vhi - vlo)
