"""How well the captured bodies tell players apart: per bone, the spread of one track's Sparkle bone
length from frame to frame (or from window to window of W frames' medians) against the spread of
the tracks' medians, and the players' own spread in the ground truth.

    sportcap demo --out D
    python tools/body_cue_spread.py --result D/result --session D/session --windows 1 10 30

A cue tells two players apart in contact when the spread between players is several times the
spread within one (the ratio printed). Frames without a body (NaN) are left out.
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import numpy as np

# SMPL joints: hips 1 2, knees 4 5, ankles 7 8, shoulders 16 17, elbows 18 19, wrists 20 21, pelvis 0, neck 12
BONES = {
    "femur": [(1, 4), (2, 5)],
    "tibia": [(4, 7), (5, 8)],
    "upper arm": [(16, 18), (17, 19)],
    "forearm": [(18, 20), (19, 21)],
    "shoulders": [(16, 17)],
    "spine": [(0, 12)],
}


def bone_lengths(joints: np.ndarray) -> dict[str, np.ndarray]:
    """Per bone, the length (m) averaged over its left and right: joints ... x 24 x 3 -> ...."""
    return {name: np.mean([np.linalg.norm(joints[..., a, :] - joints[..., b, :], axis=-1) for a, b in pairs], axis=0)
            for name, pairs in BONES.items()}


def window_medians(v: np.ndarray, w: int) -> np.ndarray:
    """(K, T // w) medians of consecutive w-frame windows of (K, T) values (NaN ignored)."""
    k, t = v.shape
    n = t // w
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a window with no body is NaN
        return np.nanmedian(v[:, :n * w].reshape(k, n, w), axis=2)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--result", type=Path, required=True, help="a `sportcap process` output folder (bodies.npz)")
    ap.add_argument("--session", type=Path, default=None, help="its simulated session (gt.npz), for the players' spread")
    ap.add_argument("--windows", type=int, nargs="+", default=[1, 10, 30], help="frames per window")
    a = ap.parse_args(argv)
    bodies = np.load(a.result / "bodies.npz")
    lengths = bone_lengths(bodies["sparkle_joints"])
    truth = bone_lengths(np.load(a.session / "gt.npz")["joints"]) if a.session else None
    print(f"{len(bodies['track_ids'])} tracks, {bodies['sparkle_joints'].shape[1]} frames; lengths in mm")
    head = "".join(f"  within/ratio w={w:<3d}" for w in a.windows)
    print(f"{'bone':10s} {'between tracks':>14s}{head}  {'players (truth)':>15s}")
    for name, v in lengths.items():
        with np.errstate(all="ignore"):
            between = float(np.nanstd(np.nanmedian(v, axis=1)))
            cols = ""
            for w in a.windows:
                within = float(np.nanmedian(np.nanstd(window_medians(v, w), axis=1)))
                cols += f"  {within * 1e3:8.1f} / {between / within:5.2f}"
        players = f"{np.std(np.median(truth[name], axis=1)) * 1e3:15.1f}" if truth else ""
        print(f"{name:10s} {between * 1e3:14.1f}{cols}  {players}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
