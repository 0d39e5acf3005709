"""The test-time fit of solved bodies to their points (sportcap.sparkle.fit)."""

import numpy as np
import pytest
import torch

from sportcap.body.lbs import batch_rodrigues, posed_joints
from sportcap.motion import library
from sportcap.sparkle import fit as F

SENSOR = torch.tensor([20.0, 5.0])


def _pose(body):
    """A real running frame's rotations 1 x 1 x 24 x 3 x 3 and its betas (zero)."""
    c = next(c for c in library.read() if "run_jog" in c.tags)
    aa = torch.as_tensor(np.concatenate([c.global_orient[10], c.body_pose[10]]), dtype=torch.float32).reshape(24, 3)
    return batch_rodrigues(aa)[None, None], torch.zeros(1, 10)


def _scan(body, R, pelvis, n=300, noise=0.01, seed=0):
    """Points on the side of the posed full mesh that faces SENSOR, with range-like noise: 1 x 1 x n x 3."""
    from sportcap.body.lbs import matrix_to_axis_angle

    aa = matrix_to_axis_angle(R.reshape(-1, 3, 3)).reshape(1, 72)
    with torch.no_grad():
        v = body(aa[:, :3], aa[:, 3:]).vertices[0]
    v = v - body.j_template[0] + pelvis.reshape(3)
    normals = F.vertex_normals(v, body.faces)
    view = SENSOR - v[:, :2]
    front = torch.nonzero((normals[:, :2] * view).sum(-1) > 0.2 * view.norm(dim=-1))[:, 0]
    g = torch.Generator().manual_seed(seed)
    pick = front[torch.randperm(len(front), generator=g)[:n]]
    return (v[pick] + noise * torch.randn(len(pick), 3, generator=g))[None, None]


def _joints(body, R, betas, pelvis):
    return posed_joints(R, body.rest_joints(betas), body.parents) + pelvis[:, :, None]


def test_vertex_normals_point_out_of_a_closed_mesh():
    # an octahedron: every vertex normal is the vertex's own direction
    v = torch.tensor([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    faces = torch.tensor([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    assert torch.allclose(F.vertex_normals(v, faces), v, atol=1e-6)


def test_posed_fit_vertices_are_the_body_models(body):
    fb = F.fit_body(body, 512)
    R, betas = _pose(body)
    betas = torch.linspace(-1, 1, 10)[None]
    pelvis = torch.tensor([[[3.0, -2.0, 0.95]]])
    verts, normals = F.pose_vertices(fb, R, betas, pelvis)
    from sportcap.body.lbs import matrix_to_axis_angle

    aa = matrix_to_axis_angle(R.reshape(-1, 3, 3)).reshape(1, 72)
    with torch.no_grad():
        out = body(aa[:, :3], aa[:, 3:], betas)
    full = out.vertices[0] - out.joints[0, 0] + pelvis.reshape(3)
    idx = F.farthest_point_sample(body.v_template[None], torch.ones(1, body.num_vertices, dtype=torch.bool), 512)[0][0]
    assert torch.allclose(verts[0, 0], full[idx], atol=1e-5)
    assert torch.allclose(normals.norm(dim=-1), torch.ones(1, 1, 512), atol=1e-5)


def test_correspondences_skip_vertices_facing_away_from_the_sensor():
    points = torch.tensor([[[[1.0, 0.0, 0.0]]]])  # seen by a sensor on +x
    sensor = torch.tensor([[[[10.0, 0.0]]]])
    verts = torch.tensor([[[[1.0, 0.0, 0.01], [1.0, 0.0, 0.05]]]])  # the nearer one is the back of a thin limb
    normals = torch.tensor([[[[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]]])
    assert F.correspondences(points, sensor, verts, normals).item() == 1
    assert F.correspondences(points, sensor, verts, -normals).item() == 0


def test_correspondences_are_the_nearest_facing_vertices_across_chunks():
    # brute force on more body-frames than one chunk holds; a point no vertex faces takes the nearest
    g = torch.Generator().manual_seed(5)
    B, T, N, K = 5, 8, 7, 30
    points, verts = torch.randn(B, T, N, 3, generator=g), torch.randn(B, T, K, 3, generator=g)
    normals = torch.nn.functional.normalize(torch.randn(B, T, K, 3, generator=g), dim=-1)
    sensor = 10 * torch.randn(B, T, N, 2, generator=g)
    sensor[0, 0, 0] = points[0, 0, 0, :2]  # standing on the point: nothing faces it
    d2 = torch.cdist(points, verts).square()
    back = torch.einsum("btnc,btkc->btnk", sensor - points[..., :2], normals[..., :2]) < 0
    back[0, 0, 0] = True
    assert B * T > F._CHUNK
    assert torch.equal(F.correspondences(points, sensor, verts, normals), torch.where(back, d2 + 1e6, d2).argmin(-1))
    assert torch.equal(F.correspondences(points, None, verts, normals), d2.argmin(-1))


def test_the_prior_matrix_is_the_prior_and_acceleration_terms():
    cfg = F.FitConfig(prior_rad=0.4, prior_m=0.2, accel_weight=3.0)
    g = torch.Generator().manual_seed(6)
    for T, K in ((8, 3), (5, 8), (1, 3)):
        phi = F.temporal_basis(T, K)
        assert torch.allclose(phi.T @ phi, torch.eye(phi.shape[1]), atol=1e-6)
        coef = torch.randn(phi.shape[1] * 75, generator=g, dtype=torch.float64)
        theta = phi.double() @ coef.reshape(-1, 75)  # T x 75
        lam = torch.cat([torch.full((72,), 0.4 ** -2), torch.full((3,), 0.2 ** -2)]).double()
        accel = theta[2:] - 2 * theta[1:-1] + theta[:-2]
        expected = (lam * theta.square()).sum() + 3.0 * (lam * accel.square()).sum()
        assert torch.allclose(coef @ F.prior_matrix(T, phi, cfg).double() @ coef, expected, rtol=1e-5)


def test_the_fit_recovers_a_perturbed_body_from_its_scan(body):
    fb = F.fit_body(body, 1024)
    R, betas = _pose(body)
    pelvis = torch.tensor([[[10.0, 4.0, 0.95]]])
    points = _scan(body, R, pelvis)
    # the start: the left shoulder and right hip 0.35 rad off, the root 0.1, the pelvis 6 cm
    delta = torch.zeros(24, 3)
    delta[16] = torch.tensor([0.0, 0.35, 0.0])
    delta[2] = torch.tensor([0.35, 0.0, 0.0])
    delta[0] = torch.tensor([0.0, 0.0, 0.1])
    R0 = R @ batch_rodrigues(delta)[None, None]
    p0 = pelvis + torch.tensor([0.04, -0.03, 0.03])
    mask = torch.ones(points.shape[:3], dtype=torch.bool)
    sensor = SENSOR.expand(*points.shape[:3], 2)
    cfg = F.FitConfig(iterations=6)
    R1, p1 = F.fit(fb, R0, betas, p0, points, mask, sensor, cfg)
    err = lambda Rx, px: (_joints(body, Rx, betas, px) - _joints(body, R, betas, pelvis)).norm(dim=-1).mean().item()  # noqa: E731
    before, after = err(R0, p0), err(R1, p1)
    assert before > 0.05 and after < 0.4 * before, (before, after)
    # deterministic
    R2, p2 = F.fit(fb, R0, betas, p0, points, mask, sensor, cfg)
    assert torch.equal(R1, R2) and torch.equal(p1, p2)


def test_without_points_the_fit_keeps_the_networks_body(body):
    fb = F.fit_body(body, 256)
    R, betas = _pose(body)
    R = R.expand(2, 4, -1, -1, -1).clone()
    pelvis = torch.zeros(2, 4, 3)
    points = torch.zeros(2, 4, 5, 3)
    mask = torch.zeros(2, 4, 5, dtype=torch.bool)
    R1, p1 = F.fit(fb, R, betas.expand(2, -1), pelvis, points, mask, torch.ones(2, 4, 5, 2), F.FitConfig(iterations=3))
    assert torch.allclose(R1, R, atol=1e-6) and torch.equal(p1, pelvis)


def test_fit_config_refuses_bad_values():
    with pytest.raises(ValueError, match="iterations"):
        F.FitConfig(iterations=-1)
    with pytest.raises(ValueError, match="sigma_m"):
        F.FitConfig(sigma_m=0.0)


def test_bench_fit_runs_and_reports_each_setting(capsys):
    from sportcap.bench import bench_fit

    rows = bench_fit(players=2, window=4, points=(8,), iterations=(2, 3), repeats=1, threads=1, network_points=32)
    assert [(r["points"], r["iterations"]) for r in rows] == [(8, 2), (8, 3)]
    assert all((r["basis"], r["vertices"], r["refresh"]) == (5, 512, 1) for r in rows)  # configs/pipeline/fit.yaml's
    rows = bench_fit(players=2, window=4, points=(8,), iterations=(2,), basis=(3, None), vertices=(256,), refresh=(2,),
                     repeats=1, threads=1, network_points=32)
    assert [(r["vertices"], r["basis"], r["refresh"]) for r in rows] == [(256, 3, 2), (256, 5, 2)]
    assert all(r["ms_batch"] > 0 and r["ms_frame"] == r["ms_batch"] / 2 and r["network_ms_batch"] > 0 for r in rows)
    out = capsys.readouterr().out
    assert "configs/pipeline/fit.yaml" in out and "baseline: the network" in out


def test_normal_equations_are_those_of_the_linearised_residuals():
    # against autograd's Jacobian of the residuals of the linear motion model the docstring states
    g = torch.Generator().manual_seed(4)
    B, N, J, tw = 2, 5, 24, 0.3
    lever = torch.randn(B, N, J, 3, generator=g, dtype=torch.float64)
    axes = batch_rodrigues(torch.randn(B * J, 3, generator=g, dtype=torch.float64)).reshape(B, J, 3, 3)
    e = torch.randn(B, N, 3, generator=g, dtype=torch.float64)
    normal = torch.nn.functional.normalize(torch.randn(B, N, 3, generator=g, dtype=torch.float64), dim=-1)
    w = torch.rand(B, N, generator=g, dtype=torch.float64)

    def residuals(theta):  # B x P -> B x N x 4: the offsets after the step, weighted
        turn = torch.einsum("bjxc,bjc->bjx", axes, theta[:, :3 * J].reshape(B, J, 3))
        moved = torch.linalg.cross(turn[:, None].expand_as(lever), lever, dim=-1).sum(2) + theta[:, None, 3 * J:]
        left = e - moved
        return torch.cat([(left * normal).sum(-1, keepdim=True), tw ** 0.5 * left], -1) * w[..., None].sqrt()

    theta0 = torch.zeros(B, 3 * J + 3, dtype=torch.float64)
    jac = torch.autograd.functional.jacobian(residuals, theta0)  # B x N x 4 x B x P
    jac = torch.stack([jac[b, :, :, b] for b in range(B)]).reshape(B, 4 * N, -1)
    H, grad = F.normal_equations(lever, axes, e, normal, w, tw)
    assert torch.allclose(H, jac.transpose(1, 2) @ jac, atol=1e-10)
    assert torch.allclose(grad, -(jac.transpose(1, 2) @ residuals(theta0).reshape(B, -1, 1))[..., 0], atol=1e-10)
