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
    # picking vertices per frame gives the same rows as posing all of them
    index = torch.tensor([[[5, 0, 511, 5]]])
    v2, n2 = F.pose_vertices(fb, R, betas, pelvis, index)
    assert torch.allclose(v2, verts[:, :, index[0, 0]], atol=1e-6) and torch.allclose(n2, normals[:, :, index[0, 0]], atol=1e-6)


def test_correspondences_skip_vertices_facing_away_from_the_sensor():
    points = torch.tensor([[[[1.0, 0.0, 0.0]]]])  # seen by a sensor on +x
    sensor = torch.tensor([[[[10.0, 0.0]]]])
    verts = torch.tensor([[[[1.0, 0.0, 0.01], [1.0, 0.0, 0.05]]]])  # the nearer one is the back of a thin limb
    normals = torch.tensor([[[[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]]])
    assert F.correspondences(points, sensor, verts, normals).item() == 1
    assert F.correspondences(points, sensor, verts, -normals).item() == 0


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
    cfg = F.FitConfig(steps=60)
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
    R1, p1 = F.fit(fb, R, betas.expand(2, -1), pelvis, points, mask, torch.ones(2, 4, 5, 2), F.FitConfig(steps=10))
    assert torch.allclose(R1, R, atol=1e-6) and torch.equal(p1, pelvis)


def test_fit_config_refuses_bad_values():
    with pytest.raises(ValueError, match="steps"):
        F.FitConfig(steps=-1)
    with pytest.raises(ValueError, match="sigma_m"):
        F.FitConfig(sigma_m=0.0)


def test_bench_fit_runs_and_reports_each_setting(capsys):
    from sportcap.bench import bench_fit

    rows = bench_fit(players=2, window=4, points=(8,), steps=(2, 3), repeats=1, threads=1)
    assert [(r["points"], r["steps"]) for r in rows] == [(8, 2), (8, 3)]
    assert all(r["ms_batch"] > 0 and r["ms_frame"] == r["ms_batch"] / 2 for r in rows)
    assert "configs/pipeline/fit.yaml" in capsys.readouterr().out
