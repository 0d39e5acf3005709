"""Body motion for a trajectory: library clips chosen by speed and pose, time-warped and blended.

Each clip's root motion is split into a smooth path (its pelvis position and facing, a quadratic
fitted over each stride-long window) and what rides on it (at most 0.15 m): the pelvis's sway about the path and its yaw about the
path's heading, which a planted foot needs to stay planted. Playback puts the path on the player's
trajectory and keeps the rest, so the stance foot stays where it was put down:

1. The clip playing is one whose path speed is near the player's speed; its playback rate is the
   ratio of the two (within 0.6-1.8), so strides match the ground covered. A player faster than
   any clip can be played keeps his clip to its end (the library's fastest held-out clip runs
   3.2 m/s: a sprinter's feet slide).
2. A moving player's path heading is his direction of travel minus the clip's own travel
   direction relative to its facing: a clip stepping sideways or backwards is played stepping
   sideways or backwards, not walking one way and facing another. A standing player faces his
   trajectory's heading (the play). Either way the heading turns at most 6 rad/s.
3. A new clip starts at the frame whose feet (ankles and toes about the pelvis, and their motion
   over 0.1 s) are nearest the current pose's, among the few clips nearest in speed with a second
   left (motion matching), and cross-fades in over 0.3 s while the old clip plays on (slerp per
   joint, sway and travel blended too).
4. The pelvis height is scaled to the player's leg length.

`foot_skate` measures the result: how fast the lower foot moves over the ground.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.signal import savgol_filter
from scipy.spatial.transform import Rotation

from sportcap.body.lbs import posed_joints
from sportcap.body.skeleton import PARENTS
from sportcap.motion.library import MotionClip
from sportcap.sim.play import Trajectories

LOCOMOTION_TAGS = {"walk", "run_jog", "turn", "stop_start", "basketball", "soccer_kick", "stand_idle"}
TOES = (10, 11)
FEET = (7, 8, *TOES)  # ankles and toes: the joints motion matching compares
HEAD = 15
_BLEND_S = 0.3
_PATH_WINDOW_S = 0.8  # the root path's low-pass: about one stride (0.7-1.1 s)
_MAX_SWAY_M = 0.15
_MIN_RATE, _MAX_RATE = 0.6, 1.8
_MOVING = 0.5  # m/s: below, a player stands and faces the play's heading
_TURN_RATE = 6.0  # rad/s, as the play's heading
_CANDIDATES = 5  # clips nearest in speed that motion matching searches
_LEFT_S = 1.0  # a clip matched into must have this long left


@dataclass(frozen=True)
class ClipFeatures:
    """Per library clip frame (T): the pose on the clip's smooth path, and what playback needs."""

    clip: MotionClip
    local_rot: np.ndarray  # T x 24 x 4 quaternions (x, y, z, w); joint 0 relative to the path's heading
    sway: np.ndarray  # T x 2 pelvis offset from the path, in the path's frame (x forward, y left)
    travel: np.ndarray  # T path direction of travel relative to the path's heading (rad)
    speed: np.ndarray  # T path speed (m/s)
    pelvis_z: np.ndarray  # T pelvis height above the ground
    feet: np.ndarray  # T x 24 motion-matching feature: FEET about the pelvis, path frame, and their 0.1 s change
    leg: float  # standing pelvis height of the clip's body
    median_speed: float
    upright: bool  # the head above the pelvis in every frame (no handstands or rolls in play)

    @property
    def last(self) -> int:
        """The last frame's index."""
        return len(self.speed) - 1


@dataclass(frozen=True)
class BodyMotion:
    """SMPL parameters of P players at the trajectory's sample times (S of them)."""

    global_orient: np.ndarray  # P x S x 3
    body_pose: np.ndarray  # P x S x 69
    transl: np.ndarray  # P x S x 3 pelvis position (gt.npz holds the SMPL transl: this minus the rest pelvis)
    betas: np.ndarray  # P x 10


_FORWARD = np.array([0.0, 0.0, 1.0])  # the body frame's forward axis (SMPL: z)


def facing_yaw(global_orient: np.ndarray) -> np.ndarray:
    """T x 3 axis-angle to T yaw (rad) of the body's forward axis projected on the ground."""
    f = Rotation.from_rotvec(global_orient).apply(_FORWARD)
    return np.arctan2(f[:, 1], f[:, 0])


def clip_features(clip: MotionClip, leg: float, rest_joints: np.ndarray) -> ClipFeatures:
    """Precompute what selection and playback need; leg: the clip body's standing pelvis height,
    rest_joints: its 24 x 3 rest joints (body frame), for the feet's positions."""
    yaw = np.unwrap(facing_yaw(clip.global_orient))
    path_yaw, path = _path(yaw, clip.fps), _path(clip.transl[:, :2], clip.fps)
    vel = np.gradient(path, 1.0 / clip.fps, axis=0) if clip.frames > 1 else np.zeros((1, 2))
    speed = np.linalg.norm(vel, axis=1)
    travel = np.where(speed > 0.2, _wrap(np.arctan2(vel[:, 1], vel[:, 0]) - path_yaw), 0.0)
    c, s = np.cos(path_yaw), np.sin(path_yaw)
    d = clip.transl[:, :2] - path
    sway = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], 1)
    sway *= np.minimum(1.0, _MAX_SWAY_M / np.maximum(np.linalg.norm(sway, axis=1, keepdims=True), 1e-9))
    unturn = Rotation.from_rotvec([0, 0, 1.0] * (-path_yaw[:, None]))
    rot = Rotation.from_rotvec(clip.pose().reshape(-1, 3)).as_quat().reshape(clip.frames, 24, 4)
    rot[:, 0] = (unturn * Rotation.from_rotvec(clip.global_orient)).as_quat()
    # feet about the pelvis in the path frame (joints from the yaw-free root and the body pose)
    R = torch.as_tensor(Rotation.from_quat(rot.reshape(-1, 4)).as_matrix())
    with torch.no_grad():
        posed = posed_joints(R.reshape(1, clip.frames, 24, 3, 3), torch.as_tensor(rest_joints, dtype=torch.float64)[None],
                             torch.as_tensor(PARENTS))[0].numpy()
    j = posed[:, list(FEET)].reshape(clip.frames, -1)
    k = max(1, round(0.1 * clip.fps))
    feet = np.concatenate([j, j - j[np.maximum(np.arange(clip.frames) - k, 0)]], 1)
    upright = bool((posed[:, HEAD, 2] > 0).all())
    return ClipFeatures(clip, rot, sway, travel, speed, clip.transl[:, 2], feet, leg, float(np.median(speed)), upright)


def _path(x: np.ndarray, fps: float) -> np.ndarray:
    """The smooth path under T x ... samples: a quadratic fitted over each stride-long window
    (Savitzky-Golay), which follows a start, a stop or a turn (a low-pass filter lags them, and
    the lag showed as sway of up to 0.4 m) and leaves the within-stride sway out."""
    n = min(len(x), int(_PATH_WINDOW_S * fps)) // 2 * 2 + 1
    if n > len(x):
        n -= 2
    return savgol_filter(x, n, 2, axis=0, mode="interp") if n > 3 else np.repeat(x.mean(0, keepdims=True), len(x), 0)


def select_clips(clips: list[MotionClip], sport: str) -> list[MotionClip]:
    """Clips usable for play: locomotion-like tags, minus the other sport's specialities."""
    other = "basketball" if sport == "football" else "soccer_kick"
    keep = [c for c in clips if set(c.tags) & LOCOMOTION_TAGS and other not in c.tags and "acrobatic" not in c.tags]
    return keep or clips


def animate(traj: Trajectories, feats: list[ClipFeatures], betas: np.ndarray, legs: np.ndarray, seed: int) -> BodyMotion:
    """Body motion for every player of `traj` (legs: P standing pelvis heights), from the upright
    clips of feats (all of them if none is)."""
    rng = np.random.default_rng(seed)
    feats = [f for f in feats if f.upright] or feats
    P, S = traj.position.shape[:2]
    dt = float(traj.times[1] - traj.times[0]) if S > 1 else 0.02
    vel = traj.velocity
    speed = np.linalg.norm(vel, axis=-1)
    direction = np.arctan2(vel[..., 1], vel[..., 0])
    speeds = np.array([f.median_speed for f in feats])
    out_q = np.zeros((P, S, 24, 4))
    out_xyz = np.zeros((P, S, 3))
    out_yaw = np.zeros((P, S))
    for p in range(P):
        cur, phase = None, 0.0
        old, old_phase = None, 0.0  # the clip fading out, played on alongside
        blend_left = 0.0
        heading = float(traj.heading[p, 0])
        for s in range(S):
            v = speed[p, s]
            if cur is None:
                cur, phase = _start(feats, v, speeds, rng)
            ended = phase >= feats[cur].last
            if ended or _mismatch(v, feats[cur].speed[int(phase)]):
                # a sprinter faster than any clip can be played keeps his clip until it ends
                nxt = _match(feats, v, speeds, feats[cur].feet[min(int(phase), feats[cur].last)], fit=not ended)
                if nxt is None and ended:  # only clips shorter than _LEFT_S near this speed
                    nxt = _start(feats, v, speeds, rng)
                if nxt is not None:
                    old, old_phase, blend_left = cur, min(phase, feats[cur].last), _BLEND_S
                    cur, phase = nxt
            f = feats[cur]
            q, z, sway, travel = _sample(f, phase)
            if blend_left > 0:
                w = blend_left / _BLEND_S
                q0, z0, sway0, travel0 = _sample(feats[old], old_phase)
                q, z = _slerp(q, q0, w), (1 - w) * z + w * z0 * f.leg / feats[old].leg
                sway, travel = (1 - w) * sway + w * sway0, travel + w * _wrap(travel0 - travel)
                old_phase = min(old_phase + _rate(v, feats[old], old_phase) * dt * feats[old].clip.fps, feats[old].last)
                blend_left -= dt
            target = direction[p, s] - travel if v > _MOVING else traj.heading[p, s]
            heading += float(np.clip(_wrap(target - heading), -_TURN_RATE * dt, _TURN_RATE * dt))
            c, sn = np.cos(heading), np.sin(heading)
            out_q[p, s], out_yaw[p, s] = q, heading
            out_xyz[p, s] = [traj.position[p, s, 0] + c * sway[0] - sn * sway[1],
                             traj.position[p, s, 1] + sn * sway[0] + c * sway[1], z * legs[p] / f.leg]
            phase += _rate(v, f, phase) * dt * f.clip.fps
    root = Rotation.from_rotvec(np.concatenate([np.zeros((P * S, 2)), out_yaw.reshape(-1, 1)], 1))
    go = (root * Rotation.from_quat(out_q[:, :, 0].reshape(-1, 4))).as_rotvec().reshape(P, S, 3)
    bp = Rotation.from_quat(out_q[:, :, 1:].reshape(-1, 4)).as_rotvec().reshape(P, S, 69)
    return BodyMotion(go, bp, out_xyz, betas)


def foot_skate(joints: np.ndarray, dt: float) -> np.ndarray:
    """Horizontal speed (m/s) of the lower toe joint: ... x T x 24 x 3 joints (Z up) -> ... x T.

    In recorded motion the lower foot is nearly always the planted one, so this is near 0 for a
    walk (the CMU clips: about 0.1 m/s) and grows with every foot that slides."""
    feet = joints[..., list(TOES), :]
    v = np.linalg.norm(np.gradient(feet[..., :2], dt, axis=-3), axis=-1)  # ... T x 2
    low = feet[..., 2].argmin(-1)
    return np.take_along_axis(v, low[..., None], -1)[..., 0]


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _mismatch(v: float, clip_v):
    """True where the clip (speed clip_v, a number or an array) can no longer match the player's
    speed v by time-warping."""
    if v < _MOVING:
        return np.asarray(clip_v) > v + 0.4  # a standing player's clip barely travels
    ratio = v / np.maximum(clip_v, 0.3)
    return (ratio < _MIN_RATE * 0.9) | (ratio > _MAX_RATE * 1.1)


def _rate(v: float, f: ClipFeatures, phase: float) -> float:
    """Playback rate of clip f at a frame for a player moving at v: strides cover his ground."""
    clip_v = f.speed[int(phase)]
    return float(np.clip(v / clip_v, _MIN_RATE, _MAX_RATE)) if v > _MOVING and clip_v > 0.3 else 1.0


def _nearest(v: float, speeds: np.ndarray) -> np.ndarray:
    """Clip indices by how near their median speed is to v (relative, so slow speeds count)."""
    return np.argsort(np.abs(np.log((speeds + 0.3) / (v + 0.3))), kind="stable")


def _start(feats: list[ClipFeatures], v: float, speeds: np.ndarray, rng) -> tuple[int, float]:
    """(clip, frame) with nothing to match: a random clip among the few whose speed is closest to
    v, from a random frame of its first half."""
    order = _nearest(v, speeds)
    c = int(rng.choice(order[: min(_CANDIDATES, len(order))]))
    return c, float(rng.integers(0, max(1, len(feats[c].speed) // 2)))


def _match(feats: list[ClipFeatures], v: float, speeds: np.ndarray, pose: np.ndarray, fit: bool = True) -> tuple[int, float] | None:
    """(clip, frame) to go on from a pose (a ClipFeatures.feet row): among the clips nearest in
    speed, the frame with the nearest feet that has _LEFT_S left and, with fit, whose speed v can
    be played at; None if there is no such frame."""
    best, best_cost = None, np.inf
    for c in _nearest(v, speeds)[:_CANDIDATES]:
        f = feats[c]
        n = len(f.speed) - int(_LEFT_S * f.clip.fps)
        if n < 1:
            continue
        ok = ~_mismatch(v, f.speed[:n]) if fit else np.ones(n, bool)
        if not ok.any():
            continue
        cost = np.where(ok, ((f.feet[:n] - pose) ** 2).sum(1), np.inf)
        i = int(cost.argmin())
        if cost[i] < best_cost:
            best, best_cost = (int(c), float(i)), cost[i]
    return best


def _sample(f: ClipFeatures, phase: float) -> tuple[np.ndarray, float, np.ndarray, float]:
    """24 x 4 quaternions, pelvis height, sway (2,) and travel at a fractional frame."""
    i = int(phase)
    j = min(i + 1, f.last)
    w = phase - i
    travel = f.travel[i] + w * _wrap(f.travel[j] - f.travel[i])
    return (_slerp(f.local_rot[i], f.local_rot[j], w), (1 - w) * f.pelvis_z[i] + w * f.pelvis_z[j],
            (1 - w) * f.sway[i] + w * f.sway[j], travel)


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
