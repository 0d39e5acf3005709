"""What both viewers draw of the venue itself: its lines (`pitch_lines`) and the static scene
picked from the first frames (`background_cloud`, `StaticBackground`)."""

from __future__ import annotations

import numpy as np

# Football's markings, IFAB Law 1, metres (mplsoccer's "custom" pitch has the same numbers, but
# importing it loads its plotting stack: seconds, for five constants).
_PENALTY_AREA = (16.5, 40.32)  # depth from the goal line, width
_GOAL_AREA = (5.5, 18.32)
_PENALTY_SPOT_M = 11.0
_CIRCLE_R = 9.15  # centre circle and penalty arc
_CORNER_R = 1.0
_LINE_Z = 0.02  # just above the ground


def _arc(cx: float, cy: float, r: float, a0: float, a1: float, n: int = 48) -> np.ndarray:
    a = np.linspace(a0, a1, n)
    return np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)])


def pitch_lines(sport: str, length_m: float, width_m: float) -> list[np.ndarray]:
    """The field's lines as (N, 3) float32 polylines on the ground, venue frame (centre origin).

    Football: touch and goal lines, halfway line, centre circle and spot, penalty and goal areas,
    penalty spots and arcs, corner arcs. Any other sport: the field's rectangle.
    """
    hl, hw = length_m / 2, width_m / 2
    lines = [np.array([(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw), (-hl, -hw)])]
    if sport == "football":
        lines += [np.array([(0, -hw), (0, hw)]), _arc(0, 0, _CIRCLE_R, 0, 2 * np.pi, 96),
                  _arc(0, 0, 0.2, 0, 2 * np.pi, 12)]
        for s in (-1, 1):
            for depth, width in (_PENALTY_AREA, _GOAL_AREA):
                x = s * (hl - depth)
                lines.append(np.array([(s * hl, -width / 2), (x, -width / 2), (x, width / 2), (s * hl, width / 2)]))
            spot = s * (hl - _PENALTY_SPOT_M)
            lines.append(_arc(spot, 0, 0.2, 0, 2 * np.pi, 12))
            # The arc is the part of the spot's circle outside the penalty area.
            half = np.arccos((_PENALTY_AREA[0] - _PENALTY_SPOT_M) / _CIRCLE_R)
            mid = 0.0 if s < 0 else np.pi
            lines.append(_arc(spot, 0, _CIRCLE_R, mid - half, mid + half))
            for t in (-1, 1):
                # each corner's quarter circle, inside the field: from along the goal line to
                # along the touchline, the short way round
                a0, a1 = np.arctan2(0.0, -s), np.arctan2(-t, 0.0)
                a1 += 2 * np.pi * np.round((a0 - a1) / (2 * np.pi))
                lines.append(_arc(s * hl, t * hw, _CORNER_R, a0, a1, 12))
    return [np.column_stack([ln, np.full(len(ln), _LINE_Z)]).astype(np.float32) for ln in lines]


def background_cloud(points: np.ndarray, moving_xy: np.ndarray, voxel_m: float = 0.75,
                     clear_m: float = 1.0) -> np.ndarray:
    """The static scene for `venue/background`: (N, 3) points -> (S, 3) float32.

    1. Points within `clear_m` (on the ground plane) of a moving object's position, (D, 2)
       `moving_xy`, are dropped: what stands still at the start but moves later is no background.
    2. The rest is thinned to one point per `voxel_m` cube (small_gicp's voxel grid, the mean of
       each voxel's points; one thread, so the same input gives the same cloud).
    """
    import small_gicp
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    xy = np.asarray(moving_xy, dtype=np.float64).reshape(-1, 2)
    if len(xy) and len(pts):
        near = cKDTree(xy).query(pts[:, :2], distance_upper_bound=clear_m)[0] <= clear_m
        pts = pts[~near]
    if not len(pts):
        return np.zeros((0, 3), np.float32)
    thinned = small_gicp.voxelgrid_sampling(pts, voxel_m, num_threads=1)
    return np.asarray(thinned.points(), dtype=np.float32)[:, :3]


class StaticBackground:
    """Picks `venue/background` from the first frames of a run, in the order process sees them.

    The first frame's points that the detector did not call moving are kept (players standing
    still at the start among them); the first frame with detections within `frames` frames says
    where the players are, and `push` then returns the kept points less those near the
    detections (`background_cloud`). After `frames` frames without detections, or at
    `finish()`, the kept points as they are.
    """

    def __init__(self, frames: int = 10, voxel_m: float = 0.75, clear_m: float = 1.0):
        self._left, self._voxel, self._clear = frames, voxel_m, clear_m
        self._points: np.ndarray | None = None

    def push(self, points: np.ndarray, moving_index: np.ndarray, detections_xy: np.ndarray) -> np.ndarray | None:
        """points (N, 3): the frame's points; moving_index (M,): the moving ones' indices;
        detections_xy (D, 2). Returns the background once, else None."""
        if self._left <= 0:
            return None
        if self._points is None:
            still = np.ones(len(points), bool)
            still[np.asarray(moving_index, np.int64)] = False
            self._points = np.asarray(points)[still]
        self._left -= 1
        xy = np.asarray(detections_xy).reshape(-1, 2)
        if len(xy) or self._left == 0:
            return self._done(xy)
        return None

    def finish(self) -> np.ndarray | None:
        """What `push` would have returned had the run gone on (None if it already returned it)."""
        return self._done(np.zeros((0, 2))) if self._left > 0 and self._points is not None else None

    def _done(self, xy: np.ndarray) -> np.ndarray:
        cloud = background_cloud(self._points, xy, self._voxel, self._clear)
        self._left, self._points = 0, None
        return cloud
