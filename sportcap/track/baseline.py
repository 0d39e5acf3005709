"""The naive pipeline a user might write first, kept as the yardstick for `Tracker`.

DBSCAN on the ground-plane coordinates of the moving points, then frame-to-frame Hungarian matching
on Euclidean distance: no motion model, no memory, so every missed frame or occlusion costs an
identity, and two players crossing swap when they pass closer than they move in a frame.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from sportcap.records import Detections
from sportcap.track.tracker import CONFIRMED, TrackState


def dbscan_detections(points: np.ndarray, stamp_ns: int, eps_m: float = 0.5, min_samples: int = 3) -> Detections:
    """Cluster (N, 3) moving points (background already removed) into one frame's Detections.

    DBSCAN on x, y; noise points are dropped. Per cluster: position = mean x, y and top z; size =
    extent in x, y, z; confidence 1 (nothing here knows better).
    """
    from sklearn.cluster import DBSCAN  # here: only the baseline needs scikit-learn

    points = np.asarray(points, np.float64).reshape(-1, 3)
    labels = DBSCAN(eps=eps_m, min_samples=min_samples).fit_predict(points[:, :2]) if len(points) else np.zeros(0, int)
    clusters = [points[labels == k] for k in range(labels.max(initial=-1) + 1)]
    if not clusters:
        return Detections.empty(stamp_ns)
    position = np.array([[*c[:, :2].mean(axis=0), c[:, 2].max()] for c in clusters])
    size = np.array([np.ptp(c, axis=0) for c in clusters])
    return Detections(stamp_ns, position, size, np.array([len(c) for c in clusters]), np.ones(len(clusters)))


class BaselineTracker:
    """Hungarian matching of each frame's detections to the previous frame's, within gate_m metres.

    Every detection is reported as a confirmed track; an unmatched one gets a new id. Velocity is
    the displacement since the previous frame over the time step (0 for a new id).
    """

    def __init__(self, gate_m: float = 1.5):
        self.gate_m = gate_m
        self._prev: list[TrackState] = []
        self._stamp: int | None = None
        self._next_id = 1

    def update(self, det: Detections) -> list[TrackState]:
        prev_xy = np.array([t.position[:2] for t in self._prev]).reshape(-1, 2)
        dist = np.linalg.norm(det.position[None, :, :2] - prev_xy[:, None], axis=2)
        rows, cols = linear_sum_assignment(np.where(dist <= self.gate_m, dist, 1e9))
        link = {int(c): self._prev[r] for r, c in zip(rows, cols) if dist[r, c] <= self.gate_m}
        dt = (det.stamp_ns - self._stamp) * 1e-9 if self._stamp is not None else 0.0
        out = []
        for j in range(len(det)):
            before = link.get(j)
            if before is None:
                track_id, velocity, age, hits = self._next_id, np.zeros(2), 1, 1
                self._next_id += 1
            else:
                track_id, age, hits = before.track_id, before.age_frames + 1, before.hits + 1
                velocity = (det.position[j, :2] - before.position[:2]) / dt
            out.append(TrackState(track_id, det.position[j].copy(), velocity, det.size[j].copy(),
                                  int(det.n_points[j]), float(det.confidence[j]), CONFIRMED, age, hits, 0.0))
        self._prev, self._stamp = sorted(out, key=lambda t: t.track_id), det.stamp_ns
        return self._prev
