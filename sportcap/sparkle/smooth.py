"""Smoothing of the captured bodies over time, streaming: the seams between network windows.

At the pipeline's default stride (the checkpoint's window) each frame's body comes from one
window, and both sides of the seam between two windows are frames the network saw from one side
only: the bodies jump there. `Smoother` takes the frames as Capture gives them and, about every
`period`-th frame (Capture's windows start at frame 0, so at stride = period these are its
seams), moves the `half` frames on each side by sparkle.temporal.seam_smoother, two frames
beyond them on each side held fixed: per track present in all of them, each rotation (the root's
and the 23 local ones) as the rotation vector from its rotation just before the seam, unwrapped
through 180 degrees (body.lbs.unwrap_rotation_vectors), and transl. The skeletons are posed again
from the smoothed bodies; the network's own skeleton and anchors are left as they were. Where
windows overlap (blended) there is no seam, but the bodies still carry frame-to-frame noise that
the same smoothing takes out (docs/body_fit.md).

A frame leaves once the last span it is in has been smoothed: at most period + half + 2 frames
after it arrived. Memory holds those frames.
"""

from __future__ import annotations

import dataclasses
from collections import deque

import numpy as np
import torch

from sportcap.body.lbs import batch_rodrigues, matrix_to_axis_angle, unwrap_rotation_vectors
from sportcap.body.skeleton import NUM_JOINTS
from sportcap.errors import ConfigError
from sportcap.records import FrameResult
from sportcap.sparkle.capture import body_joints
from sportcap.sparkle.temporal import seam_smoother


class Smoother:
    """`push` each frame Capture returns (in order, every frame once), write what it returns;
    `flush` at the end returns the rest. period: frames between seams (the checkpoint's window);
    weight: seam_smoother's (0: every frame passes as it is); body: the BodyModel the skeletons are
    posed with."""

    def __init__(self, period: int, weight: float, body):
        if period < 1 or weight < 0:
            raise ConfigError(f"smoother: period must be at least 1 and weight not negative, got {period} and {weight}")
        # as many frames each side as leave two fixed ones between one span's moved frames and the next's
        self.half = max(0, (period - 2) // 2) if weight > 0 else 0
        self.period, self._body = period, body
        self._M = torch.from_numpy(seam_smoother(self.half, weight)) if self.half else None  # F x F
        self._frames: deque[FrameResult] = deque()
        self._first = 0  # index of the first frame held
        self._seam = period  # the next seam: between frames seam - 1 and seam

    def push(self, result: FrameResult) -> list[FrameResult]:
        """Add the next frame; returns the frames now final (maybe none)."""
        self._frames.append(result)
        if not self.half:
            return self.flush()
        if self._first + len(self._frames) == self._seam + self.half + 2:  # the span's last frame is here
            self._smooth(self._seam)
            self._seam += self.period
        out = []
        while self._frames and self._first < self._seam - self.half - 2:  # before the next span
            out.append(self._frames.popleft())
            self._first += 1
        return out

    def flush(self) -> list[FrameResult]:
        """The frames still held (the log's last span has no seam after it to wait for)."""
        out = list(self._frames)
        self._first += len(out)
        self._frames.clear()
        return out

    def _smooth(self, seam: int) -> None:
        """Smooth the span [seam - half - 2, seam + half + 2) in place."""
        h = self.half
        lo = seam - h - 2 - self._first
        span = [self._frames[lo + i] for i in range(2 * h + 4)]
        rows = [_rows(f) for f in span]  # per frame {track id: row} of the tracks with bodies
        ids = sorted(set.intersection(*(set(r) for r in rows)))
        if not ids:
            return
        aa = np.stack([[np.concatenate([f.bodies.global_orient[r[t]], f.bodies.body_pose[r[t]]]) for f, r in zip(span, rows)] for t in ids])
        transl = np.stack([[f.bodies.transl[r[t]] for f, r in zip(span, rows)] for t in ids])  # n x F x 3
        n, F = aa.shape[:2]
        R = batch_rodrigues(torch.from_numpy(aa.astype(np.float64)).reshape(-1, 3)).reshape(n, F, NUM_JOINTS, 3, 3)
        ref = R[:, h + 1 : h + 2]  # the last frame before the seam
        y = unwrap_rotation_vectors(matrix_to_axis_angle(ref.transpose(-1, -2) @ R), h + 1)  # n x F x 24 x 3
        y = torch.einsum("gf,nfjc->ngjc", self._M, y)
        aa = matrix_to_axis_angle(ref @ batch_rodrigues(y.reshape(-1, 3)).reshape(R.shape)).reshape(n, F, -1).numpy()
        transl = torch.einsum("gf,nfc->ngc", self._M, torch.from_numpy(transl.astype(np.float64))).numpy()
        moved = range(2, F - 2)  # the two fixed frames at each end stay as they were
        betas = np.stack([[span[i].bodies.betas[rows[i][t]] for i in moved] for t in ids])  # n x 2h x 10
        joints = body_joints(self._body, aa[:, 2:-2, :3].reshape(-1, 3), aa[:, 2:-2, 3:].reshape(-1, 3 * (NUM_JOINTS - 1)),
                             betas.reshape(-1, betas.shape[-1]), transl[:, 2:-2].reshape(-1, 3)).reshape(n, len(moved), NUM_JOINTS, 3)
        for c, i in enumerate(moved):  # one posing call for the span, then each frame's rows
            f, k = span[i], [rows[i][t] for t in ids]
            b = f.bodies
            go, bp, tr, sk = b.global_orient.copy(), b.body_pose.copy(), b.transl.copy(), f.skeletons.copy()
            go[k], bp[k], tr[k], sk[k] = aa[:, i, :3], aa[:, i, 3:], transl[:, i], joints[:, c]
            self._frames[lo + i] = dataclasses.replace(f, skeletons=sk, bodies=dataclasses.replace(b, global_orient=go, body_pose=bp, transl=tr))


def _rows(f: FrameResult) -> dict[int, int]:
    """{track id: row} of the frame's tracks that have a body."""
    ok = np.isfinite(f.bodies.global_orient).all(1) & np.isfinite(f.bodies.body_pose).all(1) & np.isfinite(f.bodies.transl).all(1)
    return {int(t): i for i, t in enumerate(f.track_ids.tolist()) if ok[i]}
