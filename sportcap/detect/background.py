"""Static background learned from the log itself: per sensor, a range image of the farthest surface
each beam keeps seeing, and a judgement of whether the sensor itself stays still.

A cell of the range image is one beam direction: (ring, azimuth column) for a spinning sensor, an
(elevation, azimuth) bin otherwise. Its background range only grows to the farthest return seen
(so a player standing on a cell at start-up is forgotten as soon as he moves and the beam sees the
grass behind him, and a moving player never becomes background), except that

- a cell with no return for `sky_s` seconds gets an infinite background (sky, or ground beyond the
  sensor's range): a player later seen there is foreground;
- a cell whose every return has been closer than its background for `adopt_s` seconds adopts the
  closer range (something static was put there), unless a return on it lies within `hold_m` of a
  player the tracker follows (`apply`'s players): a tracked player who stands still stays
  foreground, an untracked one who stands that long fades into the background and comes back
  the moment he moves. The hold lasts `hold_max_s` past `adopt_s`: a player-sized object put
  down and tracked (a training mannequin) is adopted then, not kept as a track for good;
- a cell that flickers is masked: one whose return, after showing its background, keeps coming
  back to the nearer surface it showed before (within FLICKER_SAME_M: a branch swaying in and out
  of a beam, a flag, the edge of a post or a table that the beam's footprint half covers).
  `flicker` counts such returns, decaying with time constant `flicker_tau_s`, and a near return
  at another range starts the count again; a cell above `flicker_max` gives no foreground. A
  player crossing a beam is seen on it at ranges that change as he moves, and the next one at his
  own range: neither adds up. (Counting every return nearer than the background, as for leaves at
  any depth, costs 2 % of the detections in 20 s of open play; counting those at the same range
  without starting over at another costs 5 % of the player points on a basketball court, where
  ten players cross the same beams again and again: tools/bench_detect.py --compare-mask.)

Goal posts and flags are the farthest surface on their beams from the first sweep, so they are
background at once. A player standing in view at the start is background for that sensor until
its beams on him see what is behind him. `warm_up` (Detector.warm_up) learns from the first
seconds of a log before its first frame is detected, so players who move within them are found
from the first frame; one who stands through them is found once he moves.

A return more than `margin_m` closer than its cell's background is moving. A sensor that gives two
returns a beam (strongest and last: the VLP-16 of the nebula recording does) has two background
surfaces per cell, learned from each cell's nearest and farthest return: a return on neither is
moving (a player in front of a net, or behind it).

A sensor that moves (on a vehicle, a swaying or knocked pole) sees a different range image every
sweep, and everything in it would be foreground. A still sensor never sees beyond its background
but where a player it had learned as background stepped away; a moving one sees beyond it on every
surface that shifted. A sensor whose returns beyond their cells' background (by the margin) are
more than `motion_far_share` of those on seen cells, and a tenth of those off the background either
way, in `motion_sweeps` sweeps running, and whose sweep then lies away from its first (a small_gicp
GICP registration: 0.05 m or 0.25 degrees) is judged moving from then on: its returns give no
foreground, and `judgements()` reports it, with that offset. (Beside a corner, players who stood
on the near sensor's beams in its first sweeps and step off show more than `motion_far_share` of
its returns beyond the background; its sweep registers where the first lay, and only a larger share
is registered again.) A sensor moving over a flat, featureless floor sees the same ranges: its
motion changes nothing the background uses.

Memory is a few arrays of the image size per sensor, whatever the length of the log.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import small_gicp

_TWO_PI = 2.0 * np.pi
FLICKER_SAME_M = 0.15  # a near return this close to the cell's previous one is the same surface again


@dataclass(frozen=True)
class ImageLayout:
    """How a sensor's returns map to range-image cells.

    spinning: row = ring, column = round((azimuth - phase[ring]) / (2 pi / columns)) mod columns.
    Otherwise (non-repetitive scanners): row = elevation bin above `el0_rad`, column = azimuth bin,
    both `bin_rad` wide. phase: (rows,) radians.

    by_column: cells are numbered column by column (cell = column x rows + row) rather than row by
    row, because the driver lists a sweep's returns firing by firing (the simulator, Velodyne), not
    ring by ring (ouster-ros's image rows): numbered as the returns come, a sweep's scatter into
    the image walks memory forward instead of striding a row apart, 5-10 times faster.
    """

    spinning: bool
    rows: int
    columns: int
    phase: np.ndarray
    bin_rad: float
    el0_rad: float
    by_column: bool = False

    @property
    def cells(self) -> int:
        return self.rows * self.columns

    def image(self, a: np.ndarray) -> np.ndarray:
        """(rows, columns) view of a (cells,) array of this layout."""
        return a.reshape(self.columns, self.rows).T if self.by_column else a.reshape(self.rows, self.columns)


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
        by_column = len(ring) > 1 and bool(np.count_nonzero(np.diff(ring)) > len(ring) // 2)  # the ring changes return by return
        return ImageLayout(True, rows, n, np.angle(s) * step / _TWO_PI, step, 0.0, by_column)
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
    # mod C: the columns of a spinning sensor lie in [0, 2C), so one subtraction does it (an int64
    # remainder costs as much as the arctan2); anything else (a NaN return's) takes the remainder
    col -= C * (col >= C)
    if len(col) and (col.min() < 0 or col.max() >= C):
        col %= C
    return (col * layout.rows + row if layout.by_column else row * C + col), r


def add_rows(layout: ImageLayout, a: np.ndarray, rows: int, fill: float) -> np.ndarray:
    """A (cells,) array of `layout` with rows up to `rows` added above its top ring, filled with
    `fill`: the same array in the grown layout ((rows x columns,), same dtype)."""
    extra = np.full((rows - layout.rows) * layout.columns, fill, a.dtype)
    if not layout.by_column:
        return np.concatenate([a, extra])
    return np.concatenate([a.reshape(layout.columns, layout.rows), extra.reshape(layout.columns, -1)], 1).ravel()


class RangeBackground:
    """Per-sensor background range images and motion judgements, learned online (see the module
    docstring)."""

    def __init__(
        self,
        margin_m: float = 0.3,
        adopt_s: float = 20.0,
        sky_s: float = 0.5,
        columns: int = 0,
        bin_deg: float = 0.35,
        flicker_tau_s: float = 30.0,
        flicker_max: float = 2.5,
        motion_far_share: float = 0.01,
        motion_sweeps: int = 1,
        hold_m: float = 0.6,
        hold_max_s: float = 120.0,
    ):
        self.margin_m, self.adopt_s, self.sky_s = margin_m, adopt_s, sky_s
        self.columns, self.bin_deg = columns, bin_deg
        self.flicker = (flicker_tau_s, flicker_max)
        self.motion_far_share, self.motion_sweeps = motion_far_share, motion_sweeps
        self.hold_m, self.hold_max_s = hold_m, hold_max_s
        self._state: dict[str, _Image] = {}
        self._motion: dict[str, _Motion] = {}

    def layout(self, sensor: str) -> ImageLayout | None:
        s = self._state.get(sensor)
        return s.layout if s else None

    def background(self, sensor: str) -> np.ndarray | None:
        """(rows, columns) float32 background range of a sensor (0 = never seen, inf = sky)."""
        s = self._state.get(sensor)
        return s.layout.image(s.bg) if s else None

    def flickering(self, sensor: str) -> np.ndarray | None:
        """(rows, columns) bool: the sensor's cells masked as flickering."""
        s = self._state.get(sensor)
        return s.layout.image(s.flicker >= self.flicker[1]) if s else None

    def moving_sensor(self, sensor: str) -> bool:
        m = self._motion.get(sensor)
        return m is not None and m.moved_ns is not None

    def judgements(self) -> dict[str, dict]:
        """Per sensor: static (True, False, or None when it had one sweep: nothing to compare),
        the largest share of its returns beyond the background in a sweep, when it was judged
        moving (ns, or None) and then how far its sweep lay from its first (m, deg)."""
        return {s: m.report() for s, m in sorted(self._motion.items())}

    def restart(self) -> None:
        """Start the log again after a warm-up pass: the learned ranges, flicker and motion
        judgements stay; the clocks (runs of near returns, last returns, next checks) start over."""
        for s in self._state.values():
            for layer in (s.last, s.first):
                if layer is not None:
                    layer.near_since[:] = np.inf
                    layer.run_start[:] = np.inf
            s.last_hit[:] = 0.0
            s.last_s = None
        for m in self._motion.values():
            m.run = 0

    def apply(self, sensor: str, stamp_ns: int, sensor_points: np.ndarray, ring: np.ndarray,
              points: np.ndarray | None = None, players: np.ndarray | None = None) -> np.ndarray:
        """Moving mask (N,) bool of one sweep's (N, 3) sensor-frame returns, then learn from the sweep.

        points: the same returns (N, 3) in the venue frame and players: (K, 2) where the tracker
        expects players there; the cells of moving returns within hold_m of one are not adopted.
        Returns at range 0 or NaN (how drivers mark missing ones) are neither moving nor learned;
        a sensor judged moving gives no moving returns and teaches nothing."""
        none = np.zeros(len(sensor_points), bool)
        s = self._state.get(sensor)
        if s is None:
            ok = azimuth_range(sensor_points)[1] > 0
            if not ok.any():
                return none
            layout = learn_layout(sensor_points[ok], ring[ok], self.columns, self.bin_deg)
            s = self._state[sensor] = _Image(layout, stamp_ns)
            self._motion[sensor] = _Motion(sensor_points[ok], stamp_ns)
        elif self._motion[sensor].moved_ns is not None:
            return none
        if s.layout.spinning and len(ring) and int(ring.max()) >= s.layout.rows:
            s.grow(int(ring.max()) + 1, stamp_ns, self.sky_s)
        cell, r = cell_index(s.layout, sensor_points, ring)
        ok = r > 0
        if not ok.all():
            cell, r = cell[ok], r[ok]
        last = s.last.bg[cell]
        if self._motion[sensor].judge(
            beyond(last, r, self.margin_m), self.motion_far_share, self.motion_sweeps, stamp_ns, sensor_points
        ):
            return none
        moving = s.moving(cell, last, r, self.margin_m)
        k = np.flatnonzero(moving)  # a few per cent of the returns: the flicker mask looked up for those
        moving[k] = s.flicker[cell[k]] < self.flicker[1]
        held = None
        if players is not None and points is not None and len(players) and self.hold_m > 0:
            def held(cells: np.ndarray) -> np.ndarray:
                # Asked only of the few cells about to adopt a range, not of every sweep's returns.
                i = np.flatnonzero(np.isin(cell, cells))
                xy = points[i if ok.all() else np.flatnonzero(ok)[i], :2]
                d2 = ((xy[:, None, :] - players[None, :, :2]) ** 2).sum(-1).min(1)
                return np.isin(cells, cell[i[d2 <= self.hold_m**2]])
        s.learn(cell, r, stamp_ns, self.margin_m, self.adopt_s, self.sky_s, self.flicker, held, self.hold_max_s)
        if ok.all():
            return moving
        none[ok] = moving
        return none


def beyond(last: np.ndarray, r: np.ndarray, margin: float) -> tuple[float, float] | None:
    """The shares of returns (ranges (N,), their cells' background ranges last (N,)) on seen, not
    sky, cells that lie more than margin beyond the background and nearer than it; None when there
    are none. (Counted under masks: selecting the seen returns first copies them, twice the time.)"""
    seen = (last > 0) & (last < np.inf)
    n = np.count_nonzero(seen)
    if not n:
        return None
    # beyond an unseen cell (0) or nearer than sky (inf) is no evidence
    return (np.count_nonzero((r > last + margin) & (last > 0)) / n,
            np.count_nonzero((r < last - margin) & (last < np.inf)) / n)


class _Motion:
    """One sensor's motion judgement: its first sweep (thinned to VOXEL_M) to measure how far a
    moving sweep lies from it, and the run of sweeps that saw beyond the background."""

    VOXEL_M = 0.3  # registration resolution: a few thousand points of a 100k-point sweep
    BEYOND_OF_CHANGED = 0.1
    # A sweep registered this close to the first (a still sensor: about 0.01 m and 0.002 degrees)
    # has not moved; a tilt of 0.25 degrees shifts a surface 60 m away by 0.26 m, under the
    # background's margin.
    STILL_M, STILL_DEG = 0.05, 0.25

    def __init__(self, points: np.ndarray, stamp_ns: int):
        self.first = small_gicp.voxelgrid_sampling(
            small_gicp.PointCloud(np.ascontiguousarray(points, np.float64)), self.VOXEL_M
        ).points()[:, :3]  # registered only if it moves
        self.latest_ns = stamp_ns  # sweeps up to this one have been judged (a warm-up's replay is not)
        self.compared, self.run = 0, 0
        self.worst_share = 0.0
        self.moved_ns: int | None = None
        self.offset = (0.0, 0.0)
        self.still_share = 0.0  # the largest share beyond the background of a sweep registered still

    def judge(
        self, shares: tuple[float, float] | None, max_share: float, sweeps: int, stamp_ns: int, points: np.ndarray
    ) -> bool:
        """Whether the sensor is judged moving with this sweep (shares: of its returns on seen
        cells, those beyond the background and those nearer; None: no seen cell to compare). A
        sweep counts when more than max_share of its returns lie beyond, and they are more than
        BEYOND_OF_CHANGED of those off the background either way (players only come nearer)."""
        if shares is None or stamp_ns <= self.latest_ns:
            return False
        self.latest_ns = stamp_ns
        beyond, nearer = shares
        self.compared += 1
        self.worst_share = max(self.worst_share, beyond)
        # Above a share that registered still: a crowd that keeps stepping off the cells it stood on
        # is registered once (about 50 ms an OS1-128 sweep), not every sweep.
        moved = beyond > max(max_share, self.still_share) and beyond > self.BEYOND_OF_CHANGED * (beyond + nearer)
        self.run = self.run + 1 if moved else 0
        if self.run < sweeps:
            return False
        ok = np.isfinite(points).all(1) & (np.abs(points).sum(1) > 0)
        src, _ = small_gicp.preprocess_points(np.ascontiguousarray(points[ok], np.float64), self.VOXEL_M)
        ref, tree = small_gicp.preprocess_points(self.first, self.VOXEL_M)
        if src.size() > 10 and ref.size() > 10:  # small_gicp warns on stderr below that
            T = small_gicp.align(
                ref, src, tree, np.eye(4), registration_type="GICP", max_correspondence_distance=2.0, max_iterations=50
            ).T_target_source
            angle = np.degrees(np.arccos(np.clip((np.trace(T[:3, :3]) - 1) / 2, -1, 1)))
            self.offset = (float(np.linalg.norm(T[:3, 3])), float(angle))  # reported, still or not
            # Players who stood on a beam's cells in the first sweeps and step off show the ground
            # behind them: near a crowd (the sensor beside a corner) they are more than max_share
            # of its returns. The sweep still lies where the first did, so it has not moved.
            if self.offset[0] < self.STILL_M and self.offset[1] < self.STILL_DEG:
                self.run = 0
                self.still_share = beyond
                return False
        self.moved_ns = stamp_ns
        return True

    def report(self) -> dict:
        static = None if self.compared == 0 else self.moved_ns is None
        return {
            "static": static,
            "max_beyond_share": round(self.worst_share, 4),
            "moved_at_ns": self.moved_ns,
            "offset_m": round(self.offset[0], 3),
            "offset_deg": round(self.offset[1], 3),
        }


class _Layer:
    """One background surface per cell. bg: its range (0 = never seen, inf = sky); near_since:
    start (s) of the cell's current run of returns closer than it (inf: none), restarted by a
    hold; run_start: the same run's first start, which a hold does not move."""

    def __init__(self, cells: int):
        self.bg = np.zeros(cells, np.float32)
        self.near_since = np.full(cells, np.inf, np.float32)
        self.run_start = np.full(cells, np.inf, np.float32)

    def grow(self, layout: ImageLayout, rows: int, far: float) -> None:
        self.bg = add_rows(layout, self.bg, rows, far)
        self.near_since = add_rows(layout, self.near_since, rows, np.inf)
        self.run_start = add_rows(layout, self.run_start, rows, np.inf)

    def learn(self, u: np.ndarray, f: np.ndarray, now: np.float32, margin: float, adopt_s: float,
              held: Callable[[np.ndarray], np.ndarray] | None = None, hold_max_s: float = np.inf) -> np.ndarray:
        """Update cells u (K,) from their ranges f (K,) this sweep; returns which were near (K,).
        held: (A,) cells about to adopt -> (A,) bool, on a tracked player: their runs start over,
        unless the run began adopt_s + hold_max_s ago or more."""
        b = self.bg[u]
        near = f < b - margin
        seen = u[~near]
        self.bg[seen] = np.maximum(b[~near], f[~near])
        self.near_since[seen] = np.inf
        self.run_start[seen] = np.inf
        un = u[near]
        ns = np.minimum(self.near_since[un], now)  # a run starts now unless one is going on
        run = np.minimum(self.run_start[un], now)
        adopt = now - ns >= adopt_s
        if held is not None and adopt.any():
            a = np.flatnonzero(adopt)
            a = a[held(un[a]) & (now - run[a] < adopt_s + hold_max_s)]
            ns[a], adopt[a] = now, False
        self.bg[un[adopt]] = f[near][adopt]
        self.near_since[un] = np.where(adopt, np.inf, ns)
        self.run_start[un] = np.where(adopt, np.inf, run)
        return near


class _Image:
    """A sensor's range image: two background layers, `last` learned from each cell's farthest
    return of a sweep and `first` from its nearest. For a sensor with one return a beam they are
    the same surface, and `first` is None (nothing to keep twice) until a sweep shows a cell with
    two returns a margin apart; then it starts as a copy of `last`, and is a partial obstruction
    seen every sweep: a net, a fence, glass, a beam's footprint half on an edge. last_hit: time
    (s) of each cell's latest return; flicker: its decaying count of flicker returns; near_r: its
    last near return's range; was_near: whether its last return was near. Times are float32
    seconds from the sensor's first sweep."""

    def __init__(self, layout: ImageLayout, t0_ns: int):
        self.layout = layout
        self.t0_ns = t0_ns
        self.last, self.first = _Layer(layout.cells), None
        self.last_hit = np.zeros(layout.cells, np.float32)
        self.flicker = np.zeros(layout.cells, np.float32)
        self.near_r = np.zeros(layout.cells, np.float32)
        self.was_near = np.zeros(layout.cells, bool)
        self.last_s: float | None = None

    @property
    def bg(self) -> np.ndarray:
        return self.last.bg

    def moving(self, cell: np.ndarray, last: np.ndarray, r: np.ndarray, margin: float) -> np.ndarray:
        """(N,) whether each return (cells (N,), ranges (N,); last: (N,) its cell's `last` range)
        is on neither background surface: more than margin nearer than the `first` surface, or
        between the two. A cell never seen gives no moving return (its first return teaches it)."""
        if self.first is None:
            return (last > 0) & (r < last - margin)
        first = self.first.bg[cell]
        return (last > 0) & ((r < first - margin) | ((r > first + margin) & (r < last - margin)))

    def grow(self, rows: int, stamp_ns: int, sky_s: float) -> None:
        """More rings than the first sweep showed: its top rings had no returns, and have had none
        since, so they are sky once the sensor has run for sky_s."""
        L = self.layout
        phase = np.concatenate([L.phase, np.full(rows - L.rows, float(np.median(L.phase)))])
        far = np.inf if (stamp_ns - self.t0_ns) * 1e-9 >= sky_s else 0.0
        self.last.grow(L, rows, far)
        if self.first is not None:
            self.first.grow(L, rows, far)
        self.last_hit, self.flicker, self.near_r, self.was_near = (
            add_rows(L, a, rows, 0) for a in (self.last_hit, self.flicker, self.near_r, self.was_near))
        self.layout = ImageLayout(True, rows, L.columns, phase, L.bin_rad, L.el0_rad, L.by_column)

    def learn(
        self,
        cell: np.ndarray,
        r: np.ndarray,
        stamp_ns: int,
        margin: float,
        adopt_s: float,
        sky_s: float,
        flicker: tuple[float, float],
        held: Callable[[np.ndarray], np.ndarray] | None = None,
        hold_max_s: float = np.inf,
    ) -> None:
        """Update from one sweep's (N,) cells and ranges (see the module docstring); held: which
        of the cells about to adopt a range are on a tracked player, for at most hold_max_s past
        adopt_s (_Layer.learn)."""
        now = np.float32((stamp_ns - self.t0_ns) * 1e-9)
        far = np.full(self.layout.cells, -np.inf, np.float32)
        np.maximum.at(far, cell, r)  # farthest return of each cell in this sweep
        u = np.flatnonzero(far > -np.inf)
        f = far[u]
        if self.first is None and len(cell) > len(u):  # some cell has two returns: are they apart?
            close = np.full(self.layout.cells, np.inf, np.float32)
            np.minimum.at(close, cell, r)
            if (close[u] < f - margin).any():
                self.first = copy.deepcopy(self.last)
        if self.first is not None:
            close = np.full(self.layout.cells, np.inf, np.float32)
            np.minimum.at(close, cell, r)  # the nearest return of each cell in this sweep
            self.first.learn(u, close[u], now, margin, adopt_s, held, hold_max_s)
        near = self.last.learn(u, f, now, margin, adopt_s, held, hold_max_s)
        un, fn = u[near], f[near]  # the flicker counts change only on cells with a near return
        same = np.abs(fn - self.near_r[un]) < FLICKER_SAME_M
        again = ~self.was_near[un] & same
        tau = flicker[0]
        if self.last_s is not None:
            self.flicker *= np.float32(np.exp(-max(float(now) - self.last_s, 0.0) / tau))
        self.flicker[un[again]] += 1.0
        self.flicker[un[~same]] = 0.0  # a surface at another range: a player, not the branch
        self.near_r[un] = fn
        self.was_near[u] = near
        self.last_s = float(now)
        self.last_hit[u] = now
        sky = self.last_hit < now - sky_s
        self.last.bg[sky] = np.inf
        if self.first is not None:
            self.first.bg[sky] = np.inf
