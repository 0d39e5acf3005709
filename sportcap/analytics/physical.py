"""Physical metrics per track from its motion (sportcap.analytics.kinematics.Motion).

Everything counted over time is counted over the motion's intervals (consecutive samples of one
segment): time on the pitch is their summed duration, distance the trapezoid integral of speed
over them, a band's distance that of the intervals whose speed is in the band, and an effort
(sprint, acceleration, deceleration) a run of consecutive intervals over its threshold whose
summed duration reaches the minimum.

Metabolic power follows di Prampero & Osgnach (2018) as floodlight's MetabolicPowerModel
implements it (walking from their table of polynomials, running from Minetti & Parvei 2018), on
the motion's speed and acceleration rather than floodlight's unfiltered differences. floodlight
itself pins pandas below 3, which this project is past, so the published equations are written
here and tested against values worked by hand.
"""

from __future__ import annotations

import numpy as np

from sportcap.analytics.config import PhysicalConfig
from sportcap.analytics.kinematics import Motion

G = 9.80665  # m/s^2
AIR_K = 0.0037  # air resistance coefficient of the equivalent slope, 1/m (di Prampero & Osgnach 2018)
RUNNING_COST = 3.6  # J/(kg m): constant-speed running on flat grass, the unit of equivalent distance
# Energy cost of walking, J/(kg m), a polynomial in speed (v^4 ... v^0) per equivalent slope
# (rows at WALK_ES), linearly interpolated between slopes (di Prampero & Osgnach 2018, table 1).
WALK_ES = np.array([-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3, 0.4])
WALK_COEF = np.array(
    [
        [0.28, -1.66, 3.81, -3.96, 4.01],
        [0.03, -0.15, 0.98, -2.25, 3.14],
        [0.69, -3.21, 5.94, -5.07, 2.79],
        [1.25, -6.57, 13.14, -11.15, 5.35],
        [0.68, -4.17, 10.17, -10.31, 8.66],
        [3.80, -14.91, 22.94, -14.53, 11.24],
        [44.95, -122.88, 126.94, -57.46, 21.39],
        [94.62, -213.94, 184.43, -68.49, 25.04],
    ]
)
# Walk-to-run transition speed, m/s, a polynomial in the equivalent slope (ES^5 ... ES^0).
TRANSITION = np.array([-107.05, 113.13, -1.13, -15.84, -1.7, 2.27])
MAX_WALK_MPS = 2.5  # faster than this is running whatever the slope


def metabolic_power(speed: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """(n,) speed m/s and (n,) forward acceleration m/s^2 -> (n,) metabolic power, W/kg.

    1. Equivalent slope ES = a / g + k v^2 / g; equivalent mass EM = sqrt(ES^2 + 1).
    2. Running (v at or above the transition speed of ES, or above 2.5 m/s): cost
       C = EM (39.5 ES + 3.6 e^(-4 ES)) for ES >= 0, EM (-8.34 ES + 3.6 e^(13 ES)) below.
    3. Walking: C = EM x the walking polynomial of ES at v.
    4. P = C v.
    """
    v = np.asarray(speed, np.float64)
    es = np.asarray(accel, np.float64) / G + AIR_K * v**2 / G
    em = np.sqrt(es**2 + 1.0)
    running = (v >= np.polyval(TRANSITION, es)) | (v > MAX_WALK_MPS)
    run_cost = np.where(
        es >= 0,
        39.5 * es + 3.6 * np.exp(-4.0 * np.maximum(es, 0.0)),
        -8.34 * es + 3.6 * np.exp(13.0 * np.minimum(es, 0.0)),
    )
    coef = np.stack([np.interp(es, WALK_ES, WALK_COEF[:, i]) for i in range(WALK_COEF.shape[1])], -1)
    walk_cost = (coef * v[..., None] ** np.arange(4, -1, -1)).sum(-1)
    return em * np.where(running, run_cost, walk_cost) * v


def efforts(above: np.ndarray, motion: Motion, min_s: float) -> np.ndarray:
    """(N - 1,) bool per interval -> (K,) per track the runs of consecutive valid intervals
    where it holds whose summed duration is at least min_s (within a microsecond)."""
    m = np.concatenate([[False], above & motion.valid, [False]])
    d = np.diff(m.astype(np.int8))
    s, e = np.flatnonzero(d == 1), np.flatnonzero(d == -1)  # runs [s, e)
    cum = np.concatenate([[0.0], np.cumsum(motion.interval_dt)])
    long = cum[e] - cum[s] >= min_s - 1e-6
    return np.bincount(motion.sample_track[s[long]], minlength=len(motion.ids))


def physical_metrics(motion: Motion, cfg: PhysicalConfig) -> dict[str, np.ndarray]:
    """Per track (K,) arrays, in ids order: time_on_s, distance_m, band1_m ... bandB_m,
    top_speed_mps, sprints, accelerations, decelerations, distance_per_min_m, metabolic_power_wkg
    (mean over the time on), energy_kjkg, equivalent_distance_m (energy / 3.6 J/(kg m)),
    high_power_distance_m (covered above cfg.high_power_wkg), speed_spikes, accel_spikes."""
    K = len(motion.ids)
    track = motion.sample_track[:-1] if len(motion.t) else np.zeros(0, np.int64)
    dt = motion.interval_dt
    step = motion.interval_speed * dt
    total = lambda w: np.bincount(track, w, minlength=K)
    time_on = total(dt)
    distance = total(step)
    out = {"time_on_s": time_on, "distance_m": distance}
    edges = np.asarray(cfg.speed_bands_kmh) / 3.6
    band = np.searchsorted(edges, motion.interval_speed, side="right") - 1
    for b in range(len(edges)):
        out[f"band{b + 1}_m"] = total(np.where(band == b, step, 0.0))
    top = np.zeros(K)
    has = np.diff(motion.start) > 0
    if has.any():
        top[has] = np.maximum.reduceat(motion.speed, motion.start[:-1][has])
    out["top_speed_mps"] = top
    out["sprints"] = efforts(motion.interval_speed >= cfg.sprint_kmh / 3.6, motion, cfg.sprint_min_s)
    out["accelerations"] = efforts(motion.accel >= cfg.accel_mps2, motion, cfg.accel_min_s)
    out["decelerations"] = efforts(motion.accel <= -cfg.accel_mps2, motion, cfg.accel_min_s)
    minutes = time_on / 60.0
    out["distance_per_min_m"] = np.divide(distance, minutes, out=np.full(K, np.nan), where=minutes > 0)
    power = metabolic_power(motion.interval_speed, motion.accel)
    energy = total(power * dt)  # J/kg
    out["metabolic_power_wkg"] = np.divide(energy, time_on, out=np.full(K, np.nan), where=time_on > 0)
    out["energy_kjkg"] = energy / 1000.0
    out["equivalent_distance_m"] = energy / RUNNING_COST
    out["high_power_distance_m"] = total(np.where(power > cfg.high_power_wkg, step, 0.0))
    out["speed_spikes"] = motion.speed_spikes
    out["accel_spikes"] = motion.accel_spikes
    return out
