"""Retarget source mocap (joint positions and segment rotations) onto the body model.

1. Shape: fit betas so the body's bone lengths match the source's (median over frames), then scale
   the source uniformly by the remaining length ratio ("after scaling for bone length").
2. Pose: the swing-twist solver with the source joints as bones and, as twist references, two
   virtual anchors per joint carried by the source segment's rotation. Bone directions therefore
   match the source exactly; twists (forearms, shins, head, hands, feet) come from the source's
   rotations relative to its reference pose, which is assumed twist-free against our T-pose.
3. A short gradient refinement of the pose on joint positions spreads the bone-length mismatch
   along each chain instead of piling it up at the wrists and feet.
4. Ground: a vertical offset puts the lowest skin point on z = 0 in most frames (the 5th
   percentile of each frame's lowest vertex), which also grounds hip-rooted files.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from sportcap.body.lbs import batch_rigid_transform, batch_rodrigues
from sportcap.body.model import BodyModel
from sportcap.body.skeleton import NUM_JOINTS, PARENTS, children
from sportcap.body.swing_twist import SolverLayout, rotation_between, solve_pose, world_rotations
from sportcap.motion.library import MotionClip, resample
from sportcap.motion.sources import SourceMotion

_VIRTUAL = 0.1  # metres: length of the virtual twist-reference vectors


def fit_shape(model: BodyModel, src: SourceMotion, prior: float = 0.02, steps: int = 200) -> tuple[np.ndarray, float]:
    """Betas (10,) whose bone lengths best match the source's, and the source's scale factor."""
    bones = [(j, int(p)) for j, p in enumerate(PARENTS) if p >= 0 and src.present[j] and src.present[p]]
    child, parent = (np.array(x) for x in zip(*bones))
    src_len = np.median(np.linalg.norm(src.joints[:, child] - src.joints[:, parent], axis=-1), axis=0)
    target = torch.as_tensor(src_len)
    betas = torch.zeros(1, model.num_betas, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([betas], lr=0.05)
    for _ in range(steps):
        J = model.rest_joints(betas)[0]
        length = (J[child] - J[parent]).norm(dim=-1)
        loss = ((length - target) ** 2).mean() + prior * 1e-3 * (betas**2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        with torch.no_grad():
            betas.clamp_(-3.0, 3.0)
    with torch.no_grad():
        J = model.rest_joints(betas)[0]
        length = (J[child] - J[parent]).norm(dim=-1).numpy()
    return betas.detach()[0].numpy(), float(length.sum() / src_len.sum())


def _virtual_frames(rest_joints: np.ndarray) -> np.ndarray:
    """24 x 2 x 3 unit reference directions per joint in the rest frame, perpendicular to its bone."""
    kids = children(PARENTS)
    out = np.zeros((NUM_JOINTS, 2, 3))
    for j in range(NUM_JOINTS):
        c = kids[j][0] if kids[j] else j
        bone = rest_joints[c] - rest_joints[j] if kids[j] else rest_joints[j] - rest_joints[PARENTS[j]]
        bone = bone / np.linalg.norm(bone)
        helper = np.eye(3)[np.argmin(np.abs(bone))]
        e1 = np.cross(bone, helper)
        e1 /= np.linalg.norm(e1)
        out[j] = [e1, np.cross(bone, e1)]
    return out


SPINE = (0, 3, 6, 9, 12)  # pelvis, spine1-3, neck


def harmonise_spine(joints: np.ndarray, rest_joints: np.ndarray) -> np.ndarray:
    """Move spine1-3 to the body's arc-length fractions along the source's pelvis-to-neck spine.

    Rigs split the back at different heights (CMU's lower back is the body's spine1 + 10 cm), so
    mapping joints by name would bend the body's spine to reach points it does not have.
    Args:
        joints: ... x 24 x 3 source joints; rest_joints: 24 x 3 of the body.
    Returns:
        a copy with joints 3, 6, 9 replaced.
    """
    seg = np.linalg.norm(np.diff(rest_joints[list(SPINE)], axis=0), axis=-1)
    target = np.cumsum(seg)[:-1] / seg.sum()  # body fractions of spine1, spine2, spine3
    chain = joints[..., SPINE, :]
    step = np.linalg.norm(np.diff(chain, axis=-2), axis=-1)  # ... x 4
    cum = np.concatenate([np.zeros(step.shape[:-1] + (1,)), np.cumsum(step, -1)], -1)
    cum = cum / np.maximum(cum[..., -1:], 1e-9)
    out = joints.copy()
    for j, f in zip(SPINE[1:4], target):
        k = np.clip((cum < f).sum(-1) - 1, 0, 3)[..., None]  # segment index holding fraction f
        lo, hi = np.take_along_axis(cum, k, -1), np.take_along_axis(cum, k + 1, -1)
        t = ((f - lo) / np.maximum(hi - lo, 1e-9))[..., None]
        a = np.take_along_axis(chain, k[..., None], -2)[..., 0, :]
        b = np.take_along_axis(chain, (k + 1)[..., None], -2)[..., 0, :]
        out[..., j, :] = a + t[..., 0, :] * (b - a)
    return out


def retarget(src: SourceMotion, model: BodyModel, fps: float = 30.0, refine_steps: int = 60) -> MotionClip:
    """A body-model clip that follows `src`, at `fps`, with its mean joint error in mm."""
    model = BodyModel(model.data).double()  # a float64 copy: .double() would change the caller's module
    mean_rest = model.rest_joints(torch.zeros(1, model.num_betas, dtype=torch.float64))[0].numpy()
    src = replace(src, joints=harmonise_spine(src.joints, mean_rest), ref_joints=harmonise_spine(src.ref_joints, mean_rest))
    betas, scale = fit_shape(model, src)
    b = torch.as_tensor(betas)[None]
    rest_j = model.rest_joints(b)[0].numpy()  # 24 x 3, body frame
    joints = src.joints * scale
    ref_joints = src.ref_joints * scale

    # 1. each joint's world rotation in the source's reference pose: facing from the pelvis, then
    #    the smallest turn of our template bone onto the reference bone (no twist between rests)
    kids = children(PARENTS)
    facing = _pelvis_facing(rest_j, ref_joints)
    G_ref = np.zeros((NUM_JOINTS, 3, 3))
    for j in range(NUM_JOINTS):
        c, base = (kids[j][0], j) if kids[j] else (j, int(PARENTS[j]))
        if j == 0:
            G_ref[j] = facing
            continue
        t = facing @ (rest_j[c] - rest_j[base])
        o = ref_joints[c] - ref_joints[base]
        R, _ = rotation_between(torch.as_tensor(t)[None], torch.as_tensor(o)[None])
        G_ref[j] = R[0].numpy() @ facing
    # 2. virtual anchors: two per joint, carried by the source segment's rotation
    E = _virtual_frames(rest_j)  # 24 x 2 x 3
    G_src = src.rotations @ G_ref  # T x 24 x 3 x 3
    anchors = joints[:, :, None] + _VIRTUAL * np.einsum("tjab,jkb->tjka", G_src, E)
    rest_anchors = rest_j[:, None] + _VIRTUAL * E
    T = joints.shape[0]
    layout = SolverLayout.build(np.repeat(np.arange(NUM_JOINTS), 2))
    jt = torch.as_tensor(joints)
    go, bp, tr, _ = solve_pose(
        jt, torch.as_tensor(anchors.reshape(T, -1, 3)),
        torch.as_tensor(rest_j).expand(T, -1, -1), torch.as_tensor(rest_anchors.reshape(-1, 3)).expand(T, -1, -1),
        layout,
    )
    # 3. refine on joint positions (present joints), staying close to the analytic twist
    present = torch.as_tensor(src.present)
    pose = torch.cat([go, bp], 1).clone().requires_grad_(True)
    init = pose.detach().clone()
    tr = tr.clone().requires_grad_(True)
    opt = torch.optim.Adam([pose, tr], lr=0.01)
    bb = b.expand(T, -1)
    for _ in range(refine_steps):
        J = _joints(model, pose, bb, tr)
        loss = ((J - jt)[:, present] ** 2).sum(-1).mean() + 1e-4 * ((pose - init) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        J = _joints(model, pose, bb, tr)
        err = float((J - jt)[:, present].norm(dim=-1).mean() * 1000)
    clip = MotionClip(
        name=src.name, trial=src.name, fps=float(src.fps),
        global_orient=pose.detach()[:, :3].numpy(), body_pose=pose.detach()[:, 3:].numpy(),
        transl=tr.detach().numpy(), betas=betas, source=str(src.path), family=src.family,
        retarget_error_mm=err,
    )
    clip = resample(clip, fps) if abs(src.fps - fps) > 1e-6 else clip
    return ground(clip, model)


def _joints(model: BodyModel, pose: torch.Tensor, betas: torch.Tensor, transl: torch.Tensor) -> torch.Tensor:
    """Posed joints without skinning the mesh (cheap enough to optimise thousands of frames)."""
    rest = model.rest_joints(betas)
    R = batch_rodrigues(pose.reshape(-1, 3)).reshape(pose.shape[0], NUM_JOINTS, 3, 3)
    J, _, _ = batch_rigid_transform(R, rest, model.parents)
    return J + transl[:, None]


def _pelvis_facing(rest_j: np.ndarray, ref_joints: np.ndarray) -> np.ndarray:
    """World rotation of the pelvis in the reference pose, from its hips and spine (3 x 3)."""
    layout = SolverLayout.build(np.zeros(0, dtype=np.int64))
    to = lambda a: torch.as_tensor(a)[None]  # noqa: E731
    G, _ = world_rotations(to(ref_joints), to(ref_joints)[:, :0], to(rest_j), to(rest_j)[:, :0], layout)
    return G[0, 0].numpy()


def ground(clip: MotionClip, model: BodyModel, chunk: int = 256) -> MotionClip:
    """Shift the clip vertically so the feet touch z = 0."""
    lowest = []
    with torch.no_grad():
        for s in range(0, clip.frames, chunk):
            sl = slice(s, s + chunk)
            n = len(clip.transl[sl])
            out = model(
                torch.as_tensor(clip.global_orient[sl]), torch.as_tensor(clip.body_pose[sl]),
                torch.as_tensor(clip.betas)[None].expand(n, -1), torch.as_tensor(clip.transl[sl]),
            )
            lowest.append(out.vertices[..., 2].min(1).values.numpy())
    offset = float(np.percentile(np.concatenate(lowest), 5))
    transl = clip.transl.copy()
    transl[:, 2] -= offset
    return replace(clip, transl=transl)
