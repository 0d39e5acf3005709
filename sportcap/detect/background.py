"""Static background learned from the log itself: per sensor, a range image of the farthest surface
each beam keeps seeing.

A cell of the range image is one beam direction: (ring, azimuth column) for a spinning sensor, an
(elevation, azimuth) bin otherwise. Its background range only grows to the farthest return seen
(so a player standing on a cell at start-up is forgotten as soon as he moves and the beam sees the
grass behind him, and a moving player never becomes background), except that

- a cell with no return for `sky_s` seconds gets an infinite background (sky, or ground beyond the
  sensor's range): a player later seen there is foreground;
- a cell whose every return has been closer than its background for `adopt_s` seconds adopts the
  closer range (something static was put there). A player who stands still that long fades into
  the background, and comes back the moment he moves.

Goal posts and flags are the farthest surface on their beams from the first sweep, so they are
background at once. A player standing in view at the start is background for that sensor until
its beams on him see what is behind him: at once if he moves across the view, later if he walks
straight away from the sensor (the other sensors see him move across theirs).

A return more than `margin_m` closer than its cell's background is moving.
Memory is a few arrays of the image size per sensor, whatever the length of the log.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class ImageLayout:
    """How a sensor's returns map to range-image cells.

    spinning: row = ring, column = round((azimuth - phase[ring]) / (2 pi / columns)) mod columns.
    Otherwise (non-repetitive scanners): row = elevation bin above `el0_rad`, column = azimuth bin,
    both `bin_rad` wide. phase: (rows,) radians.
    """

    spinning: bool
    rows: int
    columns: int
    phase: np.ndarray
    bin_rad: float
    el0_rad: float

    @property
    def cells(self) -> int:
        return self.rows * self.columns


def azimuth_range(sensor_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth in (-pi, pi] and range of (N, 3) sensor-frame points: (N,), (N,) float32."""
    x, y, z = np.ascontiguousarray(sensor_points.T)  # strided columns are 2-3x slower
    return np.arctan2(y, x), np.sqrt(x * x + y * y + z * z)


def learn_layout(sensor_points: np.ndarray, ring: np.ndarray, columns: int = 0, bin_deg: float = 0.35) -> ImageLayout:
    """The range-image layout of a sensor from one sweep: (N, 3) sensor-frame points, (N,) ring.

    A spinning sensor fires each ring at evenly spaced azimuths, so the azimuth gaps between a
    ring's returns are whole multiples of one step: its column count (unless `columns` > 0 is
    given) and each ring's azimuth offset are read from them. If the gaps are not (a rosette
    scanner), the layout is a `bin_deg` grid over elevation and azimuth instead.
    """
    az, _ = azimuth_range(sensor_points)
    az = az.astype(np.float64)
    ring = ring.astype(np.int64)
    rows = int(ring.max()) + 1 if len(ring) else 1
    step = _TWO_PI / columns if columns > 0 else _column_step(az, ring)
    if step is not None:
        n = round(_TWO_PI / step)
        step = _TWO_PI / n
        # each ring's offset: the circular mean of its azimuths modulo the step
        w = np.exp(1j * _TWO_PI * az / step)
        s = np.bincount(ring, w.real, rows) + 1j * np.bincount(ring, w.imag, rows)
        return ImageLayout(True, rows, n, np.angle(s) * step / _TWO_PI, step, 0.0)
    b = np.radians(bin_deg)
    el = np.arctan2(sensor_points[:, 2], np.hypot(sensor_points[:, 0], sensor_points[:, 1]))
    lo, hi = (float(el.min()) - 5 * b, float(el.max()) + 5 * b) if len(el) else (-np.pi / 2, np.pi / 2)
    return ImageLayout(False, int(np.ceil((hi - lo) / b)), int(np.ceil(_TWO_PI / b)), np.zeros(1), b, lo)


def _column_step(az: np.ndarray, ring: np.ndarray) -> float | None:
    """The azimuth step of a spinning sensor, or None when the gaps are not multiples of one step."""
    if len(az) < 100:
        return None
    order = np.lexsort((az, ring))
    a, r = az[order], ring[order]
    gap = np.diff(a)[(r[1:] == r[:-1])]
    gap = gap[gap > 1e-6]
    if len(gap) < 50:
        return None
    step = float(np.median(gap))  # most neighbours in a ring are one column apart
    k = gap / step
    whole = np.abs(k - np.round(k)) < 0.1
    return step if whole.mean() > 0.9 and step < 0.1 else None


def cell_index(layout: ImageLayout, sensor_points: np.ndarray, ring: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flat range-image cell (N,) int64 and range (N,) float32 of each (N, 3) sensor-frame return."""
    az, r = azimuth_range(sensor_points)
    C = layout.columns
    with np.errstate(invalid="ignore"):  # a NaN return gets a meaningless cell; callers drop it by its range
        if layout.spinning:
            row = np.minimum(ring, layout.rows - 1).astype(np.int64)
            # column = round(azimuth / step - phase) mod C; the + C + 0.5 makes the cast a rounding
            a = az * np.float32(1.0 / layout.bin_rad) - (layout.phase / layout.bin_rad).astype(np.float32)[row]
            col = (a + np.float32(C + 0.5)).astype(np.int64)
        else:
            el = np.arcsin(np.clip(sensor_points[:, 2] / np.maximum(r, 1e-6), -1, 1))
            row = np.clip(((el - layout.el0_rad) / layout.bin_rad).astype(np.int64), 0, layout.rows - 1)
            col = ((az + np.pi) / layout.bin_rad).astype(np.int64)
    col %= C
    return row * C + col, r


class RangeBackground:
    """Per-sensor background range images, learned online (see the module docstring)."""

    def __init__(self, margin_m: float = 0.3, adopt_s: float = 20.0, sky_s: float = 0.5, columns: int = 0,
                 bin_deg: float = 0.35):
        self.margin_m, self.adopt_s, self.sky_s = margin_m, adopt_s, sky_s
        self.columns, self.bin_deg = columns, bin_deg
        self._state: dict[str, _Image] = {}

    def layout(self, sensor: str) -> ImageLayout | None:
        s = self._state.get(sensor)
        return s.layout if s else None

    def background(self, sensor: str) -> np.ndarray | None:
        """(rows, columns) float32 background range of a sensor (0 = never seen, inf = sky)."""
        s = self._state.get(sensor)
        return s.bg.reshape(s.layout.rows, s.layout.columns) if s else None

    def apply(self, sensor: str, stamp_ns: int, sensor_points: np.ndarray, ring: np.ndarray) -> np.ndarray:
        """Moving mask (N,) bool of one sweep's (N, 3) sensor-frame returns, then learn from the sweep.

        Returns at range 0 or NaN (how drivers mark missing ones) are neither moving nor learned."""
        s = self._state.get(sensor)
        if s is None:
            ok = azimuth_range(sensor_points)[1] > 0
            if not ok.any():
                return np.zeros(len(sensor_points), bool)
            layout = learn_layout(sensor_points[ok], ring[ok], self.columns, self.bin_deg)
            s = self._state[sensor] = _Image(layout, stamp_ns)
        elif s.layout.spinning and len(ring) and int(ring.max()) >= s.layout.rows:
            s.grow(int(ring.max()) + 1, stamp_ns, self.sky_s)
        cell, r = cell_index(s.layout, sensor_points, ring)
        ok = r > 0
        if not ok.all():
            cell, r = cell[ok], r[ok]
        moving = r < s.bg[cell] - self.margin_m
        s.learn(cell, r, stamp_ns, self.margin_m, self.adopt_s, self.sky_s)
        if ok.all():
            return moving
        out = np.zeros(len(ok), bool)
        out[ok] = moving
        return out


class _Image:
    """bg: background range per cell (0 = never seen, inf = sky); near_since: start (s) of the
    cell's current run of returns closer than the background (inf: none); last_hit: time (s) of
    its latest return. Times are float32 seconds from the sensor's first sweep."""

    def __init__(self, layout: ImageLayout, t0_ns: int):
        self.layout = layout
        self.t0_ns = t0_ns
        self.bg = np.zeros(layout.cells, np.float32)
        self.near_since = np.full(layout.cells, np.inf, np.float32)
        self.last_hit = np.zeros(layout.cells, np.float32)

    def grow(self, rows: int, stamp_ns: int, sky_s: float) -> None:
        """More rings than the first sweep showed: its top rings had no returns, and have had none
        since, so they are sky once the sensor has run for sky_s."""
        L = self.layout
        extra = (rows - L.rows) * L.columns
        phase = np.concatenate([L.phase, np.full(rows - L.rows, float(np.median(L.phase)))])
        self.layout = ImageLayout(True, rows, L.columns, phase, L.bin_rad, L.el0_rad)
        far = np.inf if (stamp_ns - self.t0_ns) * 1e-9 >= sky_s else 0.0
        self.bg = np.concatenate([self.bg, np.full(extra, far, np.float32)])
        self.near_since = np.concatenate([self.near_since, np.full(extra, np.inf, np.float32)])
        self.last_hit = np.concatenate([self.last_hit, np.zeros(extra, np.float32)])

    def learn(self, cell: np.ndarray, r: np.ndarray, stamp_ns: int, margin: float, adopt_s: float,
              sky_s: float) -> None:
        """Update from one sweep's (N,) cells and ranges (see the module docstring)."""
        now = np.float32((stamp_ns - self.t0_ns) * 1e-9)
        far = np.full(self.layout.cells, -np.inf, np.float32)
        np.maximum.at(far, cell, r)  # farthest return of each cell in this sweep
        u = np.flatnonzero(far > -np.inf)
        f, b = far[u], self.bg[u]
        near = f < b - margin
        seen = u[~near]
        self.bg[seen] = np.maximum(b[~near], f[~near])
        self.near_since[seen] = np.inf
        un = u[near]
        ns = np.minimum(self.near_since[un], now)  # a run starts now unless one is going on
        adopt = now - ns >= adopt_s
        self.bg[un[adopt]] = f[near][adopt]
        self.near_since[un] = np.where(adopt, np.inf, ns)
        self.last_hit[u] = now
        self.bg[self.last_hit < now - sky_s] = np.inf
