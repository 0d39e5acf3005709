"""Team shape per frame: centroid, width, length, convex-hull area, defensive line, distance
between lines.

A team's players in a frame are the rows of its tracks at that frame. The side a team defends
is where its centroid lies relative to the other team's (its kick-off half when the other team
has nobody on the frame). With `exclude_keeper`, the shape leaves out the player nearest the
team's own goal line. Depth is the distance from the own goal line along the pitch; the outfield
players sorted by depth form lines in the proportions of `lines` (4-4-2 from the back: the
deepest 40 %, the next 40 %, the last 20 %, rounded), each line's depth is its players' mean,
the defensive line's height is the first line's depth and the distances between lines the
differences of consecutive lines' depths.
"""

from __future__ import annotations

import numpy as np

from sportcap.analytics.config import ShapeConfig

SHAPE_COLUMNS = ("players", "centroid_x", "centroid_y", "width_m", "length_m", "hull_area_m2", "defensive_line_m")


def hull_area(points: np.ndarray) -> np.ndarray:
    """(F, M, 2) points per frame (NaN rows: absent) -> (F,) area of their convex hull, m^2
    (0 below three points or when they are collinear; NaN with none).

    Andrew's monotone chain run on all frames at once, so a match's 100,000 team-frames take a
    fraction of a second; scipy.spatial.ConvexHull (Qhull) costs 50-200 us a call, seconds for
    a match, and is this function's reference in the tests.
    """
    F, M = points.shape[:2]
    present = np.isfinite(points).all(-1)
    any_p = present.any(1)
    first = np.argmax(present, 1)
    # absent rows take the frame's first point: a repeated point does not change the hull
    p = np.where(present[..., None], points, points[np.arange(F), first][:, None])
    p = np.nan_to_num(p)
    order = np.lexsort((p[..., 1], p[..., 0]), axis=-1)
    p = np.take_along_axis(p, order[..., None], 1)
    rows = np.arange(F)
    total = np.zeros(F)
    for chain in (p, p[:, ::-1]):  # lower hull left to right, then upper hull right to left
        X, Y = chain[..., 0], chain[..., 1]
        stack = np.zeros((F, M), np.int64)
        size = np.zeros(F, np.int64)
        for i in range(M):
            act = np.flatnonzero(size >= 2)  # frames that may pop: their last turn is not left
            while act.size:
                s = size[act]
                a, b = stack[act, s - 2], stack[act, s - 1]
                ax, ay, bx, by = X[act, a], Y[act, a], X[act, b], Y[act, b]
                cross = (bx - ax) * (Y[act, i] - by) - (by - ay) * (X[act, i] - bx)
                act = act[cross <= 1e-12]
                size[act] -= 1
                act = act[size[act] >= 2]
            stack[rows, size] = i
            size += 1
        qx, qy = np.take_along_axis(X, stack, 1), np.take_along_axis(Y, stack, 1)
        edge = np.arange(M - 1)[None] < (size - 1)[:, None]
        total += np.where(edge, qx[:, :-1] * qy[:, 1:] - qx[:, 1:] * qy[:, :-1], 0.0).sum(1)
    return np.where(any_p, 0.5 * np.abs(total), np.nan)


def line_depths(depth: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """(F, M) depths (NaN: absent) -> (F, L) mean depth of each line: the players sorted by
    depth, split by the cumulative fractions (L,) of their number, rounded (NaN for an empty line)."""
    d = np.sort(depth, 1)  # NaN last
    n = np.isfinite(d).sum(1)
    cs = np.concatenate([np.zeros((len(d), 1)), np.cumsum(np.nan_to_num(d), 1)], 1)
    bounds = np.rint(np.cumsum(fractions)[None] * n[:, None]).astype(np.int64)
    lo = np.concatenate([np.zeros((len(d), 1), np.int64), bounds[:, :-1]], 1)
    count = bounds - lo
    sums = np.take_along_axis(cs, bounds, 1) - np.take_along_axis(cs, lo, 1)
    return np.divide(sums, count, out=np.full(count.shape, np.nan), where=count > 0)


def dense(frame: np.ndarray, values: np.ndarray, frames: int) -> np.ndarray:
    """(R,) frame indices in [0, F) and (R, C) values -> (F, M, C), M the most rows of a frame,
    NaN padded (rows keep their order within a frame)."""
    order = np.argsort(frame, kind="stable")
    f = frame[order]
    first = np.searchsorted(f, np.arange(frames))
    slot = np.arange(len(f)) - first[f]
    M = int(slot.max()) + 1 if len(f) else 1
    out = np.full((frames, M, values.shape[1]), np.nan)
    out[f, slot] = values[order]
    return out


def team_shape(
    frame: np.ndarray,
    xy: np.ndarray,
    team: np.ndarray,
    frames: int,
    length_m: float,
    defends: tuple[float, float],
    cfg: ShapeConfig,
) -> dict[str, np.ndarray]:
    """Shape of two teams per frame.

    frame (R,) frame index in [0, frames), xy (R, 2) positions m, team (R,) 0 / 1 (other values
    are left out); defends: the sign of x of the goal each team defends when the other team is
    absent from a frame. Returns {column: (frames, 2) array} for SHAPE_COLUMNS and line1_m ...
    lineL_m, line_gap1_m ... (NaN where a team has too few players).
    """
    pts = [dense(frame[team == k], xy[team == k], frames) for k in (0, 1)]
    centroid = [_mean(p) for p in pts]
    out: dict[str, list] = {}
    for k in (0, 1):
        p, own_x, other_x = pts[k], centroid[k][:, 0], centroid[1 - k][:, 0]
        both = np.isfinite(own_x) & np.isfinite(other_x)
        side = np.where(both, np.sign(own_x - np.where(both, other_x, 0.0)), 0.0)
        side = np.where(side == 0, defends[k], side)
        depth = np.abs(p[..., 0] - (side * length_m / 2)[:, None])
        if cfg.exclude_keeper:
            keeper = np.argmin(np.where(np.isfinite(depth), depth, np.inf), 1)
            drop = np.zeros(depth.shape, bool)
            drop[np.arange(frames), keeper] = np.isfinite(depth).sum(1) > 1
            depth = np.where(drop, np.nan, depth)
            p = np.where(drop[..., None], np.nan, p)
        c = _mean(p)
        row = {
            "players": np.isfinite(p[..., 0]).sum(1),
            "centroid_x": c[:, 0],
            "centroid_y": c[:, 1],
            "width_m": _extent(p[..., 1]),
            "length_m": _extent(depth),
            "hull_area_m2": hull_area(p),
        }
        lines = line_depths(depth, np.asarray(cfg.lines, float) / sum(cfg.lines))
        row["defensive_line_m"] = lines[:, 0]
        for j in range(lines.shape[1]):
            row[f"line{j + 1}_m"] = lines[:, j]
        for j in range(lines.shape[1] - 1):
            row[f"line_gap{j + 1}_m"] = lines[:, j + 1] - lines[:, j]
        for name, v in row.items():
            out.setdefault(name, []).append(v)
    return {name: np.stack(v, 1) for name, v in out.items()}


def _mean(p: np.ndarray) -> np.ndarray:
    """(F, M, C) NaN-padded -> (F, C) mean over the present rows (NaN with none)."""
    ok = np.isfinite(p).all(-1, keepdims=True)
    n = ok.sum(1)
    return np.divide(np.where(ok, p, 0.0).sum(1), n, out=np.full((p.shape[0], p.shape[2]), np.nan), where=n > 0)


def _extent(v: np.ndarray) -> np.ndarray:
    """(F, M) NaN-padded -> (F,) max - min over the present values (NaN with none)."""
    ok = np.isfinite(v)
    hi, lo = np.where(ok, v, -np.inf).max(1), np.where(ok, v, np.inf).min(1)
    return np.where(ok.any(1), hi - lo, np.nan)
