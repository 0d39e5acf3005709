import numpy as np
import pytest
import torch

from sportcap.body import asset
from sportcap.body.lbs import batch_rodrigues, matrix_to_axis_angle, right_jacobian
from sportcap.body.skeleton import PARENTS


def test_asset_shapes_and_provenance(body):
    d = body.data
    V = d.v_template.shape[0]
    assert d.shapedirs.shape == (V, 3, 10) and d.weights.shape == (V, 24) and d.j_regressor.shape == (24, V)
    assert np.array_equal(d.parents, PARENTS)
    assert d.meta["source"].startswith("anny==0.6.2")
    assert d.meta["regressor_heldout_rms_mm"] < 3.0
    assert d.sparkle is not None and d.sparkle.anchor_vertices.shape == (32,)
    assert d.sparkle.m_j2a.shape == (24, 32)


def test_zero_pose_is_a_t_pose(body):
    J = body().joints[0].numpy()
    # arms horizontal: shoulder, elbow, wrist and hand at the same height, left arm towards +x
    for side in ((16, 18, 20, 22), (17, 19, 21, 23)):
        assert np.ptp(J[list(side), 1]) < 0.02
    assert J[22, 0] > 0.5 and J[23, 0] < -0.5
    assert np.abs(J[0]).max() < 1e-3  # pelvis at the origin


def test_shape_space_covers_adult_heights(body):
    heights = []
    for b0 in (-2.5, 0.0, 2.5):
        betas = torch.zeros(1, 10)
        betas[0, 0] = b0
        v = body(betas=betas).vertices[0, :, 1]
        heights.append(float(v.max() - v.min()))
    assert heights[0] < 1.55 and 1.65 < heights[1] < 1.85 and heights[2] > 2.0


def test_forward_batched_dtypes_and_translation(body, body64):
    g = torch.Generator().manual_seed(1)
    go, bp, be, tr = (torch.randn(4, n, generator=g) * s for n, s in ((3, 0.5), (69, 0.3), (10, 1.0), (3, 2.0)))
    o32 = body(go, bp, be, tr)
    o64 = body64(go.double(), bp.double(), be.double(), tr.double())
    assert o32.vertices.dtype == torch.float32 and o64.vertices.dtype == torch.float64
    assert torch.allclose(o32.vertices.double(), o64.vertices, atol=1e-4)
    single = body64(go[1:2].double(), bp[1:2].double(), be[1:2].double(), tr[1:2].double())
    assert torch.allclose(single.vertices[0], o64.vertices[1], atol=1e-10)
    # world transforms carry the posed joints and rotate rest bone vectors onto posed ones
    assert torch.allclose(o64.transforms[:, :, :3, 3], o64.joints, atol=1e-10)
    rest = body64.rest_joints(be.double())
    bone_rest = rest[:, 4] - rest[:, 1]
    bone_posed = o64.joints[:, 4] - o64.joints[:, 1]
    assert torch.allclose((o64.transforms[:, 1, :3, :3] @ bone_rest[..., None])[..., 0], bone_posed, atol=1e-10)


def test_posed_joints_are_the_forward_joints(body64):
    g = torch.Generator().manual_seed(3)
    B, T = 2, 3
    go, bp = torch.randn(B, T, 3, generator=g, dtype=torch.float64) * 0.5, torch.randn(B, T, 69, generator=g, dtype=torch.float64) * 0.3
    betas, pelvis = torch.randn(B, 10, generator=g, dtype=torch.float64), torch.randn(B, T, 3, generator=g, dtype=torch.float64)
    J = body64.posed_joints(go, bp, betas, pelvis)
    assert J.shape == (B, T, 24, 3) and J.dtype == torch.float64
    ref = body64(go.reshape(-1, 3), bp.reshape(-1, 69), betas.repeat_interleave(T, 0)).joints.reshape(B, T, 24, 3)
    torch.testing.assert_close(J, ref - ref[:, :, :1] + pelvis[:, :, None])


def test_forward_is_differentiable(body64):
    pose = (torch.randn(2, 69, dtype=torch.float64) * 0.2).requires_grad_(True)
    betas = torch.randn(2, 10, dtype=torch.float64).requires_grad_(True)
    body64(body_pose=pose, betas=betas).vertices.square().sum().backward()
    assert torch.isfinite(pose.grad).all() and pose.grad.abs().sum() > 0 and betas.grad.abs().sum() > 0


def test_skinning_is_rigid_for_bone_local_vertices(body64):
    """A vertex fully weighted to a joint moves exactly with that joint's transform."""
    d = body64.data
    v = int(np.flatnonzero(d.weights[:, 18] > 0.999)[0])
    pose = torch.zeros(1, 69, dtype=torch.float64)
    pose[0, 3 * 17 : 3 * 18] = torch.tensor([0.0, 1.2, 0.0])  # bend the left elbow
    out = body64(body_pose=pose)
    rest_v = body64.v_template[v]
    rest_j = body64.rest_joints(torch.zeros(1, 10, dtype=torch.float64))[0, 18]
    T = out.transforms[0, 18]
    assert torch.allclose(T[:3, :3] @ (rest_v - rest_j) + T[:3, 3], out.vertices[0, v], atol=1e-10)


def test_rodrigues_and_axis_angle_round_trip():
    g = torch.Generator().manual_seed(2)
    aa = torch.randn(500, 3, generator=g, dtype=torch.float64)
    aa = aa / aa.norm(dim=1, keepdim=True) * torch.rand(500, 1, generator=g, dtype=torch.float64) * (np.pi - 1e-3)
    aa = torch.cat([aa, torch.zeros(1, 3, dtype=torch.float64), torch.tensor([[np.pi, 0, 0]], dtype=torch.float64)])
    R = batch_rodrigues(aa)
    assert torch.allclose(R.transpose(1, 2) @ R, torch.eye(3, dtype=torch.float64).expand_as(R), atol=1e-12)
    back = matrix_to_axis_angle(R)
    assert torch.allclose(batch_rodrigues(back), R, atol=1e-9)
    assert torch.allclose(back[:-1], aa[:-1], atol=1e-8)


def test_right_jacobian_is_the_exponentials_derivative():
    # exp(v + h e_c) = exp(v) exp(h Jr(v) e_c) + O(h^2): the log of exp(v)^T exp(v + h e_c), over h
    g = torch.Generator().manual_seed(3)
    v = torch.randn(200, 3, generator=g, dtype=torch.float64)
    v = torch.cat([v / v.norm(dim=1, keepdim=True) * torch.rand(200, 1, generator=g, dtype=torch.float64) * 2.5,
                   torch.zeros(1, 3, dtype=torch.float64), torch.full((1, 3), 2e-4, dtype=torch.float64)])
    h = 1e-6
    for c in range(3):
        step = torch.zeros(3, dtype=torch.float64)
        step[c] = h
        numeric = matrix_to_axis_angle(batch_rodrigues(v).transpose(1, 2) @ batch_rodrigues(v + step)) / h
        assert torch.allclose(right_jacobian(v)[:, :, c], numeric, atol=1e-5)


def test_asset_round_trip_and_bad_files(tmp_path, body):
    p = tmp_path / "m.npz"
    asset.write(p, body.data)
    again = asset.read(p)
    assert np.allclose(again.v_template, body.data.v_template, atol=1e-6)
    assert np.array_equal(again.sparkle.anchor_vertices, body.data.sparkle.anchor_vertices)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(p.read_bytes()[:1000])
    with pytest.raises(asset.BodyModelError, match="bad.npz"):
        asset.read(bad)
    nan = tmp_path / "nan.npz"
    z = dict(np.load(p))
    z["v_template"][0, 0] = np.nan
    np.savez(nan, **z)
    with pytest.raises(asset.BodyModelError, match="nan.npz.*NaN"):
        asset.read(nan)


def test_body_model_asset_regenerates_from_anny():
    """The committed asset is what tools/build_body_model.py makes (needs the optional anny extra)."""
    pytest.importorskip("anny")
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "tools/build_body_model.py", "--check"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_sparkle_structure_regenerates():
    """Anchors and M_J2A in the asset are what tools/build_sparkle_structure.py computes."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "tools/build_sparkle_structure.py", "--check"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_anchor_picks_are_made_on_signal_not_rounding(body64):
    # Regression: with 64 principal directions the residual was spent after 22 of the 32 picks, the
    # rest fell to rounding noise, and the asset did not regenerate on another CPU.
    from sportcap.body.anchors import select_anchors

    rng = np.random.default_rng(0)
    d = body64.data
    with torch.no_grad():
        out = body64(torch.zeros(200, 3, dtype=torch.float64), torch.as_tensor(rng.normal(0, 0.3, (200, 69))),
                     torch.as_tensor(rng.normal(0, 1, (200, 10))))
    posed = (out.vertices - out.joints[:, :1]).numpy()
    args = (d.v_template, d.j_regressor @ d.v_template, d.weights)
    noise = 1 + 1e-9 * rng.standard_normal(posed.shape)  # far above float64 rounding, far below anything physical
    picks = select_anchors(posed, *args)
    assert picks.explained.min() > 1e-3
    assert np.array_equal(select_anchors(posed * noise, *args).vertices, picks.vertices)
    spent = select_anchors(posed, *args, n_components=64)
    assert spent.explained[-8:].max() < 1e-20  # the old setting: picks made on nothing
