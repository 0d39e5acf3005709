"""Each track's speed and distance so far, a frame at a time: the series both viewers' files carry.

speed: the norm of the tracker's filtered velocity, m/s. distance: that speed integrated over the
frame times by the trapezoid rule, m, from the track's first frame; nothing is counted across a
gap in a track's frames longer than `max_gap_s`. These are the live numbers of the streamed
files; `players.csv` (sportcap.analytics) has the session's metrics from smoothed positions.
"""

from __future__ import annotations

import numpy as np


class TrackMotion:
    """Running speed and distance per track id; a track unseen for `forget_s` is forgotten
    (the tracker deletes a lost track far sooner, and never reuses its id), so the state follows
    the players on the pitch, not every id of the match."""

    def __init__(self, max_gap_s: float = 1.0, forget_s: float = 60.0):
        self._max_gap_ns = int(max_gap_s * 1e9)
        self._forget_ns = int(forget_s * 1e9)
        self._state: dict[int, tuple[int, float, float]] = {}  # id -> (stamp_ns, speed, distance)
        self._frames = 0

    def __len__(self) -> int:
        return len(self._state)

    def update(self, stamp_ns: int, ids: np.ndarray, velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """ids (K,), velocity (K, 2) m/s at stamp_ns -> (K,) speed m/s and (K,) distance m
        (NaN for a track without a finite velocity, which is then left as it was)."""
        v = np.asarray(velocity, dtype=np.float64).reshape(-1, 2)
        speed = np.hypot(v[:, 0], v[:, 1])
        distance = np.full(len(speed), np.nan)
        for i, (tid, s) in enumerate(zip(np.asarray(ids).tolist(), speed.tolist())):
            if not np.isfinite(s):
                continue
            t0, s0, d = self._state.get(tid, (stamp_ns, s, 0.0))
            if 0 < stamp_ns - t0 <= self._max_gap_ns:
                d += 0.5 * (s0 + s) * (stamp_ns - t0) / 1e9
            self._state[tid] = (stamp_ns, s, d)
            distance[i] = d
        self._frames += 1
        if self._frames % 100 == 0:
            oldest = stamp_ns - self._forget_ns
            self._state = {k: st for k, st in self._state.items() if st[0] >= oldest}
        return speed, distance
