"""Draw one frame of a simulated session: bird's-eye and side view, points coloured by player."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sportcap.atomic import atomic_path
from sportcap.errors import InputError
from sportcap.formats import lidar_mcap


def frame_points(session: Path, frame: int, rate_hz: float = 10.0):
    """Venue-frame points (N x 3) and player labels (N,) of every sensor's sweep in frame `frame`."""
    mcap = session / "session.mcap"
    poses = lidar_mcap.read_poses(mcap)
    period = 1e9 / rate_hz
    pts, lab = [], []
    for f in lidar_mcap.read(mcap):
        k = int(f.stamp_ns // period)
        if k > frame + 1:  # sensors interleave in log time: a sweep later than the next frame ends the frame
            break
        if k != frame:
            continue
        pose = poses[f.sensor]
        pts.append(f.points @ pose.rotation.T + pose.translation)
        lab.append(f.labels[:, 0] if f.labels is not None else np.full(len(f.points), -1))
    if not pts:
        raise InputError(f"{mcap}: no sweep in frame {frame}")
    return np.concatenate(pts), np.concatenate(lab)


def render_frame(session: Path, frame: int, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts, lab = frame_points(session, frame)
    bg = lab < 0
    cmap = plt.get_cmap("tab20")
    colors = cmap((lab % 20) / 19.0)
    fig, (top, side) = plt.subplots(2, 1, figsize=(12, 9), gridspec_kw={"height_ratios": [3, 1]})
    for ax, (a, b) in ((top, (0, 1)), (side, (0, 2))):
        ax.scatter(pts[bg, a], pts[bg, b], s=0.2, c="0.7", linewidths=0)
        ax.scatter(pts[~bg, a], pts[~bg, b], s=1.5, c=colors[~bg], linewidths=0)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    side.set_ylabel("z (m)")
    side.set_ylim(-0.5, 4)
    n_players = len(np.unique(lab[~bg]))
    top.set_title(f"{session.name}: frame {frame}, {len(pts)} points, {(~bg).sum()} on {n_players} players")
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
    return out
