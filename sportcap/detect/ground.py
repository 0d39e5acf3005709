"""The ground under the activity zone where it is not the venue's floor: banks, ramps and slopes.

The venue frame puts the floor at z = 0 (sportcap calibrate levels every sensor on it). Around a
pitch the ground may rise: a bank, a ramp to the stands, a sloped verge. A player on it would be
cut at the wrong height and measured too tall, and its own returns, high above z = 0, would pass
the ground cut. The grid holds, per `cell_m` square of the zone, the lowest return the background
model keeps as static; where that lies more than `raise_m` above the floor the ground is there,
elsewhere it is the floor (z = 0, so a flat venue costs nothing but the learning).

A raised cell counts only beside at least MIN_RAISED_NEIGHBOURS raised cells of its eight: a bank
or a ramp spreads over metres, while a lone raised cell is something standing where no sensor sees
the ground round it, as a goalkeeper who stood in the goal mouth long enough for the background to
adopt him (his lowest return, 1.2 m up, would cut him and anyone after him there at the waist).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import convolve

MIN_RAISED_NEIGHBOURS = 2
_RING = np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]], np.int8)


class GroundGrid:
    """zone: (K, 2) polygon (its bounding box is gridded)."""

    def __init__(self, zone: np.ndarray, cell_m: float = 1.0, raise_m: float = 0.15):
        zone = np.asarray(zone, np.float64)
        self.lo = zone.min(0)
        self.cell_m, self.raise_m = cell_m, raise_m
        self.shape = tuple(int(v) for v in np.ceil((zone.max(0) - self.lo) / cell_m).astype(int) + 1)
        self.low = np.full(self.shape, np.inf, np.float32)
        self._raised: np.ndarray | None = None  # low where raised, else 0; None while all is floor

    def _cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        i = np.floor((xy[:, 0] - self.lo[0]) / self.cell_m).astype(np.int64)
        j = np.floor((xy[:, 1] - self.lo[1]) / self.cell_m).astype(np.int64)
        # per axis: an (N, 2) .all(1) costs ten times as much
        return i, j, (i >= 0) & (j >= 0) & (i < self.shape[0]) & (j < self.shape[1])

    def learn(self, points: np.ndarray, static: np.ndarray | None = None) -> None:
        """Lower each cell to the lowest of the (N, 3) venue-frame returns in it that are static
        ((N,) bool; None: all are)."""
        i, j, ok = self._cells(points[:, :2])
        if static is not None:
            ok &= static
        # on flat cell numbers: a 2-D index costs ufunc.at four times as much
        np.minimum.at(self.low.reshape(-1), (i * self.shape[1] + j)[ok], points[ok, 2].astype(np.float32, copy=False))
        raised = np.isfinite(self.low) & (self.low > self.raise_m)
        if raised.any():
            raised &= convolve(raised.astype(np.int8), _RING, mode="constant") >= MIN_RAISED_NEIGHBOURS
        self._raised = np.where(raised, self.low, 0.0).astype(np.float32) if raised.any() else None

    @property
    def flat(self) -> bool:
        """Whether the ground is the floor everywhere seen so far."""
        return self._raised is None

    def height(self, points: np.ndarray) -> np.ndarray:
        """(N,) float32 ground height under each (N, 3) venue-frame point (0 outside the grid)."""
        if self._raised is None:
            return np.zeros(len(points), np.float32)
        i, j, inside = self._cells(points[:, :2])
        out = np.zeros(len(points), np.float32)
        out[inside] = self._raised[i[inside], j[inside]]
        return out
