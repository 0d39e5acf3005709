"""Sparkle's network (paper sec. 3 and appendix A): PST, SAE and the SSS refinement.

Shapes: B = batch (people), T = window frames, N = points per frame (256 after farthest point
sampling), J = 24 joints, K = 32 anchors, C = feature widths from the config.

- PointAlignedSkeletonTracker (PST): a PointNet per frame and a bidirectional GRU over the window
  give initial joints and translation and per-point part labels (24 joints + background); points
  centred on the translation and on their predicted joint go through one shared light PointNet
  with label-wise max pooling, and a residual offset per joint comes out. A joint with fewer than
  3 points takes its kinematic neighbours' features instead (the paper's neighbour feature).
- SkeletonAnchorEstimator (SAE): anchors start as the linear map of the joints (J_op M_J2A, from
  the body asset), are encoded, and attend to the joint features through a transformer decoder;
  a per-point head segments the points by anchor.
- SolverRefiner (the learned half of SSS): queries from the swing-twist pose attend to the Sparkle
  features (joints and anchors) and predict a pose correction and the shape.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from sportcap.body.skeleton import NUM_ANCHORS, NUM_BETAS, NUM_JOINTS, PARENTS

BACKGROUND = NUM_JOINTS  # part label of points not on the person


@dataclass(frozen=True)
class ModelConfig:
    """Widths; `paper` follows the appendix (anchor features 1024, 2-layer decoder, 8 heads)."""

    point_width: int = 128  # per-frame PointNet feature
    gru_width: int = 128
    local_width: int = 64  # shared light PointNet of the point-aligned refinement
    anchor_width: int = 128  # SAE feature (paper: 1024)
    decoder_layers: int = 2
    heads: int = 4  # paper: 8
    solver_width: int = 128


def mlp(widths: list[int], last_act: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
        layers.append(nn.Linear(a, b))
        if last_act or i < len(widths) - 2:
            layers.append(nn.LayerNorm(b))
            layers.append(nn.GELU())
    return nn.Sequential(*layers)


def _neighbours() -> torch.Tensor:
    """J x J adjacency of the kinematic tree (parent and children), for the neighbour feature."""
    a = torch.zeros(NUM_JOINTS, NUM_JOINTS)
    for j, p in enumerate(PARENTS):
        if p >= 0:
            a[j, p] = a[p, j] = 1.0
    return a


class PointAlignedSkeletonTracker(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        c = cfg.point_width
        self.point_mlp = mlp([3, 64, c, 2 * c])
        self.gru = nn.GRU(2 * c, cfg.gru_width, batch_first=True, bidirectional=True)
        g = 2 * cfg.gru_width
        self.joint_head = mlp([g, g, NUM_JOINTS * 3 + 3], last_act=False)  # joints (root-relative) + translation
        self.seg_head = mlp([2 * c + g, c, NUM_JOINTS + 1], last_act=False)
        self.local = mlp([6, 32, cfg.local_width])
        self.offset_head = mlp([cfg.local_width + g, cfg.local_width, 3], last_act=False)
        self.register_buffer("adjacency", _neighbours())

    def forward(self, points: torch.Tensor, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        """points B x T x N x 3 (normalised: centred per window), mask B x T x N."""
        B, T, N, _ = points.shape
        m = mask[..., None].to(points.dtype)
        # 1. per-frame PointNet (masked max pool), bidirectional GRU over the window
        f = self.point_mlp(points)  # B T N 2c
        g_frame = (f + (m - 1) * 1e4).max(2).values  # B T 2c
        h, _ = self.gru(g_frame)  # B T g
        out = self.joint_head(h)
        transl = out[..., -3:]
        j_init = out[..., :-3].reshape(B, T, NUM_JOINTS, 3) + transl[..., None, :]
        # 2. part labels per point
        logits = self.seg_head(torch.cat([f, h[:, :, None].expand(-1, -1, N, -1)], -1))  # B T N J+1
        label = logits.argmax(-1)
        # 3. point-aligned refinement: points about the translation and about their joint
        centred = points - transl[:, :, None]
        own = torch.gather(j_init, 2, label.clamp_max(NUM_JOINTS - 1)[..., None].expand(-1, -1, -1, 3)) - transl[:, :, None]
        local = self.local(torch.cat([centred, centred - own], -1))  # B T N w
        onehot = nn.functional.one_hot(label, NUM_JOINTS + 1)[..., :NUM_JOINTS].to(points.dtype) * m  # B T N J
        # label-wise max pooling: per joint, the max over its points (empty joints get -inf -> 0)
        pooled = (local[:, :, :, None] + (onehot[..., None] - 1) * 1e4).max(2).values  # B T J w
        count = onehot.sum(2)  # B T J
        pooled = torch.where(count[..., None] > 0, pooled, torch.zeros_like(pooled))
        # joints with fewer than 3 points borrow the mean of their tree neighbours' features
        neigh = (self.adjacency @ pooled) / self.adjacency.sum(1, keepdim=True).clamp_min(1)
        feat = torch.where(count[..., None] >= 3, pooled, neigh)
        delta = self.offset_head(torch.cat([feat, h[:, :, None].expand(-1, -1, NUM_JOINTS, -1)], -1))
        joints = j_init + delta
        return {"j_init": j_init, "joints": joints, "transl": transl + delta[:, :, 0], "part_logits": logits, "joint_feat": feat}


class SkeletonAnchorEstimator(nn.Module):
    def __init__(self, cfg: ModelConfig, m_j2a: np.ndarray):
        super().__init__()
        w = cfg.anchor_width
        self.register_buffer("m_j2a", torch.as_tensor(m_j2a, dtype=torch.float32))  # J x K
        self.anchor_enc = mlp([3, w // 4, w // 2, w])
        self.joint_enc = mlp([3 + cfg.local_width, w, w])
        layer = nn.TransformerDecoderLayer(w, cfg.heads, 2 * w, dropout=0.0, batch_first=True)
        self.decoder = nn.TransformerDecoder(layer, cfg.decoder_layers)
        self.anchor_head = mlp([w, w // 2, w // 4, 3], last_act=False)
        self.seg_head = mlp([3 + w, w // 2, NUM_ANCHORS + 1], last_act=False)

    def forward(self, points, joints, joint_feat, transl) -> dict[str, torch.Tensor]:
        """points B x T x N x 3, joints B x T x J x 3, joint_feat B x T x J x w, transl B x T x 3."""
        B, T, N, _ = points.shape
        a_init = torch.einsum("jk,btjc->btkc", self.m_j2a, joints)  # B T K 3
        q = self.anchor_enc(a_init - transl[:, :, None]).reshape(B * T, NUM_ANCHORS, -1)
        kv = self.joint_enc(torch.cat([joints - transl[:, :, None], joint_feat], -1)).reshape(B * T, NUM_JOINTS, -1)
        z = self.decoder(q, kv)  # (B T) K w
        anchors = a_init + self.anchor_head(z).reshape(B, T, NUM_ANCHORS, 3)
        g = z.max(1).values.reshape(B, T, 1, -1).expand(-1, -1, N, -1)
        seg = self.seg_head(torch.cat([points - transl[:, :, None], g], -1))  # B T N K+1
        return {"a_init": a_init, "anchors": anchors, "anchor_logits": seg}


class SolverRefiner(nn.Module):
    """Pose (6D rotation per joint) and shape from the swing-twist initialisation and the Sparkle."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        w = cfg.solver_width
        self.pose_enc = mlp([9, w, w])
        self.sparkle_enc = mlp([3, w, w])
        self.attn = nn.MultiheadAttention(w, cfg.heads, batch_first=True)
        self.pose_head = mlp([w, w, 6], last_act=False)
        self.shape_head = mlp([w, w, NUM_BETAS], last_act=False)
        self.token = nn.Parameter(torch.zeros(1, 1, w))

    def forward(self, R_init: torch.Tensor, joints: torch.Tensor, anchors: torch.Tensor, transl: torch.Tensor):
        """R_init B x T x J x 3 x 3 local rotations; joints, anchors venue-frame; returns R, betas."""
        B, T = joints.shape[:2]
        q = self.pose_enc(R_init.reshape(B * T, NUM_JOINTS, 9))
        q = torch.cat([q, self.token.expand(B * T, -1, -1)], 1)
        kv = self.sparkle_enc(torch.cat([joints, anchors], 2).reshape(B * T, -1, 3) - transl.reshape(B * T, 1, 3))
        z, _ = self.attn(q, kv, kv)
        z = z + q
        d6 = self.pose_head(z[:, :NUM_JOINTS]).reshape(B, T, NUM_JOINTS, 6)
        R = R_init @ rotation_6d(d6)  # a learned correction of the analytic rotation
        betas = self.shape_head(z[:, -1]).reshape(B, T, NUM_BETAS).mean(1)
        return R, betas


def rotation_6d(d6: torch.Tensor) -> torch.Tensor:
    """... x 6 to ... x 3 x 3 rotations (Zhou et al.), biased to the identity at zero."""
    a = d6[..., :3] + torch.tensor([1.0, 0.0, 0.0], dtype=d6.dtype, device=d6.device)
    b = d6[..., 3:] + torch.tensor([0.0, 1.0, 0.0], dtype=d6.dtype, device=d6.device)
    x = nn.functional.normalize(a, dim=-1)
    y = nn.functional.normalize(b - (x * b).sum(-1, keepdim=True) * x, dim=-1)
    z = torch.cross(x, y, dim=-1)
    return torch.stack([x, y, z], -1)


def parameter_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


class Sparkle(nn.Module):
    """PST -> SAE -> swing-twist initialisation -> refinement, on windows of one person's points."""

    def __init__(self, cfg: ModelConfig, body_data):
        super().__init__()
        from sportcap.body.model import BodyModel
        from sportcap.body.swing_twist import SolverLayout

        s = body_data.sparkle
        self.cfg = cfg
        self.pst = PointAlignedSkeletonTracker(cfg)
        self.sae = SkeletonAnchorEstimator(cfg, s.m_j2a)
        self.solver = SolverRefiner(cfg)
        self.layout = SolverLayout.build(s.anchor_joints)
        body = BodyModel(body_data)
        with torch.no_grad():  # the mean body's T-pose joints and anchors: the solver's template
            rest = body()
        self.register_buffer("rest_joints", rest.joints[0])
        self.register_buffer("rest_anchors", rest.vertices[0, s.anchor_vertices])
        self.register_buffer("anchor_weights", torch.as_tensor(body_data.weights[s.anchor_vertices], dtype=torch.float32))

    def forward(self, points: torch.Tensor, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        from sportcap.body.lbs import batch_rodrigues
        from sportcap.body.swing_twist import solve_pose

        out = self.pst(points, mask)
        out.update(self.sae(points, out["joints"], out["joint_feat"], out["transl"]))
        B, T = points.shape[:2]
        J, A = out["joints"].reshape(B * T, NUM_JOINTS, 3), out["anchors"].reshape(B * T, NUM_ANCHORS, 3)
        with torch.no_grad():  # analytic initialisation: no gradient through the solver
            go, bp, _, _ = solve_pose(J.detach(), A.detach(), self.rest_joints.expand(B * T, -1, -1),
                                      self.rest_anchors.expand(B * T, -1, -1), self.layout, self.anchor_weights)
            R_init = batch_rodrigues(torch.cat([go, bp], 1).reshape(-1, 3)).reshape(B, T, NUM_JOINTS, 3, 3)
        R, betas = self.solver(R_init, out["joints"], out["anchors"], out["transl"])
        out.update(R_init=R_init, rotations=R, betas=betas)
        return out


# Loss weights from the paper (sec. 3): PST lambda_1..3, SAE lambda_4..5, SSS lambda_6..7.
LOSS_WEIGHTS = {"joints": 1.0, "parts": 0.5, "transl": 1.0, "anchors": 1.0, "anchor_parts": 0.5, "pose": 1.0, "betas": 0.5}


def losses(out: dict, batch: dict) -> dict[str, torch.Tensor]:
    """The paper's losses on one batch of `sportcap.sim.samples` windows (all terms, unweighted)."""
    from sportcap.body.lbs import batch_rodrigues

    mse = nn.functional.mse_loss
    m = batch["mask"]
    B, T = m.shape[:2]
    anchor_target = torch.where(batch["anchor"] >= 0, batch["anchor"], torch.full_like(batch["anchor"], NUM_ANCHORS))
    R_gt = batch_rodrigues(torch.cat([batch["global_orient"], batch["body_pose"]], -1).reshape(-1, 3)).reshape(B, T, NUM_JOINTS, 3, 3)
    pelvis = batch["joints"][:, :, 0]
    return {
        "joints": mse(out["joints"], batch["joints"]),
        "parts": nn.functional.cross_entropy(out["part_logits"][m], batch["part"][m]) if m.any() else out["part_logits"].sum() * 0,
        "transl": mse(out["transl"], pelvis),
        "anchors": mse(out["anchors"], batch["anchors"]),
        "anchor_parts": nn.functional.cross_entropy(out["anchor_logits"][m], anchor_target[m]) if m.any() else out["anchor_logits"].sum() * 0,
        "pose": mse(out["rotations"], R_gt),
        "betas": mse(out["betas"], batch["betas"]),
    }


def total_loss(parts: dict[str, torch.Tensor]) -> torch.Tensor:
    return sum(LOSS_WEIGHTS[k] * v for k, v in parts.items())
