"""Temporal consistency after the network: the kinematic step of LiveHPS++ in closed form.

Over one window of a person's joints, find positions that stay close to the confident joints and
accelerate little (a quadratic problem: per joint and axis a T x T banded system, solved exactly),
then put every bone back to one length for the whole window (the confidence-weighted median of
its lengths): from the pelvis outwards, each joint moves to the nearest point at that distance from
its already placed parent. Joints
the network could not see (confidence near 0) follow from their neighbours in time.

`seam_smoother` is the same kind of problem on the emitted bodies, across the seam between two
windows (sportcap.sparkle.smooth): the pipeline's default runs each frame through one window only.

Shapes: ... = any leading batch (people), T = window frames, J = 24 joints, 23 bones.
"""

from __future__ import annotations

import numpy as np

from sportcap.body.skeleton import NUM_JOINTS, PARENTS

_CHILDREN = np.arange(1, NUM_JOINTS)  # bone b joins PARENTS[b + 1] to joint b + 1 (parents come first)


def bone_lengths(joints: np.ndarray, confidence: np.ndarray, min_weight: float = 0.05) -> np.ndarray:
    """Confidence-weighted median length of each bone over the window.

    joints ... x T x 24 x 3, confidence ... x T x 24 -> ... x 23. A bone's weight in a frame is the
    lower confidence of its two joints (at least min_weight, so an unseen window still has lengths).
    """
    parent = PARENTS[_CHILDREN]
    length = np.linalg.norm(joints[..., _CHILDREN, :] - joints[..., parent, :], axis=-1)  # ... T x 23
    w = np.maximum(np.minimum(confidence[..., _CHILDREN], confidence[..., parent]), min_weight)
    order = np.argsort(length, axis=-2)
    length, w = np.take_along_axis(length, order, -2), np.take_along_axis(w, order, -2)
    cum = np.cumsum(w, axis=-2)
    first = (cum >= cum[..., -1:, :] / 2).argmax(axis=-2)  # ... x 23
    return np.take_along_axis(length, first[..., None, :], -2)[..., 0, :]


def smooth(joints: np.ndarray, confidence: np.ndarray, accel_weight: float = 0.5, min_weight: float = 0.05) -> np.ndarray:
    """Temporally consistent joints: ... x T x 24 x 3 (venue frame, metres), confidence ... x T x 24.

    Minimises sum_t w_tj |x_tj - y_tj|^2 + accel_weight * sum_t |x_(t+1)j - 2 x_tj + x_(t-1)j|^2
    (w = confidence, at least min_weight; acceleration in metres per frame squared) exactly, then
    fixes each bone to its weighted median length along the smoothed bone's direction. Returns
    float64 ... x T x 24 x 3 whose 23 bone lengths are the same in every frame.
    """
    y = np.asarray(joints, np.float64)
    T = y.shape[-3]
    w = np.maximum(np.nan_to_num(np.asarray(confidence, np.float64), nan=0.0), min_weight)  # ... T x J
    lengths = bone_lengths(y, w, min_weight)
    if T >= 3:
        d = second_differences(T)
        wj = np.moveaxis(w, -1, -2)  # ... J x T
        a = accel_weight * (d.T @ d) + wj[..., :, None] * np.eye(T)  # ... J x T x T, positive definite
        rhs = np.moveaxis(y, -3, -2) * wj[..., None]  # ... J x T x 3
        y = np.moveaxis(np.linalg.solve(a, rhs), -2, -3)
    out = y.copy()
    for b, c in enumerate(_CHILDREN):
        p = PARENTS[c]
        v = y[..., c, :] - out[..., p, :]  # to the nearest point of the sphere about the placed parent
        n = np.linalg.norm(v, axis=-1, keepdims=True)
        unit = np.where(n > 1e-9, v / np.maximum(n, 1e-9), [0.0, 0.0, 1.0])
        out[..., c, :] = out[..., p, :] + lengths[..., None, b, None] * unit
    return out


def second_differences(T: int) -> np.ndarray:
    """(T - 2) x T: row t is frame t's, t + 1's and t + 2's second difference, x_t - 2 x_(t+1) + x_(t+2)."""
    d = np.zeros((T - 2, T))
    r = np.arange(T - 2)
    d[r, r], d[r, r + 1], d[r, r + 2] = 1.0, -2.0, 1.0
    return d


def seam_smoother(half: int, weight: float) -> np.ndarray:
    """The linear map that smooths the frames about a seam between two windows, where each frame's
    body came from one window and the two windows' bodies disagree.

    The frames are 2 + 2 half + 2 in a row, the seam in the middle: the two at each end stay as
    they are, and the 2 half between move by c, minimising weight * sum |(y + c)''|^2 + sum |c|^2
    (the second differences over all the frames, in units per frame squared, and the moves), a
    ridge-regularised smoothing spline that meets the fixed ends smoothly. Steady motion (constant
    acceleration) is left as it is: its second differences are equal, and each moved frame's
    column of them sums to 0.
    Returns M, F x F (F = 2 half + 4): smoothed = M @ y along the frame axis (any trailing shape).
    """
    F = 2 * half + 4
    d = second_differences(F)
    moved = d[:, 2:-2]  # the second differences' columns of the frames that move
    c = -np.linalg.solve(weight * moved.T @ moved + np.eye(2 * half), weight * moved.T @ d)  # 2 half x F
    M = np.eye(F)
    M[2:-2] += c
    return M
