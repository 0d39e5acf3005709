"""Test-time fit of the solved bodies to the raw points (optional step after the solver).

The paper ends with LiveHPS++'s kinematic optimiser, which fits the Sparkle "from the raw point
cloud data" (appendix, architecture); sportcap.sparkle.temporal does its temporal part on the
joints alone. This is the raw-point part, done on the SMPL body itself: per window, small
rotations added to the network's (root included) and a pelvis offset, found by a few Adam steps on

    sum_points rho(r^2) + |d|^2 / prior_rad^2 + |dp|^2 / prior_m^2 + accel terms over the window,

r the distance from a point to its body vertex (point-to-plane along the vertex's normal, plus
tangent_weight of the point-to-point distance: the vertices are a few centimetres apart), rho
Geman-McClure's r^2 / (r^2 + sigma^2), so points that are not the player's (a neighbour's arm, a
fragment) count at most 1. A point's vertex is the nearest of a fixed subset of the body's that
faces the point's sensor (a LiDAR sees only the near side: a point on the front of the left leg
must not pull the right leg's back), re-found every `refresh` steps (ICP). Parts no point sees
keep the network's rotations, moved only by their parents.

Written by hand (no library fits a skinned body to points with these terms); the body's skinning
is sportcap.body.lbs's. Shapes: B = people, T = window frames, N = points, K = fit vertices.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import torch

from sportcap.body.lbs import batch_rigid_transform, batch_rodrigues, shape
from sportcap.body.skeleton import NUM_JOINTS
from sportcap.sparkle.points import farthest_point_sample, gather_points


@dataclass(frozen=True)
class FitConfig:
    """steps: Adam steps (0: no fit; configs/pipeline/fit.yaml turns it on); refresh: steps
    between correspondence searches; lr: Adam's step (radians, and metres for the pelvis);
    sigma_m: Geman-McClure scale; prior_rad / prior_m: the deviation from the network's rotation /
    pelvis that costs as much as two points at sigma_m; accel_weight: weight of the window's
    squared second differences of the corrections, relative to the prior; vertices: body vertices
    fitted (farthest point sampled on the template); points: points per person and frame fitted
    (farthest point sampled beyond: the cost grows with the batch's largest count, and a near
    player's 200 points say little more about his pose than 64 spread over him). The defaults
    other than steps are those chosen on the seed-201 session (README, Body capture)."""

    steps: int = 0
    refresh: int = 6
    lr: float = 0.02
    sigma_m: float = 0.08
    tangent_weight: float = 0.1
    prior_rad: float = 0.5
    prior_m: float = 0.1
    accel_weight: float = 4.0
    vertices: int = 1024
    points: int = 64

    def __post_init__(self):
        if self.steps < 0 or min(self.refresh, self.vertices, self.points) < 1:
            raise ValueError("fit: steps must be >= 0, refresh, vertices and points >= 1")
        if min(self.lr, self.sigma_m, self.prior_rad, self.prior_m) <= 0 or min(self.tangent_weight, self.accel_weight) < 0:
            raise ValueError("fit: lr, sigma_m, prior_rad and prior_m must be positive, tangent_weight and accel_weight not negative")


@dataclass(frozen=True)
class FitBody:
    """The part of the body model the fit poses: K template vertices, their shape directions,
    skinning weights and rest normals, and the rest joints' shape model."""

    vertices: torch.Tensor  # K x 3
    shapedirs: torch.Tensor  # K x 3 x S
    weights: torch.Tensor  # K x 24
    normals: torch.Tensor  # K x 3 (unit, mean shape's T-pose)
    j_template: torch.Tensor  # 24 x 3
    j_shapedirs: torch.Tensor  # 24 x 3 x S
    parents: torch.Tensor  # 24


def vertex_normals(vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """V x 3 vertices, F x 3 faces -> V x 3 unit normals (area-weighted face normals summed)."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    n = torch.zeros_like(vertices).index_add_(0, faces.reshape(-1), torch.linalg.cross(b - a, c - a).repeat_interleave(3, 0))
    return n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12)


@lru_cache(maxsize=2)
def fit_body(body, count: int) -> FitBody:
    """The FitBody of a sportcap.body.model.BodyModel: `count` vertices, farthest point sampled."""
    v = body.v_template
    idx, _ = farthest_point_sample(v[None], torch.ones(1, len(v), dtype=torch.bool), min(count, len(v)))
    idx = idx[0]
    return FitBody(v[idx], body.shapedirs[idx], body.weights[idx], vertex_normals(v, body.faces)[idx],
                   body.j_template, body.j_shapedirs, body.parents)


def pose_vertices(fb: FitBody, R: torch.Tensor, betas: torch.Tensor, pelvis: torch.Tensor,
                  index: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Fit vertices and their normals, posed: all K, or those `index` picks per frame.

    R B x T x 24 x 3 x 3 (root global, the rest local), betas B x S, pelvis B x T x 3, index
    B x T x N (long, into K) or None -> vertices B x T x n x 3 (venue frame) and normals B x T x n x 3
    (unit), n = N or K.
    """
    B, T = R.shape[:2]
    S = betas.shape[1]
    # 1. Shaped rest vertices B x K x 3 and joints B x 24 x 3.
    v, j = shape(betas, fb.vertices, fb.shapedirs[..., :S], fb.j_template, fb.j_shapedirs[..., :S])
    w, n = fb.weights, fb.normals
    if index is None:
        v, w, n = v[:, None], w[None, None], n[None, None]
    else:
        v = v[torch.arange(B)[:, None, None], index]  # B x T x N x 3
        w, n = w[index], n[index]
    # 2. Forward kinematics; skinning transforms blended per vertex.
    _, _, rel = batch_rigid_transform(R.reshape(B * T, NUM_JOINTS, 3, 3), j[:, None].expand(B, T, -1, -1).reshape(B * T, NUM_JOINTS, 3), fb.parents)
    A = torch.einsum("btnj,btjc->btnc", w.expand(B, T, -1, -1), rel[:, :, :3, :].reshape(B, T, NUM_JOINTS, 12)).reshape(B, T, -1, 3, 4)
    # 3. Apply (elementwise: batched 3 x 3 products are slow), moving the rest pelvis (which the
    # root's rotation leaves in place) to the given one.
    verts = (A[..., :3] * v[..., None, :]).sum(-1) + A[..., 3] + (pelvis - j[:, None, 0])[:, :, None]
    n = (A[..., :3] * n[..., None, :]).sum(-1)
    return verts, n / n.norm(dim=-1, keepdim=True).clamp_min(1e-9)


def correspondences(points: torch.Tensor, sensor_xy: torch.Tensor | None, verts: torch.Tensor, normals: torch.Tensor) -> torch.Tensor:
    """Each point's nearest vertex among those facing its sensor (in plan: normal . (sensor -
    point) >= 0; the nearest of all where none does, or without sensor positions).

    points B x T x N x 3, sensor_xy B x T x N x 2 or None, verts and normals B x T x K x 3 ->
    B x T x N (long).
    """
    d2 = torch.cdist(points, verts).square()  # B x T x N x K
    if sensor_xy is None:
        return d2.argmin(-1)
    view = sensor_xy - points[..., :2]
    view = view / view.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    back = torch.einsum("btnc,btkc->btnk", view, normals[..., :2]) < 0
    return torch.where(back, d2 + 1e6, d2).argmin(-1)


def _accel(x: torch.Tensor) -> torch.Tensor:
    """Sum of squared second differences along T (dim 1) of B x T x ... ."""
    return (x[:, 2:] - 2 * x[:, 1:-1] + x[:, :-2]).square().sum() if x.shape[1] >= 3 else x.new_zeros(())


def fit(fb: FitBody, R: torch.Tensor, betas: torch.Tensor, pelvis: torch.Tensor, points: torch.Tensor,
        mask: torch.Tensor, sensor_xy: torch.Tensor | None, cfg: FitConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """Bodies fitted to their points (module docstring).

    R B x T x 24 x 3 x 3, betas B x S, pelvis B x T x 3, points B x T x N x 3 (venue frame), mask
    B x T x N, sensor_xy B x T x N x 2 (where each point's sensor stands; None: no facing test)
    -> fitted R (same shape) and pelvis B x T x 3, float32. Deterministic: no randomness, and the
    same inputs take the same steps.
    """
    R, betas, pelvis, points = R.float(), betas.float(), pelvis.float(), points.float()
    sensor_xy = None if sensor_xy is None else sensor_xy.float()
    if points.shape[2] > cfg.points:
        idx, mask = farthest_point_sample(points, mask, cfg.points)
        points = gather_points(points, idx)
        sensor_xy = None if sensor_xy is None else gather_points(sensor_xy, idx)
    B, T = R.shape[:2]
    d = torch.zeros(B, T, NUM_JOINTS, 3, requires_grad=True)
    dp = torch.zeros(B, T, 3, requires_grad=True)
    opt = torch.optim.Adam([d, dp], lr=cfg.lr)
    m = mask.float()
    tw, s2 = cfg.tangent_weight, cfg.sigma_m ** 2

    def rotations():
        return R @ batch_rodrigues(d.reshape(-1, 3)).reshape(B, T, NUM_JOINTS, 3, 3)

    def posed(index=None):
        return pose_vertices(fb, rotations(), betas, pelvis + dp, index)

    for step in range(cfg.steps):
        if step % cfg.refresh == 0:
            with torch.no_grad():
                nn = correspondences(points, sensor_xy, *posed())
        v, n = posed(nn)  # only the matched vertices: B x T x N x 3
        e = points - v
        r2 = (e * n).sum(-1).square() + tw * e.square().sum(-1)
        data = (m * r2 / (r2 + s2)).sum()
        prior = d.square().sum() / cfg.prior_rad ** 2 + dp.square().sum() / cfg.prior_m ** 2
        accel = cfg.accel_weight * (_accel(d) / cfg.prior_rad ** 2 + _accel(dp) / cfg.prior_m ** 2)
        opt.zero_grad()
        (data + prior + accel).backward()
        opt.step()
    with torch.no_grad():
        return rotations(), pelvis + dp
