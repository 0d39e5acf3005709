"""Tracks to speeds and accelerations: gaps, a uniform time grid, a differentiating filter, caps.

1. A track's rows further apart in time than `max_gap_s` split it into segments; no time,
   distance or effort is counted across such a gap.
2. Each segment is resampled onto a uniform grid of about the session's frame period (the
   step that fits its span a whole number of times, so the grid follows the clock however long
   the segment) by linear interpolation, which bridges the shorter gaps with a straight line.
3. Velocity per sample (m/s) from the segment's ground positions by the configured filter:
   Savitzky-Golay (scipy.signal.savgol_filter: a least-squares polynomial of degree `polyorder`
   over `window_s`, differentiated), a constant-velocity Kalman filter with a Rauch-Tung-Striebel
   smoother (filterpy), the tracker's own velocities, or central differences.
4. Speed = |velocity|, capped at `max_speed_mps` (capped samples counted per track).
5. Intervals between consecutive samples of a segment carry what is counted over time: the
   interval's speed (the mean of its ends, so distance is the trapezoid integral of speed) and its
   acceleration (the change of speed over the interval, m/s^2), capped at +-`max_accel_mps2`
   (counted too).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from scipy.signal import savgol_filter

from sportcap.analytics.config import KinematicsConfig


@dataclass(frozen=True)
class TrackTable:
    """Rows of K tracks grouped by track, each in time order.

    ids (K,) int64 ascending; start (K + 1,) row offsets (track k's rows are start[k]:start[k + 1]);
    t (R,) seconds; xy (R, 2) ground position in metres (venue frame); v (R, 2) the tracker's
    velocity in m/s (NaN where unknown); frame (R,) the row's frame index (-1 where unknown).
    """

    ids: np.ndarray
    start: np.ndarray
    t: np.ndarray
    xy: np.ndarray
    v: np.ndarray
    frame: np.ndarray

    @staticmethod
    def from_rows(
        track_id: np.ndarray,
        t: np.ndarray,
        xy: np.ndarray,
        v: np.ndarray | None = None,
        frame: np.ndarray | None = None,
    ) -> TrackTable:
        """(R,) ids, (R,) seconds, (R, 2) positions, optionally (R, 2) velocities and (R,) frame
        indices, in any order."""
        track_id = np.asarray(track_id, np.int64)
        t = np.asarray(t, np.float64)
        order = np.lexsort((t, track_id))
        ids, first = np.unique(track_id[order], return_index=True)
        v = np.full((len(t), 2), np.nan) if v is None else np.asarray(v, np.float64)
        frame = np.full(len(t), -1, np.int64) if frame is None else np.asarray(frame, np.int64)
        return TrackTable(
            ids,
            np.append(first, len(t)).astype(np.int64),
            t[order],
            np.asarray(xy, np.float64)[order],
            v[order],
            frame[order],
        )

    @property
    def row_track(self) -> np.ndarray:
        """(R,) index into ids of each row."""
        return np.repeat(np.arange(len(self.ids)), np.diff(self.start))


@dataclass(frozen=True)
class Motion:
    """Uniformly resampled, filtered motion of K tracks (N samples, grouped by track).

    ids (K,); start (K + 1,) sample offsets per track; t (N,) s; xy (N, 2) m (resampled, not
    smoothed); velocity (N, 2) m/s; speed (N,) m/s capped; segment (N,) a number per segment,
    increasing; dt: the nominal grid step, s. Intervals i = (sample i, sample i + 1): valid (N - 1,)
    where both are in one segment; interval_dt (N - 1,) s (0 where not valid); interval_speed
    (N - 1,) m/s; accel (N - 1,) m/s^2 capped. speed_spikes and accel_spikes (K,): capped samples
    and intervals per track.
    """

    ids: np.ndarray
    start: np.ndarray
    t: np.ndarray
    xy: np.ndarray
    velocity: np.ndarray
    speed: np.ndarray
    segment: np.ndarray
    dt: float
    valid: np.ndarray
    interval_dt: np.ndarray
    interval_speed: np.ndarray
    accel: np.ndarray
    speed_spikes: np.ndarray
    accel_spikes: np.ndarray

    @property
    def sample_track(self) -> np.ndarray:
        """(N,) index into ids of each sample."""
        return np.repeat(np.arange(len(self.ids)), np.diff(self.start))


def frame_period(table: TrackTable) -> float:
    """The median time between consecutive rows of a track, s (0.1 when no track has two rows)."""
    d = np.diff(table.t)
    same = np.diff(table.row_track) == 0
    d = d[same & (d > 0)]
    return float(np.median(d)) if len(d) else 0.1


def savgol_velocity(xy: np.ndarray, dt: float, window_s: float, polyorder: int) -> np.ndarray:
    """(n, D) positions on a grid of step dt -> (n, D) velocities: the derivative of the
    least-squares polynomial of degree polyorder over the window_s around each sample (the
    window odd, shortened to the segment; central differences when too short for a fit)."""
    n = len(xy)
    w = max(round(window_s / dt) | 1, polyorder + 2 | 1)
    if n < w:
        w = n if n % 2 else n - 1
    if w <= polyorder:
        return np.gradient(xy, dt, axis=0) if n > 1 else np.zeros_like(xy)
    return savgol_filter(xy, w, polyorder, deriv=1, delta=dt, axis=0, mode="interp")


def rts_velocity(xy: np.ndarray, dt: float, accel_sigma: float, pos_sigma: float) -> np.ndarray:
    """(n, D) positions on a grid of step dt -> (n, D) velocities of a constant-velocity Kalman
    filter (white acceleration accel_sigma m/s^2, measurement noise pos_sigma m) run forward and
    smoothed backward (Rauch-Tung-Striebel), each axis on its own, by filterpy."""
    from filterpy.common import Q_discrete_white_noise
    from filterpy.kalman import KalmanFilter

    out = np.zeros_like(xy)
    for d in range(xy.shape[1]):
        kf = KalmanFilter(dim_x=2, dim_z=1)
        kf.F = np.array([[1.0, dt], [0.0, 1.0]])
        kf.H = np.array([[1.0, 0.0]])
        kf.Q = Q_discrete_white_noise(2, dt, accel_sigma**2)
        kf.R = np.array([[pos_sigma**2]])
        kf.x = np.array([[xy[0, d]], [0.0]])
        kf.P = np.diag([pos_sigma**2, 25.0])
        mu, cov, _, _ = kf.batch_filter(xy[:, d : d + 1, None])
        xs, _, _, _ = kf.rts_smoother(mu, cov)
        out[:, d] = xs[:, 1, 0]
    return out


def velocity(xy: np.ndarray, tracker_v: np.ndarray, dt: float, cfg: KinematicsConfig) -> np.ndarray:
    """(n, 2) positions (and the tracker's (n, 2) velocities) of one segment -> (n, 2) velocities
    by cfg.filter."""
    if cfg.filter == "savgol":
        return savgol_velocity(xy, dt, cfg.window_s, cfg.polyorder)
    if cfg.filter == "rts":
        return rts_velocity(xy, dt, cfg.accel_sigma_mps2, cfg.pos_sigma_m)
    if cfg.filter == "tracker":
        return np.nan_to_num(tracker_v)
    return np.gradient(xy, dt, axis=0) if len(xy) > 1 else np.zeros_like(xy)


def segments(t: np.ndarray, max_gap_s: float) -> np.ndarray:
    """(n,) increasing times of one track -> (m + 1,) offsets of its segments (split where
    consecutive rows are more than max_gap_s apart)."""
    cut = np.flatnonzero(np.diff(t) > max_gap_s) + 1
    return np.concatenate([[0], cut, [len(t)]]).astype(np.int64)


def kinematics(table: TrackTable, cfg: KinematicsConfig, dt: float | None = None) -> Motion:
    """The tracks' motion (see the module docstring); dt: the grid step, default the median
    frame period."""
    dt = frame_period(table) if dt is None else dt
    ts, xys, vs, steps, segs, counts = [], [], [], [], [], []
    n_seg = 0
    for k in range(len(table.ids)):
        r = slice(table.start[k], table.start[k + 1])
        t, xy, tv = table.t[r], table.xy[r], table.v[r]
        bounds = segments(t, cfg.max_gap_s)
        n_k = 0
        for a, b in pairwise(bounds):
            n = round((t[b - 1] - t[a]) / dt) + 1
            step = (t[b - 1] - t[a]) / (n - 1) if n > 1 else dt
            grid = t[a] + step * np.arange(n)
            g_xy = np.stack([np.interp(grid, t[a:b], xy[a:b, i]) for i in range(2)], 1)
            g_v = np.stack([np.interp(grid, t[a:b], tv[a:b, i]) for i in range(2)], 1)
            ts.append(grid)
            xys.append(g_xy)
            vs.append(velocity(g_xy, g_v, step, cfg))
            steps.append(np.full(n, step))
            segs.append(np.full(n, n_seg))
            n_seg += 1
            n_k += n
        counts.append(n_k)
    cat = lambda parts, shape: np.concatenate(parts) if parts else np.zeros(shape)
    t, xy, vel = cat(ts, (0,)), cat(xys, (0, 2)), cat(vs, (0, 2))
    segment = cat(segs, (0,)).astype(np.int64)
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    track = np.repeat(np.arange(len(table.ids)), counts)
    raw = np.linalg.norm(vel, axis=1)
    speed = np.minimum(raw, cfg.max_speed_mps)
    valid = segment[1:] == segment[:-1]
    iv_dt = np.where(valid, cat(steps, (0,))[:-1], 0.0)
    iv_speed = np.where(valid, 0.5 * (speed[1:] + speed[:-1]), 0.0)
    raw_a = np.where(valid, np.diff(speed) / np.where(valid, iv_dt, 1.0), 0.0)
    accel = np.clip(raw_a, -cfg.max_accel_mps2, cfg.max_accel_mps2)
    K = len(table.ids)
    return Motion(
        ids=table.ids,
        start=start,
        t=t,
        xy=xy,
        velocity=vel,
        speed=speed,
        segment=segment,
        dt=float(dt),
        valid=valid,
        interval_dt=iv_dt,
        interval_speed=iv_speed,
        accel=accel,
        speed_spikes=np.bincount(track[raw > cfg.max_speed_mps], minlength=K),
        accel_spikes=np.bincount(track[:-1][np.abs(raw_a) > cfg.max_accel_mps2], minlength=K),
    )
