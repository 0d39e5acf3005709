"""Analytic swing-twist pose solver (Sparkle paper, appendix "Rotation Decomposition").

From joints and surface anchors to SMPL rotations with no learned parameters. Every joint's world
rotation G_j is solved independently (all bones at once, batched over people and frames), because
with world-aligned rest frames each bone vector and each anchor rigidly carried by joint j obeys
    x_world - J_j = G_j (x_rest - J_rest_j).
Local rotations follow as R_j = G_parent(j)^T G_j.

Per joint: the swing aligns the template bone (to its first child, or to the first anchor of a leaf
joint) with the observed one; the twist about the observed bone axis aligns the remaining reference
vectors (other children, the joint's anchors) in the plane perpendicular to it. The paper's
arctan2(|a x b|, a . b) loses the sign of the twist; we use the signed sine (a x b) . n and sum over
references, which is the least-squares twist angle.

Degenerate input never yields NaN or infinity: see the FLAG_* bits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from sportcap.body.lbs import matrix_to_axis_angle, skew
from sportcap.body.skeleton import NUM_JOINTS, PARENTS, children

FLAG_BONE_DEGENERATE = 1  # zero-length template or observed bone: swing set to identity
FLAG_ANTIPARALLEL = 2  # bone reversed: swing is a half turn about a chosen perpendicular axis
FLAG_TWIST_UNDETERMINED = 4  # no reference off the bone axis: twist set to zero
FLAG_UNOBSERVED = 8  # leaf joint without anchors: rotation copied from the parent (local identity)

_EPS = 1e-8


def rotation_between(a: torch.Tensor, b: torch.Tensor):
    """Swing: the smallest rotation taking direction a to direction b.

    Args:
        a, b: ... x 3 (any length).
    Returns:
        R ... x 3 x 3 and flags ... (int).
    """
    na, nb = a.norm(dim=-1, keepdim=True), b.norm(dim=-1, keepdim=True)
    degenerate = (na[..., 0] < _EPS) | (nb[..., 0] < _EPS)
    ua = a / na.clamp_min(_EPS)
    ub = b / nb.clamp_min(_EPS)
    axis = torch.cross(ua, ub, dim=-1)
    s = axis.norm(dim=-1, keepdim=True)  # sin(alpha)
    c = (ua * ub).sum(-1, keepdim=True)  # cos(alpha)
    anti = (~degenerate) & (s[..., 0] < 1e-6) & (c[..., 0] < 0)
    # anti-parallel: any axis perpendicular to a works; take a x (the basis vector least along a)
    basis = torch.eye(3, dtype=a.dtype, device=a.device)[ua.abs().argmin(-1)]
    perp = torch.cross(ua, basis, dim=-1)
    perp = perp / perp.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    n = torch.where(anti[..., None], perp, axis / s.clamp_min(_EPS))
    s = torch.where(anti[..., None], torch.zeros_like(s), s)
    c = torch.where(anti[..., None], -torch.ones_like(c), c)
    aligned = s[..., 0] < 1e-12  # parallel (and not anti): identity; n is arbitrary but harmless
    R = rodrigues_sc(n, s, c)
    eye = torch.eye(3, dtype=a.dtype, device=a.device).expand_as(R)
    R = torch.where((degenerate | (aligned & ~anti))[..., None, None], eye, R)
    flags = degenerate.long() * FLAG_BONE_DEGENERATE + anti.long() * FLAG_ANTIPARALLEL
    return R, flags


def rodrigues_sc(n: torch.Tensor, s: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
    """I + sin [n]x + (1 - cos) [n]x^2 for unit axes n (... x 3) and sin, cos (... x 1)."""
    K = skew(n)
    eye = torch.eye(3, dtype=n.dtype, device=n.device).expand_as(K)
    return eye + s[..., None] * K + (1.0 - c)[..., None] * (K @ K)


def twist_about(axis: torch.Tensor, src: torch.Tensor, dst: torch.Tensor, mask: torch.Tensor):
    """Twist: the rotation about `axis` that best aligns reference vectors src to dst.

    Args:
        axis: ... x 3 twist axis (observed bone direction).
        src: ... x K x 3 template references already swung into place.
        dst: ... x K x 3 observed references.
        mask: ... x K bool, which references exist.
    Returns:
        R ... x 3 x 3 and flags ... (int).
    """
    n = axis / axis.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    proj = lambda v: v - (v * n[..., None, :]).sum(-1, keepdim=True) * n[..., None, :]  # noqa: E731
    ps, pd = proj(src), proj(dst)
    w = mask.to(src.dtype)[..., None]
    sin = (torch.cross(ps, pd, dim=-1) * n[..., None, :]).sum(-1, keepdim=True) * w
    cos = (ps * pd).sum(-1, keepdim=True) * w
    S, C = sin.sum(-2), cos.sum(-2)  # ... x 1: sum_k |ps||pd| (sin, cos) of each reference's angle
    r = torch.sqrt(S * S + C * C)
    undetermined = r[..., 0] < 1e-10
    s = torch.where(undetermined[..., None], torch.zeros_like(S), S / r.clamp_min(1e-30))
    c = torch.where(undetermined[..., None], torch.ones_like(C), C / r.clamp_min(1e-30))
    return rodrigues_sc(n, s, c), undetermined.long() * FLAG_TWIST_UNDETERMINED


def swing_twist(t_bone, t_refs, o_bone, o_refs, mask):
    """The paper's D(J_tem, A_tem, J_op, A_op) = R_tw R_sw, batched over any leading dims.

    R_tw (about the observed bone) applied after the swing equals the paper's R_sw R_tw with the
    twist about the template bone: R_sw R_tw(t) = R_tw(R_sw t) R_sw.

    Args:
        t_bone, o_bone: ... x 3 template and observed bone vectors.
        t_refs, o_refs: ... x K x 3 template and observed reference vectors (from the joint).
        mask: ... x K bool.
    Returns:
        R ... x 3 x 3 (maps template vectors to observed ones) and flags ... (int).
    """
    R_sw, f_sw = rotation_between(t_bone, o_bone)
    swung = (R_sw[..., None, :, :] @ t_refs[..., None])[..., 0]
    R_tw, f_tw = twist_about(o_bone, swung, o_refs, mask)
    return R_tw @ R_sw, f_sw | f_tw


def kabsch(src: torch.Tensor, dst: torch.Tensor, mask: torch.Tensor):
    """Least-squares rotation taking vectors src to dst (Kabsch / orthogonal Procrustes).

    Args:
        src, dst: ... x K x 3; mask: ... x K bool.
    Returns:
        R ... x 3 x 3 and flags ... (FLAG_TWIST_UNDETERMINED where the vectors span < 2 dims).
    """
    w = mask.to(src.dtype)[..., None]
    H = (dst * w).transpose(-1, -2) @ src  # ... x 3 x 3
    U, S, Vh = torch.linalg.svd(H)
    d = torch.sign(torch.det(U @ Vh))
    d = torch.where(d == 0, torch.ones_like(d), d)
    D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], -1))
    R = U @ D @ Vh
    weak = S[..., 1] < 1e-10 * S[..., 0].clamp_min(1e-30) + 1e-20
    eye = torch.eye(3, dtype=src.dtype, device=src.device).expand_as(R)
    return torch.where(weak[..., None, None], eye, R), weak.long() * FLAG_TWIST_UNDETERMINED


@dataclass(frozen=True)
class SolverLayout:
    """Which points each joint uses, as indices into cat(joints (24), anchors (K)).

    primary: 24 point index defining the bone (or first anchor for a leaf; -1 if none).
    refs: 24 x R point indices for the twist, padded; ref_mask: 24 x R.
    """

    primary: torch.Tensor
    refs: torch.Tensor
    ref_mask: torch.Tensor
    anchor_joints: torch.Tensor
    branching: torch.Tensor  # 24 bool: joints with two or more children

    @staticmethod
    def build(anchor_joints: np.ndarray) -> SolverLayout:
        kids = children(PARENTS)
        # the spine, not a hip, defines the pelvis bone; the neck defines spine3's
        preferred = {0: 3, 9: 12}
        prim, refs = [], []
        for j in range(NUM_JOINTS):
            own = [NUM_JOINTS + int(k) for k in np.flatnonzero(anchor_joints == j)]
            if kids[j]:
                first = preferred.get(j, kids[j][0])
                prim.append(first)
                refs.append([c for c in kids[j] if c != first] + own)
            else:
                prim.append(own[0] if own else -1)
                refs.append(own[1:])
        width = max(1, max(len(r) for r in refs))
        ref_idx = torch.zeros(NUM_JOINTS, width, dtype=torch.long)
        ref_mask = torch.zeros(NUM_JOINTS, width, dtype=torch.bool)
        for j, r in enumerate(refs):
            ref_idx[j, : len(r)] = torch.as_tensor(r, dtype=torch.long)
            ref_mask[j, : len(r)] = True
        branching = torch.as_tensor([len(k) >= 2 for k in kids])
        return SolverLayout(
            torch.as_tensor(prim, dtype=torch.long), ref_idx, ref_mask, torch.as_tensor(anchor_joints, dtype=torch.long), branching
        )


def solve_pose(joints, anchors, rest_joints, rest_anchors, layout: SolverLayout, anchor_weights=None, iterations: int = 3):
    """SMPL parameters from observed joints and anchors (the solver's geometric initialisation).

    Anchors on soft skin (collar, neck) are not carried rigidly by one joint. Given their skinning
    weights, each pass removes the share of the other joints (at the current estimate) from the
    observed anchor before re-solving, so exact input is rebuilt exactly; still closed-form.

    Args:
        joints: B x 24 x 3 observed joints (world).
        anchors: B x K x 3 observed anchors.
        rest_joints, rest_anchors: B x 24 x 3 and B x K x 3 of the same body in the zero pose.
        layout: from SolverLayout.build(anchor_joints).
        anchor_weights: optional K x 24 skinning weights of the anchor vertices.
        iterations: passes of the unblending (1 = plain swing-twist).
    Returns:
        global_orient B x 3, body_pose B x 69, transl B x 3, flags B x 24 (FLAG_* bits).
    """
    G, flags = world_rotations(joints, anchors, rest_joints, rest_anchors, layout)
    if anchor_weights is not None:
        # the (at most 6) joints that move each anchor: K x 6 indices and weights
        W, idx = anchor_weights.to(joints.dtype).topk(6, dim=1)
        W = W / W.sum(1, keepdim=True)
        own = layout.anchor_joints
        is_own = idx == own[:, None]
        w_own = (W * is_own).sum(1).clamp_min(0.2)  # K
        W_other = W * ~is_own
        offsets = rest_anchors[:, :, None] - rest_joints[:, idx]  # B x K x 6 x 3
        for _ in range(iterations - 1):
            per_joint = (G[:, idx] @ offsets[..., None])[..., 0] + joints[:, idx]  # B x K x 6 x 3
            others = (W_other[None, ..., None] * per_joint).sum(2)
            rigid = (anchors - others) / w_own[None, :, None]
            G, flags = world_rotations(joints, rigid, rest_joints, rest_anchors, layout)
    return _to_smpl(G, joints, rest_joints, flags)


def world_rotations(joints, anchors, rest_joints, rest_anchors, layout: SolverLayout):
    """B x 24 x 3 x 3 world rotations of all joints and their B x 24 flags."""
    parents = torch.as_tensor(PARENTS)
    P = torch.cat([joints, anchors], dim=1)  # B x (24+K) x 3
    P0 = torch.cat([rest_joints, rest_anchors], dim=1)
    has_prim = layout.primary >= 0
    prim = layout.primary.clamp_min(0)
    # 1. Bone and reference vectors from each joint, observed and template: B x 24 (x R) x 3.
    o_bone, t_bone = P[:, prim] - joints, P0[:, prim] - rest_joints
    o_refs = P[:, layout.refs] - joints[:, :, None]
    t_refs = P0[:, layout.refs] - rest_joints[:, :, None]
    mask = layout.ref_mask.expand(joints.shape[0], -1, -1)
    # 2. World rotation of every joint at once: swing-twist along a bone; for the branching joints
    #    (pelvis, spine3) the least-squares fit of all their bones and anchors, so that no single
    #    child bone (whose direction differs most between skeletons) dictates the rotation.
    G, flags = swing_twist(t_bone, t_refs, o_bone, o_refs, mask)
    branch = layout.branching
    if branch.any():
        all_t = torch.cat([t_bone[:, branch, None], t_refs[:, branch]], dim=2)
        all_o = torch.cat([o_bone[:, branch, None], o_refs[:, branch]], dim=2)
        all_m = torch.cat([torch.ones_like(mask[:, branch, :1]), mask[:, branch]], dim=2)
        Gb, fb = kabsch(all_t, all_o, all_m)
        G = G.clone()
        G[:, branch], flags = Gb, flags.clone()
        flags[:, branch] = fb
    # 3. Leaf joints with no anchor follow their parent (their own rotation is unobservable).
    unobserved = ~has_prim
    if unobserved.any():
        G = torch.where(unobserved[None, :, None, None], G[:, parents.clamp_min(0)], G)
        flags = torch.where(unobserved[None], torch.full_like(flags, FLAG_UNOBSERVED), flags)
    return G, flags


def _to_smpl(G, joints, rest_joints, flags):
    """World rotations to SMPL's global_orient, body_pose, transl (and the flags, unchanged)."""
    G_parent = G[:, torch.as_tensor(PARENTS).clamp_min(0)]
    R = G_parent.transpose(-1, -2) @ G
    R = torch.cat([G[:, :1], R[:, 1:]], dim=1)
    aa = matrix_to_axis_angle(R)  # B x 24 x 3
    transl = joints[:, 0] - rest_joints[:, 0]
    return aa[:, 0], aa[:, 1:].reshape(-1, 3 * (NUM_JOINTS - 1)), transl, flags
