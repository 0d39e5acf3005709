"""Linear blend skinning for SMPL-format body models, as pure torch functions.

Shapes follow the `smplx` convention: B = batch, V = vertices, J = joints, S = shape coefficients.
Everything is differentiable and works in float32 or float64 on any device.
"""

import torch


def batch_rodrigues(rot_vecs: torch.Tensor) -> torch.Tensor:
    """Axis-angle vectors to rotation matrices.

    Args:
        rot_vecs: N x 3 axis-angle (angle = norm).
    Returns:
        N x 3 x 3 rotation matrices.
    """
    angle = rot_vecs.norm(dim=-1, keepdim=True)  # N x 1
    # sin(a)/a and (1-cos a)/a^2 by Taylor series near zero keep gradients finite at the identity.
    small = angle < 1e-4
    safe = torch.where(small, torch.ones_like(angle), angle)
    a2 = angle * angle
    s = torch.where(small, 1.0 - a2 / 6.0, torch.sin(safe) / safe)
    c = torch.where(small, 0.5 - a2 / 24.0, (1.0 - torch.cos(safe)) / (safe * safe))
    K = skew(rot_vecs)
    eye = torch.eye(3, dtype=rot_vecs.dtype, device=rot_vecs.device).expand_as(K)
    return eye + s[..., None] * K + c[..., None] * (K @ K)


def right_jacobian(rot_vecs: torch.Tensor) -> torch.Tensor:
    """The right Jacobian of the rotation exponential: exp(v + e) = exp(v) exp(Jr(v) e) to first
    order in e, Jr(v) = I - (1 - cos a) / a^2 [v]x + (a - sin a) / a^3 [v]x^2.

    Args:
        rot_vecs: N x 3 axis-angle (angle a = norm).
    Returns:
        N x 3 x 3.
    """
    angle = rot_vecs.norm(dim=-1, keepdim=True)
    small = angle < 1e-3
    safe = torch.where(small, torch.ones_like(angle), angle)
    a2 = angle * angle
    c1 = torch.where(small, 0.5 - a2 / 24.0, (1.0 - torch.cos(safe)) / (safe * safe))
    c2 = torch.where(small, 1.0 / 6.0 - a2 / 120.0, (safe - torch.sin(safe)) / (safe * safe * safe))
    K = skew(rot_vecs)
    eye = torch.eye(3, dtype=rot_vecs.dtype, device=rot_vecs.device).expand_as(K)
    return eye - c1[..., None] * K + c2[..., None] * (K @ K)


def skew(v: torch.Tensor) -> torch.Tensor:
    """... x 3 vectors to ... x 3 x 3 cross-product matrices [v]x."""
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(*v.shape, 3)


def rotation_angle_deg(aa_a: torch.Tensor, aa_b: torch.Tensor) -> torch.Tensor:
    """Geodesic angle in degrees between axis-angle rotations.

    Args:
        aa_a, aa_b: ... x 3 (or flattened poses, ... x 3k).
    Returns:
        N angles, one per rotation (N = all leading elements times k).
    """
    R1, R2 = batch_rodrigues(aa_a.reshape(-1, 3)), batch_rodrigues(aa_b.reshape(-1, 3))
    cos = (((R1.transpose(1, 2) @ R2).diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2).clamp(-1, 1)
    return torch.rad2deg(torch.arccos(cos))


def heading_error_deg(R: torch.Tensor, R_gt: torch.Tensor) -> torch.Tensor:
    """... x 3 x 3 root rotations (body frame to scene, z up) -> ... degrees in [0, 180] between the
    directions the bodies face (their z axes) on the ground plane: which way a player looks."""
    f, g = R[..., :2, 2], R_gt[..., :2, 2]
    cross = f[..., 0] * g[..., 1] - f[..., 1] * g[..., 0]
    return torch.rad2deg(torch.atan2(cross, (f * g).sum(-1)).abs())


def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrices to axis-angle, stable at 0 and pi (through a unit quaternion).

    Args:
        R: ... x 3 x 3 rotation matrices.
    Returns:
        ... x 3 axis-angle vectors with angle in [0, pi].
    """
    q = matrix_to_quaternion(R)  # ... x 4 (w, x, y, z), w >= 0
    xyz = q[..., 1:]
    sin_half = xyz.norm(dim=-1, keepdim=True)
    angle = 2.0 * torch.atan2(sin_half, q[..., :1])
    small = sin_half < 1e-8
    # angle / sin(angle/2) -> 2 as the angle -> 0
    scale = torch.where(small, torch.full_like(angle, 2.0), angle / torch.where(small, torch.ones_like(sin_half), sin_half))
    return xyz * scale


def matrix_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrices ... x 3 x 3 to unit quaternions ... x 4 (w, x, y, z) with w >= 0.

    Picks the numerically best of the four Shepperd candidates per matrix.
    """
    m = R
    t0 = 1.0 + m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    t1 = 1.0 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2]
    t2 = 1.0 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2]
    t3 = 1.0 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2]
    cands = torch.stack(
        [
            torch.stack([t0, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
            torch.stack([m[..., 2, 1] - m[..., 1, 2], t1, m[..., 1, 0] + m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0]], -1),
            torch.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] + m[..., 0, 1], t2, m[..., 2, 1] + m[..., 1, 2]], -1),
            torch.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] + m[..., 1, 2], t3], -1),
        ],
        dim=-2,
    )  # ... x 4 candidates x 4
    best = torch.stack([t0, t1, t2, t3], -1).argmax(-1)
    q = torch.gather(cands, -2, best[..., None, None].expand(*best.shape, 1, 4)).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.where(q[..., :1] < 0, -q, q)


def nearest_rotation(M: torch.Tensor) -> torch.Tensor:
    """The rotation nearest M in Frobenius norm: U diag(1, 1, det(U V^T)) V^T from the SVD of M
    (Umeyama), so never a reflection. Of a (weighted) sum of rotations it is their chordal mean.

    Args:
        M: ... x 3 x 3.
    Returns:
        ... x 3 x 3 rotation matrices.
    """
    U, _, Vt = torch.linalg.svd(M)
    d = torch.linalg.det(U @ Vt)
    D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), torch.sign(d)], -1))
    return U @ D @ Vt


def rotation_mean(R_a: torch.Tensor, R_b: torch.Tensor) -> torch.Tensor:
    """The chordal mean of two rotations (nearest_rotation of R_a + R_b).

    Args:
        R_a, R_b: ... x 3 x 3 rotation matrices.
    Returns:
        ... x 3 x 3: exact halfway for two rotations less than 180 degrees apart.
    """
    return nearest_rotation(R_a + R_b)


def unwrap_rotation_vectors(v: torch.Tensor, start: int) -> torch.Tensor:
    """A sequence of rotation vectors made continuous through 180 degrees.

    matrix_to_axis_angle gives angles in [0, pi], so a rotation turning through pi jumps from
    about pi n to about -pi n. Walking outwards from frame `start`, each vector is replaced by the
    other vector of the same rotation, v (1 - 2 pi / |v|), where that is nearer its neighbour
    towards `start` (the same rotations, now without the jump, for smoothing as vectors).

    Args:
        v: B x F x ... x 3 rotation vectors, frames along dim 1.
    Returns:
        B x F x ... x 3.
    """
    out = v.clone()
    order = [(t, t - 1) for t in range(start + 1, v.shape[1])] + [(t, t + 1) for t in range(start - 1, -1, -1)]
    for t, prev in order:
        x = out[:, t]
        angle = x.norm(dim=-1, keepdim=True)
        other = x * (1 - 2 * torch.pi / angle.clamp_min(1e-12))
        nearer = ((other - out[:, prev]).norm(dim=-1, keepdim=True) < (x - out[:, prev]).norm(dim=-1, keepdim=True)) & (angle > 1e-6)
        out[:, t] = torch.where(nearer, other, x)
    return out


def blend_shapes(betas: torch.Tensor, shape_disps: torch.Tensor) -> torch.Tensor:
    """Shape displacements.

    Args:
        betas: B x S shape coefficients.
        shape_disps: V x 3 x S blend shapes.
    Returns:
        B x V x 3 displacements.
    """
    return torch.einsum("bs,vks->bvk", betas, shape_disps)


def batch_rigid_transform(rot_mats: torch.Tensor, joints: torch.Tensor, parents: torch.Tensor):
    """Forward kinematics along the tree.

    Args:
        rot_mats: B x J x 3 x 3 local rotations (relative to the parent, rest frames world-aligned).
        joints: B x J x 3 rest joint positions.
        parents: J parent indices, parents[0] = -1, parent index < child index.
    Returns:
        posed_joints: B x J x 3.
        world: B x J x 4 x 4 world transform of each joint (global rotation, posed position).
        rel: B x J x 4 x 4 skinning transforms mapping rest positions to posed ones.
    """
    B, J = joints.shape[:2]
    # 1. Bone offsets relative to the parent.
    rel_joints = joints.clone()
    rel_joints[:, 1:] = joints[:, 1:] - joints[:, parents[1:]]
    # 2. Chain local transforms root to leaves (parents precede children).
    rots = [rot_mats[:, 0]]
    pos = [joints[:, 0]]
    for j in range(1, J):
        p = int(parents[j])
        rots.append(rots[p] @ rot_mats[:, j])
        pos.append(pos[p] + (rots[p] @ rel_joints[:, j, :, None])[..., 0])
    G = torch.stack(rots, dim=1)  # B x J x 3 x 3
    posed = torch.stack(pos, dim=1)  # B x J x 3
    # 3. World and skinning transforms (skinning removes the rest position first).
    world = _homogeneous(G, posed)
    rel_t = posed - (G @ joints[..., None])[..., 0]
    rel = _homogeneous(G, rel_t)
    return posed, world, rel


def posed_joints(R: torch.Tensor, rest: torch.Tensor, parents: torch.Tensor) -> torch.Tensor:
    """Forward kinematics of local rotations R B x T x J x 3 x 3 on rest joints B x J x 3 (from the
    shape): posed joints B x T x J x 3 about the pelvis."""
    B, T, J = R.shape[:3]
    posed, _, _ = batch_rigid_transform(R.reshape(B * T, J, 3, 3), rest[:, None].expand(-1, T, -1, -1).reshape(B * T, J, 3), parents)
    posed = posed.reshape(B, T, J, 3)
    return posed - posed[:, :, :1]


def _homogeneous(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """... x 3 x 3 and ... x 3 to ... x 4 x 4."""
    top = torch.cat([R, t[..., None]], dim=-1)
    bottom = torch.zeros(*R.shape[:-2], 1, 4, dtype=R.dtype, device=R.device)
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def shape(betas, v_template, shapedirs, j_template, j_shapedirs):
    """Shaped T-pose vertices B x V x 3 and rest joints B x J x 3 (betas: B x S)."""
    return v_template + blend_shapes(betas, shapedirs), j_template + blend_shapes(betas, j_shapedirs)


def pose_shaped(v_shaped, j_rest, pose, parents, weights, posedirs=None):
    """Pose and skin already-shaped bodies.

    Args:
        v_shaped: B x V x 3 and j_rest: B x J x 3 from `shape`.
        pose: B x J x 3 axis-angle (joint 0 is the global orientation).
        parents: J; weights: V x J; posedirs: optional P x (V*3) pose correctives (official SMPL).
    Returns:
        vertices B x V x 3, joints B x J x 3, world B x J x 4 x 4.
    """
    B = pose.shape[0]
    # 1. Local rotations; pose correctives (if the model has them) from (R - I) of the body joints.
    rot_mats = batch_rodrigues(pose.reshape(-1, 3)).reshape(B, -1, 3, 3)
    if posedirs is not None:
        eye = torch.eye(3, dtype=pose.dtype, device=pose.device)
        pose_feature = (rot_mats[:, 1:] - eye).reshape(B, -1)
        v_shaped = v_shaped + (pose_feature @ posedirs).reshape(B, -1, 3)
    # 2. Forward kinematics.
    joints, world, rel = batch_rigid_transform(rot_mats, j_rest, parents)
    # 3. Blend the skinning transforms per vertex and apply them.
    T = (weights @ rel[:, :, :3, :].reshape(B, -1, 12)).reshape(B, -1, 3, 4)
    verts = (T[..., :3] @ v_shaped[..., None])[..., 0] + T[..., 3]
    return verts, joints, world


def lbs(
    betas: torch.Tensor,
    pose: torch.Tensor,
    v_template: torch.Tensor,
    shapedirs: torch.Tensor,
    j_template: torch.Tensor,
    j_shapedirs: torch.Tensor,
    parents: torch.Tensor,
    weights: torch.Tensor,
    posedirs: torch.Tensor | None = None,
):
    """Shape, pose and skin a batch of bodies (`shape` then `pose_shaped`).

    Args:
        betas: B x S.
        pose: B x J x 3 axis-angle (joint 0 is the global orientation).
        v_template: V x 3 mean-shape T-pose vertices.
        shapedirs: V x 3 x S.
        j_template: J x 3 rest joints of the mean shape (J_regressor @ v_template).
        j_shapedirs: J x 3 x S (J_regressor applied to shapedirs: joints are linear in betas).
        parents: J.
        weights: V x J skinning weights.
        posedirs: optional P x (V*3) pose-corrective blend shapes (official SMPL files have them).
    Returns:
        vertices B x V x 3, joints B x J x 3, world B x J x 4 x 4.
    """
    v_shaped, j_rest = shape(betas, v_template, shapedirs, j_template, j_shapedirs)
    return pose_shaped(v_shaped, j_rest, pose, parents, weights, posedirs)
