import torch

from sportcap.body.lbs import batch_rodrigues, rotation_angle_deg
from sportcap.body.swing_twist import (
    FLAG_ANTIPARALLEL,
    FLAG_BONE_DEGENERATE,
    FLAG_TWIST_UNDETERMINED,
    FLAG_UNOBSERVED,
    SolverLayout,
    rotation_between,
    solve_pose,
    swing_twist,
)


def _solve(body64, go, bp, be, tr, iterations=3):
    s = body64.data.sparkle
    out, rest = body64(go, bp, be, tr), body64(betas=be)
    av = s.anchor_vertices
    return solve_pose(
        out.joints, out.vertices[:, av], rest.joints, rest.vertices[:, av], SolverLayout.build(s.anchor_joints),
        torch.as_tensor(body64.data.weights[av]), iterations=iterations,
    )


def test_random_poses_rebuilt_from_exact_joints_and_anchors(body64):
    g = torch.Generator().manual_seed(0)
    B = 64
    go = torch.randn(B, 3, generator=g, dtype=torch.float64)
    bp = torch.randn(B, 69, generator=g, dtype=torch.float64) * 0.4
    be = torch.randn(B, 10, generator=g, dtype=torch.float64)
    tr = torch.randn(B, 3, generator=g, dtype=torch.float64) * 10
    go2, bp2, tr2, flags = _solve(body64, go, bp, be, tr)
    err = rotation_angle_deg(torch.cat([go, bp], 1), torch.cat([go2, bp2], 1))
    assert err.mean() < 0.5, err.mean()
    assert torch.allclose(tr2, tr, atol=1e-9)
    assert (flags == 0).all()
    # the plain one-pass swing-twist is worse on soft-skin anchors: the unblending is doing work
    _, bp1, _, _ = _solve(body64, go, bp, be, tr, iterations=1)
    assert rotation_angle_deg(bp, bp1).mean() > 2 * rotation_angle_deg(bp, bp2).mean()


def test_rotation_between_degenerate_cases_are_finite_and_flagged():
    v = torch.tensor([[1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0], [0.0, 0, 0], [0.0, 1, 0]], dtype=torch.float64)
    w = torch.tensor([[2.0, 0, 0], [-1.0, 0, 0], [0.0, 0, 0], [1.0, 0, 0], [0.0, 0, 3.0]], dtype=torch.float64)
    R, flags = rotation_between(v, w)
    assert torch.isfinite(R).all()
    assert torch.allclose(R[0], torch.eye(3, dtype=torch.float64))  # aligned: identity, no flag
    assert flags[0] == 0
    assert flags[1] == FLAG_ANTIPARALLEL and torch.allclose(R[1] @ v[1], -v[1], atol=1e-12)
    assert torch.allclose(R[1].T @ R[1], torch.eye(3, dtype=torch.float64), atol=1e-12)
    assert flags[2] == FLAG_BONE_DEGENERATE and flags[3] == FLAG_BONE_DEGENERATE
    assert torch.allclose(R[4] @ v[4], w[4] / 3, atol=1e-12)


def test_twist_with_reference_on_the_bone_axis_is_flagged():
    bone = torch.tensor([[0.0, 1.0, 0.0]], dtype=torch.float64)
    refs = torch.tensor([[[0.0, 0.5, 0.0]]], dtype=torch.float64)  # on the axis: twist unobservable
    R, flags = swing_twist(bone, refs, bone * 2, refs, torch.ones(1, 1, dtype=torch.bool))
    assert torch.isfinite(R).all() and flags[0] == FLAG_TWIST_UNDETERMINED
    assert torch.allclose(R[0], torch.eye(3, dtype=torch.float64))


def test_twist_sign_is_recovered():
    """The paper's arctan2(|a x b|, a.b) loses the sign; a negative twist must come back negative."""
    bone = torch.tensor([[0.0, 0.0, 1.0]], dtype=torch.float64)
    ref = torch.tensor([[[1.0, 0.0, 0.0]]], dtype=torch.float64)
    for angle in (0.7, -0.7):
        Rz = batch_rodrigues(torch.tensor([[0.0, 0.0, angle]], dtype=torch.float64))
        R, _ = swing_twist(bone, ref, bone, (Rz[0] @ ref[0, 0])[None, None], torch.ones(1, 1, dtype=torch.bool))
        assert torch.allclose(R, Rz, atol=1e-12)


def test_degenerate_body_input_stays_finite(body64):
    s = body64.data.sparkle
    layout = SolverLayout.build(s.anchor_joints)
    rest = body64(betas=torch.zeros(1, 10, dtype=torch.float64))
    rj, ra = rest.joints, rest.vertices[:, s.anchor_vertices]
    reversed_arm = rj.clone()
    reversed_arm[:, 18] = 2 * rj[:, 16] - rj[:, 18]  # left upper arm pointing exactly backwards
    cases = {
        "all points at one spot": (torch.zeros_like(rj), torch.zeros_like(ra), FLAG_BONE_DEGENERATE),
        "anchors on the joints": (rj.clone(), rj[:, s.anchor_joints].clone(), FLAG_TWIST_UNDETERMINED),
        "arm reversed": (reversed_arm, ra, FLAG_ANTIPARALLEL),
        "NaN-free on huge coordinates": (rj + 1e6, ra + 1e6, 0),
    }
    for name, (j, a, flag) in cases.items():
        go, bp, tr, flags = solve_pose(j, a, rj, ra, layout, torch.as_tensor(body64.data.weights[s.anchor_vertices]))
        assert torch.isfinite(go).all() and torch.isfinite(bp).all() and torch.isfinite(tr).all(), name
        if flag:
            assert ((flags & flag) != 0).any(), name


def test_leaf_joint_without_anchors_follows_parent(body64):
    s = body64.data.sparkle
    keep = s.anchor_joints != 15  # drop the head's anchors
    layout = SolverLayout.build(s.anchor_joints[keep])
    bp = torch.zeros(1, 69, dtype=torch.float64)
    bp[0, 3 * 11 : 3 * 12] = torch.tensor([0.3, 0.0, 0.0])  # neck bend
    be = torch.zeros(1, 10, dtype=torch.float64)
    out, rest = body64(body_pose=bp, betas=be), body64(betas=be)
    av = s.anchor_vertices[keep]
    _, bp2, _, flags = solve_pose(out.joints, out.vertices[:, av], rest.joints, rest.vertices[:, av], layout)
    assert flags[0, 15] == FLAG_UNOBSERVED
    assert torch.allclose(bp2[0, 3 * 14 : 3 * 15], torch.zeros(3, dtype=torch.float64), atol=1e-9)
