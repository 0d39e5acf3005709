"""Draw a clip's posed body mesh at a few frames (matplotlib, no display needed)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from sportcap.atomic import atomic_path
from sportcap.body.model import BodyModel
from sportcap.motion.library import MotionClip


def posed_mesh(model: BodyModel, clip: MotionClip, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices len(frames) x V x 3 and joints len(frames) x 24 x 3 in the clip's world frame."""
    with torch.no_grad():
        out = model(
            torch.as_tensor(clip.global_orient[frames], dtype=torch.float32),
            torch.as_tensor(clip.body_pose[frames], dtype=torch.float32),
            torch.as_tensor(clip.betas, dtype=torch.float32)[None].expand(len(frames), -1),
            torch.as_tensor(clip.transl[frames], dtype=torch.float32),
        )
    return out.vertices.numpy(), out.joints.numpy()


def render(model: BodyModel, clip: MotionClip, out: str | os.PathLike, n_frames: int = 5) -> Path:
    """Write a PNG with `n_frames` evenly spaced poses side by side (front and top rows)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    frames = np.linspace(0, clip.frames - 1, n_frames).round().astype(int)
    verts, _ = posed_mesh(model, clip, frames)
    faces = model.faces.numpy()
    light = np.array([0.3, -0.6, 0.75])
    light /= np.linalg.norm(light)
    fig = plt.figure(figsize=(2.6 * n_frames, 3.6))
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.88, wspace=0)
    for i, (f, v) in enumerate(zip(frames, verts)):
        ax = fig.add_subplot(1, n_frames, i + 1, projection="3d")
        tri = v[faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
        shade = 0.35 + 0.65 * np.clip(n @ light, 0, 1)
        color = np.stack([0.85 * shade, 0.62 * shade, 0.48 * shade], axis=1)
        ax.add_collection3d(Poly3DCollection(tri, facecolors=color, edgecolors="none"))
        c = v.mean(0)
        ax.set_xlim(c[0] - 0.8, c[0] + 0.8)
        ax.set_ylim(c[1] - 0.8, c[1] + 0.8)
        ax.set_zlim(0, 1.6 * max(1.0, float(v[:, 2].max()) / 1.6))
        ax.set_box_aspect((1, 1, 1), zoom=1.25)
        ax.view_init(elev=12, azim=-60)
        ax.set_title(f"frame {f} ({f / clip.fps:.2f} s)", fontsize=9)
        ax.set_xticks([]), ax.set_yticks([]), ax.set_zticks([])
    fig.suptitle(f"{clip.name}  trial {clip.trial}  [{', '.join(clip.tags)}]  {clip.family}  err {clip.retarget_error_mm:.1f} mm", fontsize=10)
    out = Path(out)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=80)
    plt.close(fig)
    return out
