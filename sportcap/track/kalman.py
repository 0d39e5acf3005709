"""Kalman filter pieces for a player on the ground plane, built on `filterpy.kalman.KalmanFilter`.

Ground state [x, y, vx, vy] (metres, m/s), constant velocity, with the discrete white-noise
acceleration process noise (acceleration constant over one step, standard deviation sigma_a m/s^2)
computed for each step's own dt, so missing or irregular frames need nothing special. Height (the
top of the player's cluster) is a separate 1-D random walk, because jumps and crouches have nothing
to do with running.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

H_XY = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])  # (2, 4) measures x, y
_ONE = np.eye(1)


def transition(dt: float) -> np.ndarray:
    """(4, 4) constant-velocity F for a step of dt seconds."""
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    return f


def process_noise(dt: float, sigma_a: float) -> np.ndarray:
    """(4, 4) Q of a white acceleration with standard deviation sigma_a (m/s^2) held over dt seconds.

    Per axis [[dt^4/4, dt^3/2], [dt^3/2, dt^2]] * sigma_a^2, in the [x, y, vx, vy] order.
    """
    return Q_discrete_white_noise(dim=2, dt=dt, var=sigma_a**2, block_size=2, order_by_dim=False)


def measurement_var(n_points: np.ndarray, sigma_m: float, ref_points: float) -> np.ndarray:
    """(D,) per-axis variance of a cluster centre, from (D,) point counts.

    sigma_m holds at ref_points or more; below that the centre of a sparse cluster (a far or
    half-hidden player) wanders more, roughly as 1 / sqrt(n) like a mean of n points.
    """
    n = np.maximum(np.asarray(n_points, np.float64), 1.0)
    return sigma_m**2 * np.maximum(1.0, ref_points / n)


def new_ground_filter(xy: np.ndarray, r2: float, velocity_sigma: float) -> KalmanFilter:
    """A filter at (2,) position xy with position variance r2 and an unknown velocity."""
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.x = np.array([[xy[0]], [xy[1]], [0.0], [0.0]])
    kf.P = np.diag([r2, r2, velocity_sigma**2, velocity_sigma**2])
    kf.H = H_XY.copy()
    return kf


def predict_ground(kf: KalmanFilter, f: np.ndarray, q: np.ndarray) -> None:
    """Advance kf in place by one step of (4, 4) transition f and process noise q (one pair serves
    every track of a frame)."""
    kf.predict(F=f, Q=q)


def update_ground(kf: KalmanFilter, xy: np.ndarray, r2: float) -> None:
    """Correct kf in place with a (2,) position measured with per-axis variance r2."""
    kf.update(np.asarray(xy, np.float64), R=r2 * np.eye(2))


def new_height_filter(z: float, sigma: float) -> KalmanFilter:
    """A 1-D filter at height z (m) with variance sigma^2, which is also its measurement variance."""
    kf = KalmanFilter(dim_x=1, dim_z=1)
    kf.x = np.array([[z]])
    kf.P = np.array([[sigma**2]])
    kf.H = np.array([[1.0]])
    kf.R = np.array([[sigma**2]])
    return kf


def predict_height(kf: KalmanFilter, dt: float, rate_sigma: float) -> None:
    """Random-walk step in place: the height variance grows by rate_sigma^2 * |dt| (rate_sigma in
    m/sqrt(s); dt may be negative, as in predicted_xy)."""
    kf.predict(F=_ONE, Q=np.array([[rate_sigma**2 * abs(dt)]]))


def update_height(kf: KalmanFilter, z: float, r2: float | None = None) -> None:
    """Correct the height filter in place with a measured cluster top z (m), of variance r2 (None:
    the filter's own R)."""
    kf.update(np.array([[z]]), R=None if r2 is None else np.array([[r2]]))


def predicted(x: np.ndarray, p: np.ndarray, dt: float, sigma_a: float) -> tuple[np.ndarray, np.ndarray]:
    """Pure prediction of K ground states: (K, 4) means and (K, 4, 4) covariances dt seconds ahead."""
    f = transition(dt)
    return x @ f.T, f @ p @ f.T + process_noise(dt, sigma_a)


def predicted_xy(x: np.ndarray, p: np.ndarray, dt: np.ndarray, sigma_a: float) -> tuple[np.ndarray, np.ndarray]:
    """Pure prediction of K ground states to D times each: the position part of `predicted`.

    x (K, 4), p (K, 4, 4); dt (K, D) seconds from each state's own time, either sign (a detection
    seen a little before the state's time is retrodicted). Returns (K, D, 2) means and (K, D, 2, 2)
    covariances: P_pp + dt (P_pv + P_vp) + dt^2 P_vv + sigma_a^2 dt^4 / 4 I.
    """
    t = dt[..., None, None]
    pv = p[:, None, :2, 2:]
    cov = p[:, None, :2, :2] + t * (pv + pv.swapaxes(-1, -2)) + t * t * p[:, None, 2:, 2:] \
        + (sigma_a**2 * t**4 / 4) * np.eye(2)
    return x[:, None, :2] + x[:, None, 2:] * dt[..., None], cov


@dataclass
class Appearance:
    """A slowly learned scalar a player shows in every frame (the log of his kit's intensity):
    mean and variance of its measurements, an exponential moving average of smoothing `a` after
    the first 1 / a measurements (their plain mean before), the variance starting at `prior_var`."""

    mean: float = float("nan")
    var: float = 0.0625
    n: int = 0

    def update(self, x: float, a: float) -> None:
        """Take in-place one measurement x (NaN: none)."""
        if not np.isfinite(x):
            return
        if self.n == 0:
            self.mean = x
        else:
            w = max(a, 1.0 / (self.n + 1))
            r = x - self.mean
            self.mean += w * r
            self.var += w * (r * r - self.var)
        self.n += 1


def appearance_cost(mean: np.ndarray, var: np.ndarray, x: np.ndarray, sigma: float, cap: float) -> np.ndarray:
    """(T, D) chi-square of (D,) measurements x under (T,) tracks' appearance means and variances:
    min((x - mean)^2 / (var + sigma^2), cap), 0 where either is unknown (NaN). sigma is each
    measurement's own noise; the cap bounds what one odd frame (a player half hidden behind a
    team-mate, a kit seen at a grazing angle) costs."""
    r2 = (x[None, :] - mean[:, None]) ** 2 / (var[:, None] + sigma**2)
    return np.where(np.isfinite(r2), np.minimum(r2, cap), 0.0)
