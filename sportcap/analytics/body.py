"""Metrics from the captured bodies (SMPL joints per track and frame), which a centroid tracker
cannot give: steps, cadence, stride length, jumps and their height, body lean in sprints.

Joints are (T, 24, 3), venue frame, metres, z up, NaN where the track has no body. Definitions
(docs/analytics.md):

- step: the ankles' separation along the body's forward axis (the ground-plane normal of the hip
  line, pointing where the pelvis faces) changes sign, past `hysteresis` either side; a step is
  counted at the first frame beyond it. Frames further apart than `max_gap_s` start afresh.
- cadence: over the pairs of consecutive steps at most `max_step_interval_s` apart, 60 x their
  number / their summed duration, steps per minute; stride length: twice the mean ground distance
  the pelvis moves between such steps, m (a stride is two steps).
- jump: the lower foot (SMPL foot joints) at least `clearance` above its ground level (the
  track's 5th percentile of the lower foot's height) on consecutive frames spanning at least
  `min_s`, lifting the pelvis at least `min_height`; its height is the pelvis's peak (a parabola
  through the highest frame and its neighbours) above the median pelvis height of the track's
  frames on the ground, m.
- lean: the angle from vertical of the pelvis-to-neck line, positive towards the direction of
  travel, averaged over the frames at `min_speed` or faster, degrees.
"""

from __future__ import annotations

from itertools import pairwise

import numpy as np

from sportcap.analytics.config import BodyConfig
from sportcap.analytics.kinematics import segments
from sportcap.body.skeleton import JOINT_NAMES

PELVIS, L_HIP, R_HIP = (JOINT_NAMES.index(n) for n in ("pelvis", "left_hip", "right_hip"))
L_ANKLE, R_ANKLE = JOINT_NAMES.index("left_ankle"), JOINT_NAMES.index("right_ankle")
L_FOOT, R_FOOT, NECK = (JOINT_NAMES.index(n) for n in ("left_foot", "right_foot", "neck"))
BODY_COLUMNS = ("steps", "cadence_spm", "stride_m", "jumps", "jump_height_m", "lean_deg")


def forward_axis(joints: np.ndarray) -> np.ndarray:
    """(T, 24, 3) joints -> (T, 2) unit ground-plane forward axis: the hip line (right to left)
    turned a quarter clockwise, seen from above."""
    left = joints[:, L_HIP, :2] - joints[:, R_HIP, :2]
    f = np.stack([left[:, 1], -left[:, 0]], 1)
    return f / np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-9)


def step_frames(joints: np.ndarray, t: np.ndarray, hysteresis: float, max_gap_s: float) -> list[np.ndarray]:
    """(T, 24, 3) joints at (T,) seconds -> per run of frames (no NaN, none more than max_gap_s
    apart) the frame indices (into T) of its steps."""
    ok = np.flatnonzero(np.isfinite(joints[:, [L_HIP, R_HIP, L_ANKLE, R_ANKLE]]).all((1, 2)))
    sep = ((joints[ok, L_ANKLE, :2] - joints[ok, R_ANKLE, :2]) * forward_axis(joints[ok])).sum(1)
    side = np.where(sep > hysteresis, 1, np.where(sep < -hysteresis, -1, 0))
    out = []
    bounds = segments(t[ok], max_gap_s)
    for a, b in pairwise(bounds):
        nz = np.flatnonzero(side[a:b]) + a
        flips = nz[1:][side[nz[1:]] != side[nz[:-1]]]
        out.append(ok[flips])
    return out


def step_metrics(joints: np.ndarray, t: np.ndarray, cfg: BodyConfig, max_gap_s: float) -> tuple[int, float, float]:
    """(steps, cadence steps/min, stride m) of one track (definitions in the module docstring;
    NaN cadence and stride without two steps close enough)."""
    runs = step_frames(joints, t, cfg.step_hysteresis_m, max_gap_s)
    intervals, lengths = [], []
    for f in runs:
        dt = np.diff(t[f])
        close = dt <= cfg.max_step_interval_s
        intervals.append(dt[close])
        lengths.append(np.linalg.norm(np.diff(joints[f, PELVIS, :2], axis=0), axis=1)[close])
    intervals, lengths = np.concatenate(intervals or [[]]), np.concatenate(lengths or [[]])
    steps = int(sum(len(f) for f in runs))
    if not len(intervals):
        return steps, float("nan"), float("nan")
    return steps, 60.0 * len(intervals) / float(intervals.sum()), 2.0 * float(lengths.mean())


def peak(z: np.ndarray, i: int) -> float:
    """The vertex of the parabola through z[i - 1], z[i], z[i + 1] (z[i] at the ends or where a
    neighbour is NaN or the three are not concave)."""
    if i == 0 or i == len(z) - 1 or not np.isfinite(z[i - 1 : i + 2]).all():
        return float(z[i])
    z0, z1, z2 = z[i - 1 : i + 2]
    curve = z0 - 2 * z1 + z2
    return float(z1 - (z2 - z0) ** 2 / (8 * curve)) if curve < 0 else float(z1)


def jump_metrics(joints: np.ndarray, t: np.ndarray, cfg: BodyConfig) -> tuple[int, float]:
    """(jumps, the highest jump's height m; NaN without a jump) of one track."""
    lower = np.minimum(joints[:, L_FOOT, 2], joints[:, R_FOOT, 2])
    pelvis = joints[:, PELVIS, 2]
    ok = np.isfinite(lower) & np.isfinite(pelvis)
    if not ok.any():
        return 0, float("nan")
    ground = np.percentile(lower[ok], 5)
    air = ok & (lower - ground >= cfg.jump_clearance_m)
    if not air.any() or air.all():
        return 0, float("nan")
    base = float(np.median(pelvis[ok & ~air]))
    m = np.concatenate([[False], air, [False]]).astype(np.int8)
    starts, ends = np.flatnonzero(np.diff(m) == 1), np.flatnonzero(np.diff(m) == -1)  # [s, e)
    frame_dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.1
    heights = []
    for s, e in zip(starts, ends):
        if (e - s) * frame_dt >= cfg.jump_min_s - 1e-6:
            i = s + int(np.argmax(pelvis[s:e]))
            h = peak(pelvis, i) - base
            if h >= cfg.jump_min_height_m:  # a foot raised high (a kick, a misplaced foot) lifts no pelvis
                heights.append(h)
    return len(heights), (max(heights) if heights else float("nan"))


def lean_deg(joints: np.ndarray, velocity: np.ndarray, min_speed: float) -> float:
    """Mean forward lean (degrees) of (T, 24, 3) joints over the frames whose (T, 2) ground
    velocity (m/s) is at least min_speed; NaN without such a frame."""
    speed = np.linalg.norm(velocity, axis=1)
    trunk = joints[:, NECK] - joints[:, PELVIS]
    fast = (speed >= min_speed) & np.isfinite(trunk).all(1)
    if not fast.any():
        return float("nan")
    u = velocity[fast] / speed[fast, None]
    along = (trunk[fast, :2] * u).sum(1)
    return float(np.degrees(np.arctan2(along, trunk[fast, 2])).mean())


def body_metrics(joints: np.ndarray, t: np.ndarray, velocity: np.ndarray, cfg: BodyConfig, max_gap_s: float) -> dict:
    """(K, T, 24, 3) joints of K tracks at (T,) seconds, (K, T, 2) their ground velocity m/s
    (NaN where unknown) -> {column: (K,) array} for BODY_COLUMNS."""
    K = len(joints)
    out = {c: np.full(K, np.nan) for c in BODY_COLUMNS}
    for k in range(K):
        out["steps"][k], out["cadence_spm"][k], out["stride_m"][k] = step_metrics(joints[k], t, cfg, max_gap_s)
        out["jumps"][k], out["jump_height_m"][k] = jump_metrics(joints[k], t, cfg)
        out["lean_deg"][k] = lean_deg(joints[k], np.nan_to_num(velocity[k]), cfg.lean_min_kmh / 3.6)
    return out
