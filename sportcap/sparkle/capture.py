"""Per-track body capture, streaming: the tracked players' points through Sparkle, frame by frame.

Each frame, `track_points` takes the moving points of every track matched in it (the frame's
`point_track`: its detection's points and the fragments cut off it) and moves each point to the
frame's time along the track's velocity from its own time: the four sensors are not
synchronised, and a frame's points span about 180 ms, in which a sprinter moves 1.6 m.

`Capture` keeps the last T frames (T = the checkpoint's window) and, every S frames (the stride,
T/2 by default), runs the network once on a batch of windows, one per track: window b covers the
frames [bS - L, bS - L + T), L = (T - S) // 2. With `blend` (the default) a frame's body is the
mean of every window it is in, weighted by its place in each (a triangular window, overlap-add's:
the middle frames, which the GRU sees from both sides, count most; rotations by their chordal
mean), and it leaves when its last window has run, at most T frames after it arrived. Without,
a frame's body is that of the window it is most central in (block [bS, bS + S) from window b),
at most T - L frames later. A track's frames without points (before it was born, lost, or past
the log's end) are masked. Optionally the temporal step
(sportcap.sparkle.temporal) smooths each window's joints and fixes its bone lengths, between the
network's Sparkle and its solver, so the SMPL body is solved from the adjusted skeleton; and
optionally the fit (sportcap.sparkle.fit) adjusts each window's solved bodies to the tracks' points.
A frame's `skeletons` are the joints of its SMPL bodies (posed from the emitted pose, shape and
transl, so they agree with the meshes and score better than the network's own skeleton: eval-pose's
skeleton columns), and `bodies.sparkle_joints` the network's skeleton, which the anchors go with.

Memory holds the window's frames and one running shape estimate per track id seen.
"""

from __future__ import annotations

import dataclasses
import functools
from collections import deque
from dataclasses import dataclass

import numpy as np
import torch

from sportcap.body.lbs import matrix_to_axis_angle, nearest_rotation
from sportcap.body.model import load_body_model
from sportcap.body.skeleton import NUM_BETAS, NUM_JOINTS
from sportcap.errors import ConfigError
from sportcap.records import Bodies, FrameResult
from sportcap.sparkle import fit as point_fit
from sportcap.sparkle import temporal
from sportcap.sparkle.estimate import NUM_POINTS, estimate
from sportcap.sparkle.points import farthest_point_sample, gather_points


@dataclass(frozen=True)
class CaptureConfig:
    """window: frames per network window (the checkpoint's meta "window"); stride: frames between
    windows (0: window // 2); max_points: points per track and frame the network gets (farthest
    point sampled beyond); temporal: run the temporal step, with its acceleration weight; mirror:
    average each window's body with its mirror image's (sparkle.estimate.mirror_average); blend:
    a frame's body is the weighted mean of the windows it is in, not its central window's; fit:
    fit each window's bodies to its points (None or 0 iterations: no fit; Capture then needs the
    body); bf16: the network's perception under bfloat16 autocast (sparkle.estimate)."""

    window: int = 8
    stride: int = 0
    max_points: int = NUM_POINTS
    temporal: bool = True
    accel_weight: float = 0.1
    mirror: bool = True
    blend: bool = True
    fit: point_fit.FitConfig | None = None
    bf16: bool = False

    def __post_init__(self):
        if self.window < 1:
            raise ConfigError(f"capture: window must be at least 1, got {self.window}")
        if not 0 <= self.stride <= self.window:
            raise ConfigError(f"capture: stride must be in [0, window = {self.window}], got {self.stride}")
        if self.max_points < 1 or self.accel_weight < 0:
            raise ConfigError("capture: max_points must be positive and accel_weight not negative")

    @property
    def step(self) -> int:
        return self.stride or max(1, self.window // 2)


def track_points(stamp_ns: int, times_ns: np.ndarray, moving_points: np.ndarray, point_track: np.ndarray,
                 tracks, sensor_xy: np.ndarray) -> dict[int, np.ndarray]:
    """Each matched track's points at the frame's time, with where their sensors stand.

    times_ns (M,) int64, moving_points (M, 3) and sensor_xy (M, 2) (the position of the sensor that
    saw each) of the frame's moving points, point_track (M,) the track each belongs to (-1: none;
    FrameResult.point_track); tracks: TrackState-like (track_id, velocity (2,) m/s). Returns {track
    id: (n, 5) float32, venue frame: x, y, z, sensor x, sensor y} for the tracks with points, each
    point moved by velocity x (stamp - its time).
    """
    out = {}
    for t in tracks:
        sel = np.flatnonzero(point_track == t.track_id)
        if sel.size == 0:  # coasting: no detection this frame
            continue
        p = moving_points[sel].astype(np.float64)
        p[:, :2] += ((int(stamp_ns) - times_ns[sel]) * 1e-9)[:, None] * np.asarray(t.velocity, np.float64)[None, :2]
        out[int(t.track_id)] = np.concatenate([p, sensor_xy[sel]], 1).astype(np.float32)
    return out


class Capture:
    """Streams FrameResults through the model: `push` each frame (with `track_points`: rows of x, y,
    z and, which a view-aligned model needs, the sensor's x, y), write what it returns; `flush` at
    the end returns the rest. Results come back in order, each with `skeletons` and `bodies` set
    (NaN rows for tracks the network had no points of). `body`: the body model (BodyModel) the
    skeletons are posed with (default: the built-in one), which the fit needs given."""

    def __init__(self, model: torch.nn.Module, config: CaptureConfig, body=None):
        self.model, self.config = model, config
        self._body = body if body is not None else load_body_model()
        self._fit_body = None  # set when the fit runs
        if config.fit is not None and config.fit.iterations:
            if body is None:
                raise ValueError("capture: the fit step needs the body model")
            self._fit_body = point_fit.fit_body(body, config.fit.vertices)
        # each frame: (result, points, {track id: weighted sums of its windows' bodies})
        self._frames: deque[tuple[FrameResult, dict[int, np.ndarray], dict[int, dict[str, np.ndarray]]]] = deque()
        self._first = 0  # index of the first frame in the buffer
        self._block = 0  # next window to run
        self._betas: dict[int, tuple[np.ndarray, int]] = {}  # track id -> (sum of window betas, windows)
        # triangular weights, highest in the middle; windows overlapping by half sum to 1 (unblended,
        # a frame takes one window and its weight cancels)
        T = config.window
        self._weight = 1 - np.abs(np.arange(T) + 0.5 - T / 2) / (T / 2)
        self.forward_calls = 0

    @property
    def pelvis_dirs(self) -> np.ndarray:
        """3 x 10: the rest pelvis's change per unit of each beta, for bodies.npz's transl."""
        return self.model.pelvis_dirs.double().cpu().numpy()[:, :NUM_BETAS]

    @property
    def _lead(self) -> int:
        return (self.config.window - self.config.step) // 2

    def push(self, result: FrameResult, points: dict[int, np.ndarray]) -> list[FrameResult]:
        """Add the next frame; returns the frames whose windows are now complete (maybe none)."""
        self._frames.append((result, points, {}))
        out = []
        while self._first + len(self._frames) >= self._window_start(self._block) + self.config.window:
            out += self._finish_block()
        return out

    def flush(self) -> list[FrameResult]:
        """The frames still waiting for their windows (run with the missing future masked)."""
        out = []
        while self._done_start(self._block) < self._first + len(self._frames):
            out += self._finish_block()
        return out

    def _window_start(self, block: int) -> int:
        return block * self.config.step - self._lead

    def _done_start(self, block: int) -> int:
        """The first of the `step` frames that window `block` is the last to reach."""
        return self._window_start(block) if self.config.blend else block * self.config.step

    def _finish_block(self) -> list[FrameResult]:
        S, T = self.config.step, self.config.window
        start = self._window_start(self._block)
        frames = [self._frame(i) for i in range(start, start + T)]
        done = [i - start for i in range(self._done_start(self._block), self._done_start(self._block) + S)
                if frames[i - start] is not None]
        takers = [i for i in range(T) if frames[i] is not None] if self.config.blend else done
        ids = sorted({t for i in takers for t in frames[i][0].track_ids.tolist()})
        ids = [t for t in ids if any(f is not None and t in f[1] for f in frames)]
        if ids:
            est = self._run(ids, [f[1] if f is not None else {} for f in frames])
            row = {t: k for k, t in enumerate(ids)}
            for i in takers:
                for tid in frames[i][0].track_ids.tolist():
                    if tid in row:
                        _add(frames[i][2].setdefault(tid, {}), est, row[tid], i, self._weight[i])
        out = [self._emit(frames[i][0], frames[i][2]) for i in done]
        self._block += 1
        while self._frames and self._first < self._window_start(self._block):
            self._frames.popleft()
            self._first += 1
        return out

    def _frame(self, i: int):
        j = i - self._first
        return self._frames[j] if 0 <= j < len(self._frames) else None

    def _run(self, ids: list[int], window: list[dict[int, np.ndarray]]) -> dict[str, np.ndarray]:
        """One forward call for the windows of `ids`: arrays B x T x ... (see BodyEstimate), the
        rotations as matrices and the pelvis as `rest` = transl + betas' part."""
        cfg = self.config
        pts, mask = _pack(ids, window, cfg.max_points)
        smooth = functools.partial(temporal.smooth, accel_weight=cfg.accel_weight) if cfg.temporal else None
        pts = torch.from_numpy(pts)
        on = self.model.pelvis_dirs.device  # the network's device (the fit below runs on the CPU)
        est = estimate(self.model, pts[..., :3].to(on), torch.from_numpy(mask).to(on), smooth=smooth,
                       sensor_xy=pts[..., 3:5].to(on) if pts.shape[-1] >= 5 else None, mirror=cfg.mirror, bf16=cfg.bf16)
        self.forward_calls += 1
        for k, t in enumerate(ids):  # one shape per track: the running mean of its windows' betas
            total, n = self._betas.get(t, (np.zeros(NUM_BETAS), 0))
            self._betas[t] = (total + est.betas[k], n + 1)
        rest = est.transl + est.betas.astype(np.float64)[:, None] @ self.pelvis_dirs.T  # J0 is linear in betas
        R = est.rotations
        if self._fit_body is not None:
            pelvis = torch.from_numpy(est.joints[:, :, 0])
            # fitted with the shape the frames are emitted with (the track's running mean), not this window's
            shape = np.stack([self._shape(t) for t in ids]).astype(np.float32)
            R_fit, p_fit = point_fit.fit(self._fit_body, torch.from_numpy(R), torch.from_numpy(shape), pelvis,
                                         pts[..., :3], torch.from_numpy(mask), pts[..., 3:5] if pts.shape[-1] >= 5 else None, cfg.fit)
            R, rest = R_fit.numpy(), rest + (p_fit - pelvis).double().numpy()
        return {"sparkle_joints": est.joints, "anchors": est.anchors, "R": R, "rest": rest, "joint_confidence": est.joint_confidence}

    def _shape(self, track: int) -> np.ndarray:
        """(NUM_BETAS,) the track's shape: the running mean of its windows' betas."""
        total, n = self._betas[track]
        return total / n

    def _emit(self, result: FrameResult, sums: dict[int, dict[str, np.ndarray]]) -> FrameResult:
        """The frame with its tracks' bodies: the weighted means of their windows' (NaN for none)."""
        K = len(result.track_ids)
        arrays = {k: np.full((K, *s), np.nan, np.float32) for k, s in Bodies.SHAPES.items()}
        joints = np.full((K, NUM_JOINTS, 3), np.nan, np.float32)
        rows = [(i, t, sums[t]) for i, t in enumerate(result.track_ids.tolist()) if t in sums]
        if rows:
            # weighted sums: scale does not move the nearest rotation
            R = nearest_rotation(torch.from_numpy(np.stack([acc["R"] for _, _, acc in rows])))
            aa = matrix_to_axis_angle(R.reshape(-1, 3, 3)).numpy().reshape(len(rows), -1)
            for (i, tid, acc), pose in zip(rows, aa):
                betas = self._shape(tid)
                w = acc["w"]
                for name, value in (("sparkle_joints", acc["sparkle_joints"] / w), ("anchors", acc["anchors"] / w),
                                    ("global_orient", pose[:3]), ("body_pose", pose[3:]), ("betas", betas),
                                    ("transl", acc["rest"] / w - self.pelvis_dirs @ betas),
                                    ("joint_confidence", acc["joint_confidence"] / w)):
                    arrays[name][i] = value
            k = [i for i, _, _ in rows]
            joints[k] = body_joints(self._body, *(arrays[n][k] for n in ("global_orient", "body_pose", "betas", "transl")))
        return dataclasses.replace(result, skeletons=joints, bodies=Bodies(**arrays))


def body_joints(body, global_orient, body_pose, betas, transl) -> np.ndarray:
    """Bodies' joints, posed as a reader of bodies.npz would: n x 3, n x 69, n x 10 and n x 3 ->
    n x 24 x 3, the pelvis at the rest pelvis + transl (body: a BodyModel)."""
    go, bp, b, t = (torch.from_numpy(np.asarray(x)).double() for x in (global_orient, body_pose, betas, transl))
    pelvis = body.rest_joints(b.to(body.j_template.dtype))[:, 0].double() + t
    with torch.no_grad():
        return body.posed_joints(go[:, None], bp[:, None], b, pelvis[:, None])[:, 0].numpy()


def _add(acc: dict[str, np.ndarray], est: dict[str, np.ndarray], k: int, t: int, w: float) -> None:
    """Add w x window row k's frame t to a track's running sums (float64)."""
    for name, value in est.items():
        acc[name] = acc.get(name, 0.0) + w * np.asarray(value[k, t], np.float64)
    acc["w"] = acc.get("w", 0.0) + w


def _pack(ids: list[int], window: list[dict[int, np.ndarray]], max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """B x T x N x C float32 rows (points x, y, z, then any per-point columns; valid first in every
    row, N <= max_points) and B x T x N mask; rows with more than max_points points are farthest
    point sampled on x, y, z (one batched call)."""
    B, T = len(ids), len(window)
    C = next((r.shape[1] for w in window for r in w.values()), 3)
    rows = [[w.get(t, np.zeros((0, C), np.float32)) for w in window] for t in ids]
    counts = np.array([[len(r) for r in row] for row in rows]).reshape(B, T)
    n = max(1, min(int(counts.max(initial=0)), max_points))
    pts = np.zeros((B, T, n, C), np.float32)
    mask = np.zeros((B, T, n), bool)
    big = [(b, t) for b in range(B) for t in range(T) if counts[b, t] > max_points]
    for b in range(B):
        for t in range(T):
            if counts[b, t] <= max_points:
                pts[b, t, : counts[b, t]] = rows[b][t]
                mask[b, t, : counts[b, t]] = True
    if big:
        m = max(counts[b, t] for b, t in big)
        src = np.zeros((len(big), m, C), np.float32)
        valid = np.zeros((len(big), m), bool)
        for i, (b, t) in enumerate(big):
            src[i, : counts[b, t]], valid[i, : counts[b, t]] = rows[b][t], True
        idx, _ = farthest_point_sample(torch.from_numpy(src[..., :3]), torch.from_numpy(valid), max_points)
        picked = gather_points(torch.from_numpy(src), idx).numpy()
        for i, (b, t) in enumerate(big):
            pts[b, t], mask[b, t] = picked[i], True
    return pts, mask
