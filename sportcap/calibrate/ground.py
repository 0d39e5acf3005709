"""Each sensor's floor: a robust plane fit to its static points, and the pose that levels it.

The floor is the plane that covers the most ground area below the sensor. RANSAC
(scikit-learn's RANSACRegressor) runs on the points thinned to one per `area_cell_m` square, so a
bank or a ramp right under a sensor, dense in returns, does not outvote the pitch, which is far
larger in area; a candidate plane tilted more than `max_tilt_deg` from the starting pose's up is
no floor. The inliers' least-squares plane (SVD) is the floor; z = 0 on it, and the rest of the
sensor's pose (yaw, x, y) is left to the registration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from matplotlib.path import Path as PolygonPath
from scipy.spatial.transform import Rotation
from sklearn.linear_model import LinearRegression, RANSACRegressor

from sportcap.errors import InputError


@dataclass(frozen=True)
class GroundFit:
    """normal (3,) unit, up, in the sensor frame; height (m) of the sensor above the plane
    (normal . p + height = 0 on the floor); inliers: floor points used; rms (m): their distance
    to the plane; tilt_deg: how far the starting pose's up was from the floor's normal."""

    normal: np.ndarray
    height: float
    inliers: int
    rms: float
    tilt_deg: float


def fit_ground(
    points: np.ndarray,
    r0: np.ndarray,
    t0: np.ndarray,
    zone: np.ndarray | None = None,
    threshold_m: float = 0.06,
    area_cell_m: float = 0.5,
    max_tilt_deg: float = 15.0,
    min_range_m: float = 1.0,
    seed: int = 0,
    sensor: str = "sensor",
) -> GroundFit:
    """The floor of (N, 3) sensor-frame static points, given the starting pose (r0 (3, 3), t0 (3,)).

    zone: (K, 2) venue polygon the floor is sought in (under the starting pose; None: anywhere).
    1. points below the sensor, at least min_range_m from it (not its own mount or vehicle),
       inside the zone, one per area cell (in the starting pose's levelled frame);
    2. RANSAC of z = a x + b y + c on them; a plane steeper than max_tilt_deg, or with more than
       2 % of them clearly below it (nothing stands below the floor: that plane is a table top,
       the sensor's own platform, a bank it stands over), is refused;
    3. least squares (SVD) on all the candidates within threshold_m of that plane, twice.
    """
    q = points @ r0.T  # sensor-centred, axes of the starting pose
    cand = (q[:, 2] < 0) & (np.linalg.norm(q, axis=1) >= min_range_m)
    if zone is not None:
        cand &= PolygonPath(zone).contains_points(q[:, :2] + t0[:2])
    idx = np.flatnonzero(cand)
    if len(idx) < 50:
        raise InputError(f"{sensor}: only {len(idx)} static returns below the sensor: no floor to level it on")
    n, d = _ransac(q, idx, threshold_m, area_cell_m, max_tilt_deg, seed, sensor)
    for _ in range(2):
        near = cand & (np.abs(q @ n + d) < threshold_m)
        if near.sum() < 3:
            raise InputError(f"{sensor}: the floor plane has fewer than 3 returns")
        c = q[near].mean(0)
        n = np.linalg.svd(q[near] - c, full_matrices=False)[2][2]
        n = n if n[2] > 0 else -n
        d = -float(n @ c)
    rms = float(np.sqrt(np.mean((q[near] @ n + d) ** 2)))
    tilt = float(np.degrees(np.arccos(np.clip(n[2], -1, 1))))
    return GroundFit(r0.T @ n, d, int(near.sum()), rms, tilt)


def level(r0: np.ndarray, t0: np.ndarray, ground: GroundFit, floor_z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The starting pose turned by the least rotation that makes the floor's normal vertical, at
    the floor's height: rotation (3, 3), translation (3,) (x, y kept from t0)."""
    up = r0 @ ground.normal
    turn = Rotation.align_vectors([[0.0, 0.0, 1.0]], [up])[0].as_matrix()  # the least rotation taking up to z
    return turn @ r0, np.array([t0[0], t0[1], floor_z + ground.height])


def _ransac(
    q: np.ndarray,
    idx: np.ndarray,
    threshold_m: float,
    area_cell_m: float,
    max_tilt_deg: float,
    seed: int,
    sensor: str,
    below_share: float = 0.02,
) -> tuple[np.ndarray, float]:
    """RANSAC plane (normal (3,) up, offset d: n . q + d = 0) of the points q[idx], one per area
    cell, with at most below_share of the points q[idx] more than 3 threshold_m below it."""
    cell = np.floor(q[idx, :2] / area_cell_m).astype(np.int64)
    _, first = np.unique(cell, axis=0, return_index=True)
    thin = q[idx[first]]
    if len(thin) < 3:
        raise InputError(f"{sensor}: too few static returns below the sensor to find its floor")
    max_slope = np.tan(np.radians(max_tilt_deg))

    every = q[
        idx[:: max(1, len(idx) // 5000)]
    ]  # the candidates themselves, not thinned: a floor seen in a few places counts

    def valid(m, X, y) -> bool:
        if float(np.hypot(*m.coef_)) >= max_slope:
            return False
        under = every[:, 2] < m.predict(every[:, :2]) - 3 * threshold_m
        return under.mean() <= below_share

    ransac = RANSACRegressor(
        LinearRegression(), residual_threshold=threshold_m, max_trials=500, random_state=seed, is_model_valid=valid
    )
    try:
        ransac.fit(thin[:, :2], thin[:, 2])
    except ValueError as e:  # no valid consensus set
        raise InputError(f"{sensor}: no floor plane found among its static returns ({e})") from None
    a, b = ransac.estimator_.coef_
    n = np.array([-a, -b, 1.0]) / np.sqrt(a * a + b * b + 1)
    return n, float(-ransac.estimator_.intercept_ * n[2])
