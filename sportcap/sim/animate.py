"""Body motion for a trajectory: library clips chosen by speed and tag, time-warped and blended.

For each player the clip playing is one whose own root speed is near the player's speed; its
playback rate is the ratio of the two, so strides match the ground covered and the feet do not
slide. The clip's facing is replaced by the player's heading, its horizontal root path by the
trajectory, and its pelvis height is scaled to the player's leg length. Clip changes cross-fade
over 0.3 s (slerp per joint). Standing players play low-speed clips at their own pace.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from sportcap.motion.library import MotionClip
from sportcap.sim.play import Trajectories

LOCOMOTION_TAGS = {"walk", "run_jog", "turn", "stop_start", "basketball", "soccer_kick", "stand_idle"}
_BLEND_S = 0.3
_MIN_RATE, _MAX_RATE = 0.6, 1.8


@dataclass(frozen=True)
class ClipFeatures:
    """Per library clip: local pose with the facing removed, speed and height per frame."""

    clip: MotionClip
    local_rot: np.ndarray  # T x 24 x 4 quaternions (x, y, z, w); joint 0 with yaw removed
    speed: np.ndarray  # T horizontal root speed (m/s, smoothed over 0.5 s)
    pelvis_z: np.ndarray  # T pelvis height above the ground
    leg: float  # standing pelvis height of the clip's body
    median_speed: float


@dataclass(frozen=True)
class BodyMotion:
    """SMPL parameters of P players at the trajectory's sample times (S of them)."""

    global_orient: np.ndarray  # P x S x 3
    body_pose: np.ndarray  # P x S x 69
    transl: np.ndarray  # P x S x 3 (pelvis position minus the rest pelvis)
    betas: np.ndarray  # P x 10


_FORWARD = np.array([0.0, 0.0, 1.0])  # the body frame's forward axis (SMPL: z)


def facing_yaw(global_orient: np.ndarray) -> np.ndarray:
    """T x 3 axis-angle to T yaw (rad) of the body's forward axis projected on the ground."""
    f = Rotation.from_rotvec(global_orient).apply(_FORWARD)
    return np.arctan2(f[:, 1], f[:, 0])


def clip_features(clip: MotionClip, leg: float) -> ClipFeatures:
    """Precompute what selection and playback need; leg: the clip body's standing pelvis height."""
    yaw = facing_yaw(clip.global_orient)
    g = Rotation.from_rotvec([0, 0, 1.0] * (-yaw[:, None])) * Rotation.from_rotvec(clip.global_orient)
    rot = Rotation.from_rotvec(clip.pose().reshape(-1, 3)).as_quat().reshape(clip.frames, 24, 4)
    rot[:, 0] = g.as_quat()
    vel = np.gradient(clip.transl[:, :2], 1.0 / clip.fps, axis=0) if clip.frames > 1 else np.zeros((1, 2))
    k = max(1, int(clip.fps * 0.5))
    speed = np.convolve(np.linalg.norm(vel, axis=1), np.ones(k) / k, mode="same")
    # transl is the pelvis position (the default body's rest pelvis is at the origin)
    return ClipFeatures(clip, rot, speed, clip.transl[:, 2], leg, float(np.median(speed)))


def select_clips(clips: list[MotionClip], sport: str) -> list[MotionClip]:
    """Clips usable for play: locomotion-like tags, minus the other sport's specialities."""
    other = "basketball" if sport == "football" else "soccer_kick"
    keep = [c for c in clips if set(c.tags) & LOCOMOTION_TAGS and other not in c.tags and "acrobatic" not in c.tags]
    return keep or clips


def animate(traj: Trajectories, feats: list[ClipFeatures], betas: np.ndarray, legs: np.ndarray, seed: int) -> BodyMotion:
    """Body motion for every player of `traj` (legs: P standing pelvis heights)."""
    rng = np.random.default_rng(seed)
    P, S = traj.position.shape[:2]
    dt = float(traj.times[1] - traj.times[0]) if S > 1 else 0.02
    speed = np.linalg.norm(traj.velocity, axis=-1)
    speeds = np.array([f.median_speed for f in feats])
    out_q = np.zeros((P, S, 24, 4))
    out_z = np.zeros((P, S))
    for p in range(P):
        cur, phase = None, 0.0
        prev_q = None
        blend_left = 0.0
        for s in range(S):
            v = speed[p, s]
            if cur is None or phase >= len(feats[cur].speed) - 1 or _mismatch(v, feats[cur].speed[int(phase)]):
                nxt = _pick(v, speeds, rng)
                if cur is not None:
                    prev_q, blend_left = out_q[p, s - 1], _BLEND_S
                cur = nxt
                phase = float(rng.integers(0, max(1, len(feats[cur].speed) // 2)))
            f = feats[cur]
            q, z = _sample(f, phase)
            if blend_left > 0 and prev_q is not None:
                w = blend_left / _BLEND_S
                q = _slerp(q, prev_q, w)
                blend_left -= dt
            out_q[p, s] = q
            out_z[p, s] = z * legs[p] / f.leg
            clip_v = f.speed[int(phase)]
            rate = np.clip(v / clip_v, _MIN_RATE, _MAX_RATE) if v > 0.5 and clip_v > 0.3 else 1.0
            phase += rate * dt * f.clip.fps
    # facing: the player's heading applied to the yaw-free root rotation
    root = Rotation.from_rotvec(np.concatenate([np.zeros((P * S, 2)), traj.heading.reshape(-1, 1)], 1))
    go = (root * Rotation.from_quat(out_q[:, :, 0].reshape(-1, 4))).as_rotvec().reshape(P, S, 3)
    bp = Rotation.from_quat(out_q[:, :, 1:].reshape(-1, 4)).as_rotvec().reshape(P, S, 69)
    transl = np.concatenate([traj.position, out_z[..., None]], axis=-1)
    return BodyMotion(go, bp, transl, betas)


def _mismatch(v: float, clip_v: float) -> bool:
    """True when the clip can no longer match the player's speed by time-warping."""
    if v < 0.5:
        return clip_v > 1.2
    return not (_MIN_RATE * 0.9 <= v / max(clip_v, 0.3) <= _MAX_RATE * 1.1)


def _pick(v: float, speeds: np.ndarray, rng) -> int:
    """A random clip among the few whose speed is closest to v."""
    order = np.argsort(np.abs(np.log((speeds + 0.3) / (v + 0.3))))
    return int(rng.choice(order[: min(5, len(order))]))


def _sample(f: ClipFeatures, phase: float) -> tuple[np.ndarray, float]:
    """24 x 4 quaternions and pelvis height at a fractional frame (slerp between neighbours)."""
    i = int(phase)
    j = min(i + 1, len(f.speed) - 1)
    w = phase - i
    return _slerp(f.local_rot[i], f.local_rot[j], w), (1 - w) * f.pelvis_z[i] + w * f.pelvis_z[j]


def _slerp(a: np.ndarray, b: np.ndarray, w: float) -> np.ndarray:
    """Per-row quaternion slerp from a (w=0) to b (w=1); ... x 4 (x, y, z, w)."""
    d = (a * b).sum(-1, keepdims=True)
    b = np.where(d < 0, -b, b)
    d = np.abs(d).clip(0, 1)
    theta = np.arccos(d)
    sin = np.sin(theta)
    small = sin < 1e-6
    wa = np.where(small, 1 - w, np.sin((1 - w) * theta) / np.where(small, 1, sin))
    wb = np.where(small, w, np.sin(w * theta) / np.where(small, 1, sin))
    q = wa * a + wb * b
    return q / np.linalg.norm(q, axis=-1, keepdims=True)
