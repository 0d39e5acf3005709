"""`sportcap demo`: run what sportcap can do end to end on built-in data and say what it wrote."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from sportcap.body.lbs import batch_rodrigues
from sportcap.body.model import load_body_model
from sportcap.body.swing_twist import SolverLayout, solve_pose
from sportcap.motion import library
from sportcap.motion.render import render


def run_demo(out: Path) -> int:
    torch.set_num_threads(2)
    t0 = time.time()
    out.mkdir(parents=True, exist_ok=True)
    model = load_body_model()
    clips = library.read()
    print(f"motion library: {len(clips)} clips, {sum(c.duration_s for c in clips) / 60:.1f} min")
    clip = next((c for c in clips if "run_jog" in c.tags), clips[0])
    png = render(model, clip, out / f"{clip.name}.png")
    print(f"rendered {clip.name} ({clip.description or clip.trial}) to {png}")

    # Sparkle's geometric solver on exact joints and anchors of the whole clip
    s = model.data.sparkle
    with torch.no_grad():
        f = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
        betas = f(clip.betas)[None].expand(clip.frames, -1)
        posed = model(f(clip.global_orient), f(clip.body_pose), betas, f(clip.transl))
        rest = model(betas=betas)
        go, bp, tr, flags = solve_pose(
            posed.joints, posed.vertices[:, s.anchor_vertices], rest.joints, rest.vertices[:, s.anchor_vertices],
            SolverLayout.build(s.anchor_joints), f(model.data.weights[s.anchor_vertices]),
        )
        R_true = batch_rodrigues(f(clip.pose()).reshape(-1, 3))
        R_est = batch_rodrigues(torch.cat([go, bp], 1).reshape(-1, 3))
        cos = (((R_true.transpose(1, 2) @ R_est).diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2).clamp(-1, 1)
        err_deg = float(torch.rad2deg(torch.arccos(cos)).mean())
    print(f"swing-twist rebuilt {clip.frames} frames x 24 joints from joints + 32 anchors: mean error {err_deg:.3f} deg")

    summary = {
        "clip": clip.summary(), "render": str(png), "swing_twist_mean_error_deg": err_deg,
        "library_clips": len(clips), "seconds": round(time.time() - t0, 2),
    }
    path = out / "summary.json"
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(summary, indent=1))
    os.replace(tmp, path)
    print(f"wrote {png} and {path} in {time.time() - t0:.1f} s")
    return 0 if np.isfinite(err_deg) else 1
