"""Pose errors of a model on cached windows (validation during training, the ablation table).

The paper's metrics: J Err and V Err (mm) root-relative ("L") and in the scene frame ("G"), and
Ang Err (degrees, mean geodesic angle of the 24 local joint rotations); and the heading error
(degrees between where the body faces and where it truly faces) with the share of person-frames
more than 90 degrees off (`heading_flip`, %: front and back confused) and what those frames add to
the mean J Err(L) (`j_err_l_flipped`, mm: the mean over all frames of the error of flipped ones).
`per_joint` adds each joint's J Err(L) (`j_err_l_<joint name>`). Windows are normalised
(sparkle.data), so a scene-frame error is an error in window coordinates: the offset is exact.
View-aligned models get their windows view-aligned, as the pipeline feeds them.
Joint and vertex errors here are of the final SMPL body (the rotations and shape posed by the body
model, pelvis at the predicted pelvis), as a user of the SMPL output sees them; `sparkle_j_err_*`
are the network's joints themselves. `mirror` scores the test-time mirror average that
`sportcap process` runs (sparkle.estimate.mirror_average).
"""

from __future__ import annotations

import numpy as np
import torch

from sportcap.body.lbs import heading_error_deg, matrix_to_axis_angle, rotation_angle_deg
from sportcap.body.model import BodyModel
from sportcap.body.skeleton import JOINT_NAMES
from sportcap.sparkle.data import Windows
from sportcap.sparkle.estimate import FLIP_WORLD, mirror_average, with_mirror
from sportcap.sparkle.model import NUM_JOINTS, Sparkle, rotation_targets
from sportcap.sparkle.points import trim


def _posed(body: BodyModel, R: torch.Tensor, betas: torch.Tensor, pelvis: torch.Tensor):
    """R B x T x 24 x 3 x 3, betas B x 10, pelvis B x T x 3 -> joints B T 24 3, vertices B T V 3."""
    B, T = R.shape[:2]
    aa = matrix_to_axis_angle(R.reshape(-1, 3, 3)).reshape(B * T, NUM_JOINTS * 3)
    out = body(aa[:, :3], aa[:, 3:], betas.repeat_interleave(T, 0))
    shift = pelvis.reshape(B * T, 1, 3) - out.joints[:, :1]
    return (out.joints + shift).reshape(B, T, NUM_JOINTS, 3), (out.vertices + shift).reshape(B, T, -1, 3)


def _local_joint_err(j: torch.Tensor, jg: torch.Tensor) -> torch.Tensor:
    """B x T x 24 x 3 joints and ground truth -> B x T x 24 root-relative errors, metres."""
    return ((j - j[:, :, :1]) - (jg - jg[:, :, :1])).norm(dim=-1)


def _errors(j, jg, v, vg) -> dict[str, torch.Tensor]:
    """Per person-frame errors (B x T), metres, of joints / vertices against ground truth."""
    rel = lambda x, root: x - root[:, :, :1]  # noqa: E731
    return {
        "j_err_l": _local_joint_err(j, jg).mean(-1),
        "j_err_g": (j - jg).norm(dim=-1).mean(-1),
        "v_err_l": (rel(v, j) - rel(vg, jg)).norm(dim=-1).mean(-1),
        "v_err_g": (v - vg).norm(dim=-1).mean(-1),
    }


def _forward(model: torch.nn.Module, pts: torch.Tensor, mask: torch.Tensor, ablate: frozenset, mirror: bool) -> dict:
    """The outputs the metrics read (joints, transl, rotations, betas), optionally mirror-averaged."""
    run = (lambda p, m: model(p, m, ablate)) if isinstance(model, Sparkle) else model
    if not mirror:
        return run(pts, mask)
    B, F = len(pts), FLIP_WORLD.to(pts)
    out = run(*with_mirror(pts, mask))
    joints, R = mirror_average(out["joints"], out["rotations"])
    return {"joints": joints, "rotations": R, "transl": (out["transl"][:B] + out["transl"][B:] @ F) / 2,
            "betas": (out["betas"][:B] + out["betas"][B:]) / 2}


@torch.no_grad()
def evaluate(model: torch.nn.Module, windows: Windows, body: BodyModel, ablate: frozenset = frozenset(),
             max_distance_m: float | None = None, batch: int = 16, vertices: bool = True,
             mirror: bool = False, per_joint: bool = False) -> dict[str, float]:
    """Mean errors (mm, degrees) over the windows (optionally those with the person within
    max_distance_m of the first sensor). Deterministic: no augmentation."""
    model.eval()
    idx = np.arange(len(windows))
    if max_distance_m is not None:
        idx = idx[windows.a["distance"] <= max_distance_m]
    sums: dict[str, float] = {}
    n = 0
    for s in range(0, len(idx), batch):
        b = windows.batch(idx[s:s + batch], align=model.cfg.view_align)
        pts, mask = trim(b["points"], b["mask"])
        out = _forward(model, pts, mask, ablate, mirror)
        B, T = mask.shape[:2]
        pose_gt = torch.cat([b["global_orient"], b["body_pose"]], -1)
        pelvis_gt, R_gt = b["joints"][:, :, 0], rotation_targets(b)
        e = {}
        if vertices:
            j, v = _posed(body, out["rotations"], out["betas"], out["transl"])
            _, vg = _posed(body, R_gt, b["betas"], pelvis_gt)
            e = _errors(j, b["joints"], v, vg)
            if per_joint:
                rel = _local_joint_err(j, b["joints"])
                e |= {f"j_err_l_{name}": rel[..., k] for k, name in enumerate(JOINT_NAMES)}
        e["sparkle_j_err_l"] = _local_joint_err(out["joints"], b["joints"]).mean(-1)
        e["sparkle_j_err_g"] = (out["joints"] - b["joints"]).norm(dim=-1).mean(-1)
        aa = matrix_to_axis_angle(out["rotations"].reshape(-1, 3, 3)).reshape(B * T, -1)
        e["ang_err"] = rotation_angle_deg(aa, pose_gt.reshape(B * T, -1)).reshape(B, T, NUM_JOINTS).mean(-1)
        heading = heading_error_deg(out["rotations"][:, :, 0], R_gt[:, :, 0])
        e["heading_err"], e["heading_flip"] = heading, (heading > 90).to(heading.dtype)
        if vertices:
            e["j_err_l_flipped"] = e["j_err_l"] * e["heading_flip"]
        for k, x in e.items():
            sums[k] = sums.get(k, 0.0) + float(x.sum())
        n += B * T
    scale = {k: {"ang_err": 1.0, "heading_err": 1.0, "heading_flip": 100.0}.get(k, 1000.0) for k in sums}
    return {k: sums[k] / max(n, 1) * scale[k] for k in sums} | {"person_frames": n}

