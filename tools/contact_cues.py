"""Which body cues could tell two players apart across a contact: an upper bound from the truth.

For every spell in which two players' pelvises are closer than --contact-m (and for at least a
frame), each cue is measured over --window-s before the spell starts and after it ends, from the
simulator's ground truth (gt.npz: exact joints). A cue decides the spell right when keeping the
identities fits it better than exchanging them (the sum of the two before-after differences is
smaller), wrong when exchanging fits better, undecided when both fit alike (within TIE: for a
one-number cue the two sums are often equal, whose difference is then rounding), and the printed
shares are of all spells. Truth is the best any estimate of these cues can do: Sparkle's
bodies are noisier (tools/body_cue_spread.py for the bone lengths).

    python tools/contact_cues.py out/bench/basketball-10p-60s-seed50{0,1,2}/gt.npz

Cues: stature (head height), heading (the direction the hips
face), gait phase (the fore-aft split of the ankles along the heading, over the player's leg
length) and the ground-plane velocity (the motion cue).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

PELVIS, L_HIP, R_HIP, L_ANKLE, R_ANKLE, HEAD = 0, 1, 2, 7, 8, 15
TIE = 1e-9  # keep - swap costs closer to 0 than this decide nothing


def heading(joints: np.ndarray) -> np.ndarray:
    """(..., 24, 3) joints -> (...,) the angle (rad) of the direction the hips face on the ground:
    the left-to-right hip line turned a quarter turn."""
    h = joints[..., L_HIP, :2] - joints[..., R_HIP, :2]
    return np.arctan2(-h[..., 0], h[..., 1])


def cues(joints: np.ndarray, fps: float) -> dict[str, np.ndarray]:
    """Per cue, (P, T, C) values from (P, T, 24, 3) joints; angles as (cos, sin)."""
    yaw = heading(joints)
    face = np.stack([np.cos(yaw), np.sin(yaw)], -1)
    split = joints[..., L_ANKLE, :2] - joints[..., R_ANKLE, :2]
    leg = np.linalg.norm(joints[..., L_HIP, :] - joints[..., L_ANKLE, :], axis=-1)
    vel = np.gradient(joints[..., PELVIS, :2], 1.0 / fps, axis=1)
    return {
        "stature": joints[..., HEAD, 2:3],
        "heading": face,
        "gait phase": ((split * face).sum(-1) / np.maximum(leg, 1e-6))[..., None],
        "velocity": vel,
    }


def spells(xy: np.ndarray, contact_m: float) -> list[tuple[int, int, int, int]]:
    """(a, b, first frame, last frame) of every spell of (P, T, 2) pelvises closer than contact_m."""
    out = []
    p = len(xy)
    for a in range(p):
        for b in range(a + 1, p):
            near = np.linalg.norm(xy[a] - xy[b], axis=-1) < contact_m
            edges = np.flatnonzero(np.diff(np.concatenate([[0], near.astype(np.int8), [0]])))
            out += [(a, b, int(s), int(e) - 1) for s, e in zip(edges[::2], edges[1::2])]
    return out


def decide(values: np.ndarray, a: int, b: int, t0: int, t1: int, w: int) -> float | None:
    """keep - swap cost of one spell for one cue's (P, T, C) values: the cue's window medians
    before t0 and after t1; None when a window is cut by the log."""
    if t0 - w < 0 or t1 + 1 + w > values.shape[1]:
        return None
    before = np.median(values[[a, b], t0 - w:t0], axis=1)
    after = np.median(values[[a, b], t1 + 1:t1 + 1 + w], axis=1)
    keep = np.linalg.norm(before - after, axis=-1).sum()
    swap = np.linalg.norm(before - after[::-1], axis=-1).sum()
    return float(keep - swap)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("gt", type=Path, nargs="+", help="simulated sessions' gt.npz")
    ap.add_argument("--contact-m", type=float, default=0.6, help="pelvises closer than this are in contact")
    ap.add_argument("--window-s", type=float, default=1.0, help="the window each side of a spell")
    a = ap.parse_args(argv)
    tally: dict[str, list[float]] = {}
    n = 0
    for path in a.gt:
        g = np.load(path)
        joints, fps = g["joints"].astype(np.float64), float(g["fps"])
        w = max(1, round(a.window_s * fps))
        values = cues(joints, fps)
        for s in spells(joints[:, :, PELVIS, :2], a.contact_m):
            costs = {name: decide(v, *s, w) for name, v in values.items()}
            if any(c is None for c in costs.values()):
                continue
            n += 1
            for name, c in costs.items():
                tally.setdefault(name, []).append(c)
    print(f"{n} spells of contact (pelvises within {a.contact_m:g} m) in {len(a.gt)} sessions, "
          f"windows of {a.window_s:g} s each side")
    print(f"{'cue':12s} {'right':>7s} {'wrong':>7s}   (share of spells whose keep-swap cost is below / above 0;"
          " the rest are ties)")
    for name, c in tally.items():
        c = np.asarray(c)
        print(f"{name:12s} {np.mean(c < -TIE):7.3f} {np.mean(c > TIE):7.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
