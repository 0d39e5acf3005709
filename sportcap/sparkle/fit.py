"""Test-time fit of the solved bodies to the raw points (optional step after the solver).

The paper ends with LiveHPS++'s kinematic optimiser, which fits the Sparkle "from the raw point
cloud data" (appendix, architecture); sportcap.sparkle.temporal does its temporal part on the
joints alone. This is the raw-point part, done on the SMPL body itself: per window, small
rotations added to the network's (root included, R_j exp(d_j)) and a pelvis offset, minimising

    sum_points rho(r^2) + |d|^2 / prior_rad^2 + |dp|^2 / prior_m^2 + accel terms over the window,

r the distance from a point to its body vertex (point-to-plane along the vertex's normal, plus
tangent_weight of the point-to-point distance: the vertices are a few centimetres apart), rho
Geman-McClure's r^2 / (r^2 + sigma^2), so points that are not the player's (a neighbour's arm, a
fragment) count at most 1. A point's vertex is the nearest of a fixed subset of the body's that
faces the point's sensor (a LiDAR sees only the near side: a point on the front of the left leg
must not pull the right leg's back). Parts no point sees keep the network's rotations, moved only
by their parents.

Solved as ICP with Gauss-Newton steps: find each point's vertex, linearise the vertices in the
corrections (turning joint j moves every vertex it skins about the joint), weight each point by
rho's derivative (iteratively reweighted least squares), solve the normal equations with the
prior, repeat. The corrections of a window are kept in a short temporal basis (low-order
polynomials over its frames), which smooths them and keeps the solve small: one K*75-square
system per player. Each iteration solves the linearised problem exactly, so a few iterations
converge (docs/body_fit.md has the settings and their evidence).

Written by hand (no library fits a skinned body to points with these terms); the body's skinning
is sportcap.body.lbs's. Shapes: B = people, T = window frames, N = points, K = fit vertices.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import torch

from sportcap.body.lbs import batch_rigid_transform, batch_rodrigues, right_jacobian, shape, skew
from sportcap.body.skeleton import NUM_JOINTS
from sportcap.config import check_bounds, setting
from sportcap.sparkle.points import farthest_point_sample, gather_points


@dataclass(frozen=True)
class FitConfig:
    """The fit's settings (the `pose.fit` section of a pipeline config). The defaults are those
    chosen on the seed-201 session (docs/body_fit.md)."""

    # Gauss-Newton iterations per window (0: no fit), and iterations between searches for each
    # point's vertex (the first iteration searches, the others in between keep each point's vertex).
    iterations: int = setting(5, 0, 1000)
    refresh: int = setting(1, 1, 1000)
    # Temporal basis functions of each correction over the window: polynomials of degree below
    # this (the window's length or more: one correction per frame, a solve six times the size).
    basis: int = setting(5, 1, 1000)
    # Geman-McClure scale: a point this far from the body counts half, a far one at most 1.
    sigma_m: float = setting(0.08, 1e-4, 1.0)
    # Weight of the point-to-point distance beside the point-to-plane one.
    tangent_weight: float = setting(0.1, 0.0, 1e3)
    # Deviation from the network's rotation (radians) / pelvis (metres) that costs as much as two
    # points at sigma_m.
    prior_rad: float = setting(0.5, 1e-4, 10.0)
    prior_m: float = setting(0.1, 1e-4, 10.0)
    # Weight of the corrections' squared accelerations over the window, relative to the prior.
    accel_weight: float = setting(4.0, 0.0, 1e6)
    # Body vertices fitted (farthest point sampled on the template) and points per player and frame
    # (farthest point sampled beyond: the cost grows with the batch's largest count, and a near
    # player's 200 points say little more about his pose than 64 spread over him).
    vertices: int = setting(512, 1, 100_000)
    points: int = setting(64, 1, 100_000)

    def __post_init__(self):
        check_bounds(self, "fit")


@dataclass(frozen=True)
class FitBody:
    """The part of the body model the fit poses: K template vertices, their shape directions,
    skinning weights and rest normals, the rest joints' shape model and the kinematic tree."""

    vertices: torch.Tensor  # K x 3
    shapedirs: torch.Tensor  # K x 3 x S
    weights: torch.Tensor  # K x 24
    normals: torch.Tensor  # K x 3 (unit, mean shape's T-pose)
    j_template: torch.Tensor  # 24 x 3
    j_shapedirs: torch.Tensor  # 24 x 3 x S
    parents: torch.Tensor  # 24
    subtree: torch.Tensor  # 24 x 24: [m, j] = 1 where joint m is j or below it


def vertex_normals(vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """V x 3 vertices, F x 3 faces -> V x 3 unit normals (area-weighted face normals summed)."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    n = torch.zeros_like(vertices).index_add_(0, faces.reshape(-1), torch.linalg.cross(b - a, c - a).repeat_interleave(3, 0))
    return n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def subtree(parents: torch.Tensor) -> torch.Tensor:
    """J parent indices -> J x J, [m, j] = 1 where joint m is j or one of its descendants."""
    S = torch.zeros(len(parents), len(parents))
    for m in range(len(parents)):
        j = m
        while j >= 0:
            S[m, j] = 1.0
            j = int(parents[j])
    return S


@lru_cache(maxsize=2)
def fit_body(body, count: int) -> FitBody:
    """The FitBody of a sportcap.body.model.BodyModel: `count` vertices, farthest point sampled."""
    v = body.v_template
    idx, _ = farthest_point_sample(v[None], torch.ones(1, len(v), dtype=torch.bool), min(count, len(v)))
    idx = idx[0]
    return FitBody(v[idx], body.shapedirs[idx], body.weights[idx], vertex_normals(v, body.faces)[idx],
                   body.j_template, body.j_shapedirs, body.parents, subtree(body.parents))


def _kinematics(fb: FitBody, R: torch.Tensor, j_rest: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Forward kinematics of R B x T x 24 x 3 x 3 on rest joints B x 24 x 3 -> world and skinning
    transforms, both B x T x 24 x 4 x 4 (about the rest pelvis, which the root leaves in place)."""
    B, T = R.shape[:2]
    _, world, rel = batch_rigid_transform(R.reshape(B * T, NUM_JOINTS, 3, 3), j_rest[:, None].expand(B, T, -1, -1).reshape(B * T, NUM_JOINTS, 3), fb.parents)
    return world.reshape(B, T, NUM_JOINTS, 4, 4), rel.reshape(B, T, NUM_JOINTS, 4, 4)


def _apply(A: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """... x 3 x 4 affine (or ... x 3 x 3 linear) maps applied to ... x 3 points, broadcasting;
    unrolled, as batched 3 x 3 products and short sums are slow on the CPU."""
    y = A[..., 0] * x[..., :1] + A[..., 1] * x[..., 1:2] + A[..., 2] * x[..., 2:3]
    return y + A[..., 3] if A.shape[-1] == 4 else y


def _skin(fb: FitBody, rel: torch.Tensor, v_rest: torch.Tensor, offset: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """All K fit vertices B x T x K x 3 and unit normals, posed by skinning transforms rel
    B x T x 24 x 4 x 4 from shaped rest vertices B x K x 3, then moved by offset B x T x 3."""
    B, T = rel.shape[:2]
    A = (fb.weights @ rel[..., :3, :].reshape(B, T, NUM_JOINTS, 12)).reshape(B, T, -1, 3, 4)
    return _apply(A, v_rest[:, None]) + offset[:, :, None], torch.nn.functional.normalize(_apply(A[..., :3], fb.normals), dim=-1, eps=1e-9)


def pose_vertices(fb: FitBody, R: torch.Tensor, betas: torch.Tensor, pelvis: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The K fit vertices and their normals, posed.

    R B x T x 24 x 3 x 3 (root global, the rest local), betas B x S, pelvis B x T x 3 -> vertices
    B x T x K x 3 (venue frame) and unit normals B x T x K x 3.
    """
    S = betas.shape[1]
    v, j = shape(betas, fb.vertices, fb.shapedirs[..., :S], fb.j_template, fb.j_shapedirs[..., :S])
    _, rel = _kinematics(fb, R, j)
    return _skin(fb, rel, v, pelvis - j[:, None, 0])


def correspondences(points: torch.Tensor, sensor_xy: torch.Tensor | None, verts: torch.Tensor, normals: torch.Tensor) -> torch.Tensor:
    """Each point's nearest vertex among those facing its sensor (in plan: normal . (sensor -
    point) >= 0; the nearest of all where none does, or without sensor positions).

    points B x T x N x 3, sensor_xy B x T x N x 2 or None, verts and normals B x T x K x 3 ->
    B x T x N (long).
    """
    B, T, N = points.shape[:3]
    p = torch.cat([points.reshape(B * T, N, 3), torch.ones(B * T, N, 1)], -1)
    v = verts.reshape(B * T, -1, 3)
    # |v|^2 - 2 p.v orders the vertices as the distance does, in one product (contiguous operands:
    # the BLAS's fast path)
    v = torch.cat([-2.0 * v, v.square().sum(-1, keepdim=True)], -1).transpose(1, 2).contiguous()
    view = None if sensor_xy is None else (sensor_xy - points[..., :2]).reshape(B * T, N, 2)
    n = None if sensor_xy is None else normals[..., :2].reshape(B * T, -1, 2).transpose(1, 2).contiguous()
    nn = []
    for c in range(0, B * T, _CHUNK):  # in chunks that stay in the cache: the N x K scores are memory-bound
        score = torch.bmm(p[c:c + _CHUNK], v[c:c + _CHUNK])
        if view is None:
            nn.append(score.argmin(-1))
            continue
        best, idx = score.masked_fill_(torch.bmm(view[c:c + _CHUNK], n[c:c + _CHUNK]) < 0, float("inf")).min(-1)
        if torch.isinf(best).any():  # no vertex faces the sensor: the nearest of all
            idx = torch.where(torch.isinf(best), torch.bmm(p[c:c + _CHUNK], v[c:c + _CHUNK]).argmin(-1), idx)
        nn.append(idx)
    return torch.cat(nn).reshape(B, T, N)


_CHUNK = 16  # body-frames a correspondence search takes at once


def temporal_basis(T: int, K: int) -> torch.Tensor:
    """T x K orthonormal columns spanning the polynomials of degree below K over T frames; the
    identity where K >= T (one correction per frame)."""
    if K >= T:
        return torch.eye(T)
    t = torch.linspace(-1.0, 1.0, T, dtype=torch.float64)
    return torch.linalg.qr(torch.stack([t ** k for k in range(K)], 1))[0].float()


def prior_matrix(T: int, basis: torch.Tensor, cfg: FitConfig) -> torch.Tensor:
    """(K P) x (K P) Hessian of the prior and acceleration terms in the basis coefficients
    (P = 75 parameters a frame: 24 x 3 rotations, then the pelvis), ordered coefficient-major:
    kron(Phi^T (I + a D^T D) Phi, diag(1 / prior^2)), D the T-2 x T second difference."""
    D = torch.diff(torch.eye(T), n=2, dim=0)
    Q = basis.T @ (torch.eye(T) + cfg.accel_weight * D.T @ D) @ basis
    lam = torch.cat([torch.full((3 * NUM_JOINTS,), cfg.prior_rad ** -2), torch.full((3,), cfg.prior_m ** -2)])
    return torch.kron(Q, torch.diag(lam))


def normal_equations(lever: torch.Tensor, axes: torch.Tensor, e: torch.Tensor, normal: torch.Tensor, w: torch.Tensor,
                     tangent_weight: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Gauss-Newton normal equations of sum_n w_n ((n_n . e_n)^2 + tangent_weight |e_n|^2), e_n the
    offset from point n's vertex to the point, in the 24 x 3 rotation corrections and the pelvis.

    Turning joint j by d_j moves a vertex by (A_j d_j) x u_j (A_j: axes, u_j: the vertex's lever
    about the joint) and the pelvis offset moves it by itself. The sums are taken in world axes
    (A = I), in closed form rather than through the 4 x 75 rows a point would have, using
    [a]x^T [b]x = (a . b) I - b a^T, and then turned into each joint's axes.

    lever B x N x 24 x 3, axes B x 24 x 3 x 3, e and normal B x N x 3, w B x N -> H B x P x P and
    g B x P (P = 75; the step solves (H + prior) s = g - prior theta).
    """
    B, N, J = lever.shape[:3]
    eye = torch.eye(3)
    uw = lever * w[..., None, None]
    # 1. Along the normal: the row [u_j x n ..., n].
    a = torch.cat([torch.linalg.cross(lever, normal[:, :, None], dim=-1).reshape(B, N, 3 * J), normal], -1)  # B x N x P
    H = (a * w[..., None]).transpose(1, 2) @ a
    g = ((w * (e * normal).sum(-1))[..., None] * a).sum(1)
    # 2. The offset itself: rotation blocks (u_j . u_k) I - u_k u_j^T, [u_j]x against the pelvis,
    # and w I for the pelvis; the gradient [u_j x e ..., e].
    M = (uw.reshape(B, N, 3 * J).transpose(1, 2) @ lever.reshape(B, N, 3 * J)).reshape(B, J, 3, J, 3)  # [j, y, k, x]: sum w u_j[y] u_k[x]
    dot = M.diagonal(dim1=2, dim2=4).sum(-1)  # B x J x J
    rot = (dot[:, :, None, :, None] * eye[:, None, :] - M.transpose(2, 4)).reshape(B, 3 * J, 3 * J)
    side = skew(uw.sum(1)).reshape(B, 3 * J, 3)
    H = H + tangent_weight * torch.cat([torch.cat([rot, side], 2), torch.cat([side.transpose(1, 2), w.sum(1)[:, None, None] * eye], 2)], 1)
    g = g + tangent_weight * torch.cat([torch.linalg.cross(uw, e[:, :, None], dim=-1).sum(1).reshape(B, 3 * J), (w[..., None] * e).sum(1)], -1)
    # 3. Into the corrections' axes: H <- A^T H A, g <- A^T g, A block-diagonal (identity for the pelvis).
    A = torch.cat([axes, eye.expand(B, 1, 3, 3)], 1)  # B x 25 x 3 x 3
    H = torch.einsum("bjxc,bjxky,bkyd->bjckd", A, H.reshape(B, J + 1, 3, J + 1, 3), A).reshape(B, 3 * J + 3, 3 * J + 3)
    return H, torch.einsum("bjxc,bjx->bjc", A, g.reshape(B, J + 1, 3)).reshape(B, 3 * J + 3)


def fit(fb: FitBody, R: torch.Tensor, betas: torch.Tensor, pelvis: torch.Tensor, points: torch.Tensor,
        mask: torch.Tensor, sensor_xy: torch.Tensor | None, cfg: FitConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """Bodies fitted to their points (module docstring).

    R B x T x 24 x 3 x 3, betas B x S, pelvis B x T x 3, points B x T x N x 3 (venue frame), mask
    B x T x N, sensor_xy B x T x N x 2 (where each point's sensor stands; None: no facing test)
    -> fitted R (same shape) and pelvis B x T x 3, float32. Deterministic.
    """
    R, betas, pelvis, points = R.float(), betas.float(), pelvis.float(), points.float()
    sensor_xy = None if sensor_xy is None else sensor_xy.float()
    if points.shape[2] > cfg.points:
        idx, mask = farthest_point_sample(points, mask, cfg.points)
        points = gather_points(points, idx)
        sensor_xy = None if sensor_xy is None else gather_points(sensor_xy, idx)
    B, T, N = points.shape[:3]
    J, P, S = NUM_JOINTS, 3 * NUM_JOINTS + 3, betas.shape[1]
    v_rest, j_rest = shape(betas, fb.vertices, fb.shapedirs[..., :S], fb.j_template, fb.j_shapedirs[..., :S])
    phi = temporal_basis(T, cfg.basis)  # T x K
    K = phi.shape[1]
    prior = prior_matrix(T, phi, cfg)
    coef = torch.zeros(B, K * P)  # the corrections' basis coefficients
    w_obs = mask.float() * cfg.sigma_m ** 2
    batch = torch.arange(B)[:, None, None]

    def corrections():  # axis-angle B x T x 24 x 3 and pelvis offsets B x T x 3
        theta = torch.einsum("tk,bkp->btp", phi, coef.reshape(B, K, P))
        return theta[..., :3 * J].reshape(B, T, J, 3), theta[..., 3 * J:]

    def rotations(d):
        return R @ batch_rodrigues(d.reshape(-1, 3)).reshape(B, T, J, 3, 3)

    for it in range(cfg.iterations):
        d, dp = corrections()
        world, rel = _kinematics(fb, rotations(d), j_rest)
        offset = pelvis + dp - j_rest[:, None, 0]
        # 1. Each point's vertex on the current bodies (ICP), found again every `refresh` iterations.
        if it % cfg.refresh == 0:
            nn = correspondences(points, sensor_xy, *_skin(fb, rel, v_rest, offset))
        # 2. The matched vertex under each joint's transform, summed over each joint's subtree by
        # skinning weight: q_j; the vertex is q_root. Turning joint j by w (world axis) moves it by
        # w x (q_j - a_j J_j), a_j the subtree's weight and J_j the joint.
        vk, wk = v_rest[batch, nn], fb.weights[nn]  # B x T x N x 3, B x T x N x 24
        moved = _apply(rel[:, :, None, :, :3], vk[:, :, :, None])  # B x T x N x 24 x 3
        n = torch.nn.functional.normalize(_apply((wk @ rel[..., :3, :3].reshape(B, T, J, 9)).reshape(B, T, N, 3, 3), fb.normals[nn]),
                                          dim=-1, eps=1e-9)  # the vertex's normal, posed
        q = torch.einsum("btnmc,mj->btnjc", wk[..., None] * moved, fb.subtree)  # B x T x N x 24 x 3
        lever = q - (wk @ fb.subtree)[..., None] * world[:, :, None, :, :3, 3]
        e = points - (q[..., 0, :] + offset[:, :, None])  # point minus vertex
        # 3. d_j enters as R_j exp(d_j): it turns joint j about the world axes G_j Jr(d_j).
        axes = world[..., :3, :3] @ right_jacobian(d.reshape(-1, 3)).reshape(B, T, J, 3, 3)
        # 4. Gauss-Newton with Geman-McClure's derivative as the weights (iteratively reweighted
        # least squares).
        r2 = (e * n).sum(-1).square() + cfg.tangent_weight * e.square().sum(-1)
        w = w_obs / (r2 + cfg.sigma_m ** 2).square()
        H, g = normal_equations(lever.reshape(B * T, N, J, 3), axes.reshape(B * T, J, 3, 3), e.reshape(B * T, N, 3),
                                n.reshape(B * T, N, 3), w.reshape(B * T, N), cfg.tangent_weight)
        H, g = H.reshape(B, T, P, P), g.reshape(B, T, P)
        # 5. The step in the basis: (Phi^T H Phi + prior) step = Phi^T g - prior coef.
        H = torch.einsum("tk,tl,btpq->bkplq", phi, phi, H).reshape(B, K * P, K * P)
        g = torch.einsum("tk,btp->bkp", phi, g).reshape(B, K * P) - coef @ prior
        coef = coef + torch.cholesky_solve(g[..., None], torch.linalg.cholesky(H + prior))[..., 0]
    d, dp = corrections()
    return rotations(d), pelvis + dp
