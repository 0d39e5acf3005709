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
from sportcap.errors import ConfigError

BACKGROUND = NUM_JOINTS  # part label of points not on the person


@dataclass(frozen=True)
class ModelConfig:
    """Widths. The defaults are the `cpu` model; configs/model/paper.yaml gives the appendix's widths
    (PointNet 1024, GRU 512 x 2, heads 512-256, segmentation 1024-512-256, anchors 1024, 8 heads)."""

    point_width: int = 128  # per-frame PointNet feature (paper 1024)
    traj_width: int = 32  # trajectory signal encoder (paper 3-64-128)
    gru_width: int = 128  # per direction (paper 512)
    head_widths: tuple[int, ...] = (128, 64)  # joint / translation / offset / anchor heads (paper 512, 256)
    seg_widths: tuple[int, ...] = (64,)  # part and anchor segmentation heads (paper 1024, 512, 256)
    local_width: int = 64  # shared light PointNet of the point-aligned refinement
    anchor_width: int = 128  # SAE feature (paper 1024)
    decoder_layers: int = 2
    heads: int = 4  # paper 8
    ff_width: int = 256  # transformer feed-forward
    solver_width: int = 128
    solver_layers: int = 1
    # Table 5's rows trained as such: False drops the PST's point-aligned offsets (joints = initial
    # joints), the SAE's refinement (anchors = J M_J2A), or the swing-twist start (identity rotations)
    pst_offset: bool = True
    sae_refine: bool = True
    swing_twist_init: bool = True
    # input frame: True rotates each window so its seeing sensors lie on the +x side (sparkle.data),
    # which tells the network which surface it sees; False: any azimuth (random yaw in training)
    view_align: bool = False

    @staticmethod
    def from_dict(d: dict) -> ModelConfig:
        names = {f for f in ModelConfig.__dataclass_fields__}
        bad = sorted(set(d) - names)
        if bad:
            raise ConfigError(f"model: unknown key {bad[0]!r} (known: {', '.join(sorted(names))})")
        d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return ModelConfig(**d)


def mlp(widths: list[int], last_act: bool = True, per_point: bool = False) -> nn.Sequential:
    """Linear layers with LayerNorm + GELU between them; `per_point` MLPs (run on every point,
    most of the network's cost) use plain ReLU, as PointNet does, at a third of the cost."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
        layers.append(nn.Linear(a, b))
        if last_act or i < len(widths) - 2:
            layers.extend([nn.ReLU()] if per_point else [nn.LayerNorm(b), nn.GELU()])
    return nn.Sequential(*layers)


class PointHead(nn.Module):
    """Per-point classifier on [point feature, frame feature] whose first layer is split, so the
    frame half is computed once per frame instead of once per point (the same function, 3x fewer
    FLOPs on the CPU)."""

    def __init__(self, point_in: int, frame_in: int, widths: tuple[int, ...], out: int):
        super().__init__()
        self.point = nn.Linear(point_in, widths[0])
        self.frame = nn.Linear(frame_in, widths[0], bias=False)
        self.rest = nn.Sequential(nn.ReLU(), mlp([*widths, out], last_act=False, per_point=True))

    def forward(self, point_feat: torch.Tensor, frame_feat: torch.Tensor) -> torch.Tensor:
        """point_feat B x T x N x c, frame_feat B x T x g -> B x T x N x out."""
        return self.rest(self.point(point_feat) + self.frame(frame_feat)[:, :, None])


def _neighbours() -> torch.Tensor:
    """J x J adjacency of the kinematic tree (parent and children), for the neighbour feature."""
    a = torch.zeros(NUM_JOINTS, NUM_JOINTS)
    for j, p in enumerate(PARENTS):
        if p >= 0:
            a[j, p] = a[p, j] = 1.0
    return a


GROUND_PLANE = torch.tensor([1.0, 1.0, 0.0])  # ground-plane components


def centre_frames(points: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Each frame's points about their own centroid's ground position (heights kept), so the
    PointNet sees the person's shape rather than where in the window he ran (a sprinter crosses
    5 m in 8 frames, ten times the size of any limb's movement); the centroids are the trajectory.

    points B x T x N x 3, mask B x T x N -> centred points B x T x N x 3 (padding zeroed), centroids B x T x 3.
    """
    m = mask[..., None].to(points.dtype)
    centroid = (points * m).sum(2) / m.sum(2).clamp_min(1)
    return (points - (centroid * GROUND_PLANE.to(points))[:, :, None]) * m, centroid


def _decoder(width: int, layers: int, cfg: ModelConfig) -> nn.TransformerDecoder:
    layer = nn.TransformerDecoderLayer(width, cfg.heads, cfg.ff_width, dropout=0.0, batch_first=True, norm_first=True)
    return nn.TransformerDecoder(layer, layers)


class PointAlignedSkeletonTracker(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        c, g, hw = cfg.point_width, 2 * cfg.gru_width, list(cfg.head_widths)
        self.point_mlp = mlp([3, 64, 128, c], per_point=True)
        self.traj_mlp = mlp([3, 64, cfg.traj_width])
        self.gru = nn.GRU(c + cfg.traj_width, cfg.gru_width, batch_first=True, bidirectional=True)
        self.joint_head = mlp([g, *hw, NUM_JOINTS * 3], last_act=False)  # root-relative
        self.transl_head = mlp([g, *hw, 3], last_act=False)
        self.seg_head = PointHead(c, g, cfg.seg_widths, NUM_JOINTS + 1)
        self.local = mlp([6, 64, cfg.local_width], per_point=True)
        self.offset_head = mlp([cfg.local_width + g, *hw, 3], last_act=False)
        self.register_buffer("adjacency", _neighbours())

    def forward(self, points: torch.Tensor, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        """points B x T x N x 3 (normalised, see sparkle.points.normalise), mask B x T x N."""
        B, T, N, _ = points.shape
        m = mask[..., None].to(points.dtype)
        # 1. per-frame PointNet (masked max pool) on the frame's points about their centroid, the
        # trajectory signal (the centroids), biGRU
        local_in, centroid = centre_frames(points, mask)
        f = self.point_mlp(local_in)  # B T N c
        g_frame = (f + (m - 1) * 1e4).max(2).values  # B T c
        h, _ = self.gru(torch.cat([g_frame, self.traj_mlp(centroid)], -1))  # B T g
        transl = self.transl_head(h) + centroid * GROUND_PLANE.to(centroid)  # a residual on the centroid's ground position
        j_init = self.joint_head(h).reshape(B, T, NUM_JOINTS, 3) + transl[..., None, :]
        # 2. part labels per point
        logits = self.seg_head(f, h)  # B T N J+1
        label = logits.argmax(-1)
        # 3. point-aligned refinement: points about the translation and about their joint
        centred = points - transl[:, :, None]
        own = torch.gather(j_init, 2, label.clamp_max(NUM_JOINTS - 1)[..., None].expand(-1, -1, -1, 3)) - transl[:, :, None]
        local = self.local(torch.cat([centred, centred - own], -1))  # B T N w
        # label-wise max pooling: per joint, the max over its points (a scatter, not a B T N J w mask)
        slot = torch.where(mask, label, torch.full_like(label, NUM_JOINTS))  # padding joins the background
        w = local.shape[-1]
        pooled = local.new_zeros(B, T, NUM_JOINTS + 1, w).scatter_reduce(
            2, slot[..., None].expand(-1, -1, -1, w), local, reduce="amax", include_self=False)[:, :, :NUM_JOINTS]
        count = nn.functional.one_hot(slot, NUM_JOINTS + 1)[..., :NUM_JOINTS].sum(2).to(points.dtype)  # B T J
        # joints with fewer than 3 points borrow the mean of their tree neighbours' features
        neigh = (self.adjacency @ pooled) / self.adjacency.sum(1, keepdim=True).clamp_min(1)
        feat = torch.where(count[..., None] >= 3, pooled, neigh)
        delta = self.offset_head(torch.cat([feat, h[:, :, None].expand(-1, -1, NUM_JOINTS, -1)], -1))
        joints = j_init + delta
        return {"j_init": j_init, "joints": joints, "transl": transl + delta[:, :, 0], "part_logits": logits,
                "joint_feat": feat, "point_feat": f}


class SkeletonAnchorEstimator(nn.Module):
    def __init__(self, cfg: ModelConfig, m_j2a: np.ndarray):
        super().__init__()
        w = cfg.anchor_width
        self.register_buffer("m_j2a", torch.as_tensor(m_j2a, dtype=torch.float32))  # J x K
        self.anchor_enc = mlp([3, w // 4, w // 2, w])
        self.joint_enc = mlp([3 + cfg.local_width, w, w])
        self.anchor_id = nn.Parameter(torch.zeros(NUM_ANCHORS, w))  # which anchor / joint a token is
        self.joint_id = nn.Parameter(torch.zeros(NUM_JOINTS, w))
        nn.init.normal_(self.anchor_id, std=0.02)
        nn.init.normal_(self.joint_id, std=0.02)
        self.decoder = _decoder(w, cfg.decoder_layers, cfg)
        self.anchor_head = mlp([w, *cfg.head_widths, 3], last_act=False)
        self.seg_head = PointHead(cfg.point_width, w, cfg.seg_widths, NUM_ANCHORS + 1)

    def forward(self, point_feat, joints, joint_feat, transl) -> dict[str, torch.Tensor]:
        """point_feat B x T x N x c, joints B x T x J x 3, joint_feat B x T x J x w, transl B x T x 3."""
        B, T, N, _ = point_feat.shape
        a_init = torch.einsum("jk,btjc->btkc", self.m_j2a, joints)  # B T K 3
        q = (self.anchor_enc(a_init - transl[:, :, None]) + self.anchor_id).reshape(B * T, NUM_ANCHORS, -1)
        kv = (self.joint_enc(torch.cat([joints - transl[:, :, None], joint_feat], -1)) + self.joint_id).reshape(B * T, NUM_JOINTS, -1)
        z = self.decoder(q, kv)  # (B T) K w
        anchors = a_init + self.anchor_head(z).reshape(B, T, NUM_ANCHORS, 3)
        seg = self.seg_head(point_feat, z.max(1).values.reshape(B, T, -1))  # B T N K+1
        return {"a_init": a_init, "anchors": anchors, "anchor_logits": seg}


class SolverRefiner(nn.Module):
    """Pose (6D rotation per joint) and shape from the swing-twist initialisation and the Sparkle."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        w = cfg.solver_width
        self.pose_enc = mlp([9, w, w])
        self.sparkle_enc = mlp([3, w, w])
        self.query_id = nn.Parameter(torch.zeros(NUM_JOINTS + 1, w))  # 24 joint rotations + a shape token
        self.key_id = nn.Parameter(torch.zeros(NUM_JOINTS + NUM_ANCHORS, w))
        nn.init.normal_(self.query_id, std=0.02)
        nn.init.normal_(self.key_id, std=0.02)
        self.decoder = _decoder(w, cfg.solver_layers, cfg)
        self.pose_head = mlp([w, *cfg.head_widths, 6], last_act=False)
        self.shape_head = mlp([w, *cfg.head_widths, NUM_BETAS], last_act=False)

    def forward(self, R_init: torch.Tensor, joints: torch.Tensor, anchors: torch.Tensor, transl: torch.Tensor):
        """R_init B x T x J x 3 x 3 local rotations; joints, anchors, transl normalised; returns R, betas."""
        B, T = joints.shape[:2]
        q = self.pose_enc(R_init.reshape(B * T, NUM_JOINTS, 9))
        q = torch.cat([q, q.new_zeros(B * T, 1, q.shape[-1])], 1) + self.query_id
        kv = self.sparkle_enc(torch.cat([joints, anchors], 2).reshape(B * T, -1, 3) - transl.reshape(B * T, 1, 3)) + self.key_id
        z = self.decoder(q, kv)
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
        # rest pelvis = pelvis_template + pelvis_dirs @ betas: gives SMPL transl from a predicted pelvis
        self.register_buffer("pelvis_template", body.j_template[0].clone())
        self.register_buffer("pelvis_dirs", body.j_shapedirs[0].clone())  # 3 x S
        # the solver body's joints (for its optional joint loss); derived from the asset, not saved
        self.register_buffer("j_template", body.j_template.clone(), persistent=False)  # 24 x 3
        self.register_buffer("j_shapedirs", body.j_shapedirs[..., :NUM_BETAS].clone(), persistent=False)  # 24 x 3 x S
        self.register_buffer("parents", torch.as_tensor(PARENTS, dtype=torch.long), persistent=False)

    def forward(self, points: torch.Tensor, mask: torch.Tensor, ablate: frozenset = frozenset()) -> dict[str, torch.Tensor]:
        """points B x T x N x 3 normalised, mask B x T x N. `ablate` switches parts off at inference
        (the paper's Table 5): "offset" (PST's initial joints), "sae" (linear anchors J M_J2A),
        "refine" (the swing-twist pose, mean shape)."""
        out = self.perceive(points, mask, ablate)
        return out | self.solve(out["joints"], out["anchors"], out["transl"], ablate)

    def perceive(self, points: torch.Tensor, mask: torch.Tensor, ablate: frozenset = frozenset()) -> dict[str, torch.Tensor]:
        """PST and SAE: the Sparkle (joints B x T x J x 3, anchors B x T x K x 3, transl B x T x 3) and
        the heads' outputs."""
        out = self.pst(points, mask)
        if "offset" in ablate or not self.cfg.pst_offset:
            out.update(joints=out["j_init"], transl=out["j_init"][:, :, 0])
        out.update(self.sae(out["point_feat"], out["joints"], out["joint_feat"], out["transl"]))
        if "sae" in ablate or not self.cfg.sae_refine:
            out["anchors"] = out["a_init"]
        return out

    def solve(self, joints: torch.Tensor, anchors: torch.Tensor, transl: torch.Tensor,
              ablate: frozenset = frozenset()) -> dict[str, torch.Tensor]:
        """SSS: the swing-twist initialisation, then the learned refinement. joints B x T x J x 3,
        anchors B x T x K x 3, transl B x T x 3 -> R_init and rotations B x T x J x 3 x 3, betas B x 10,
        and in training the body's joints about its pelvis B x T x J x 3."""
        from sportcap.body.lbs import batch_rodrigues, blend_shapes, posed_joints
        from sportcap.body.swing_twist import solve_pose

        B, T = joints.shape[:2]
        J, A = joints.reshape(B * T, NUM_JOINTS, 3), anchors.reshape(B * T, NUM_ANCHORS, 3)
        if self.cfg.swing_twist_init:
            with torch.no_grad():  # analytic initialisation: no gradient through the solver
                go, bp, _, _ = solve_pose(J.detach(), A.detach(), self.rest_joints.expand(B * T, -1, -1),
                                          self.rest_anchors.expand(B * T, -1, -1), self.layout, self.anchor_weights)
                R_init = batch_rodrigues(torch.cat([go, bp], 1).reshape(-1, 3)).reshape(B, T, NUM_JOINTS, 3, 3)
        else:
            R_init = torch.eye(3, dtype=J.dtype, device=J.device).expand(B, T, NUM_JOINTS, 3, 3)
        R, betas = self.solver(R_init, joints, anchors, transl)
        if "refine" in ablate:
            R, betas = R_init, torch.zeros_like(betas)
        out = {"R_init": R_init, "rotations": R, "betas": betas}
        if self.training:  # the joint loss's input; capture and validation pose the whole body themselves
            rest = self.j_template + blend_shapes(betas, self.j_shapedirs)
            out["smpl_joints"] = posed_joints(R, rest, self.parents)
        return out


# Loss weights from the paper (sec. 3): PST lambda_1..3, SAE lambda_4..5, SSS lambda_6..7; plus deep
# supervision of the PST's initial joints (ours: it speeds up a short CPU training). The solver
# body's joints (forward kinematics, as the baseline is trained) are not in the paper: weight 0
# unless train.smpl_joints_weight sets it. From scratch at weight 1 the term outweighs the rotation
# MSE (Ang Err 96 deg after 500 steps, 24 without it; docs/sparkle_training.md).
LOSS_WEIGHTS = {"joints": 1.0, "joints_init": 0.5, "parts": 0.5, "transl": 1.0, "anchors": 1.0, "anchor_parts": 0.5,
                "pose": 1.0, "betas": 0.5, "smpl_joints": 0.0}
POSITION_UNIT_M = 0.1  # position losses in decimetres, so the paper's weights balance terms of like size


def position_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean Euclidean distance of ... x 3 points, in POSITION_UNIT_M (the paper's L2 term, unsquared:
    squared metres make the joint terms vanish beside the cross-entropies)."""
    return (pred - target).norm(dim=-1).mean() / POSITION_UNIT_M


def rotation_targets(batch: dict) -> torch.Tensor:
    """B x T x 24 x 3 x 3 ground-truth local rotations of a batch."""
    from sportcap.body.lbs import batch_rodrigues

    B, T = batch["mask"].shape[:2]
    return batch_rodrigues(torch.cat([batch["global_orient"], batch["body_pose"]], -1).reshape(-1, 3)).reshape(B, T, NUM_JOINTS, 3, 3)


def losses(out: dict, batch: dict) -> dict[str, torch.Tensor]:
    """The paper's losses on one batch of `sportcap.sparkle.data` windows (all terms, unweighted), and
    the solver body's joint term where the outputs carry it (a model in training mode)."""
    m = batch["mask"]
    ce = nn.functional.cross_entropy
    anchor_target = torch.where(batch["anchor"] >= 0, batch["anchor"], torch.full_like(batch["anchor"], NUM_ANCHORS))
    return {
        "joints": position_loss(out["joints"], batch["joints"]),
        "joints_init": position_loss(out["j_init"], batch["joints"]),
        "parts": ce(out["part_logits"][m], batch["part"][m]) if m.any() else out["part_logits"].sum() * 0,
        "transl": position_loss(out["transl"], batch["joints"][:, :, 0]),
        "anchors": position_loss(out["anchors"], batch["anchors"]),
        "anchor_parts": ce(out["anchor_logits"][m], anchor_target[m]) if m.any() else out["anchor_logits"].sum() * 0,
        "pose": nn.functional.mse_loss(out["rotations"], rotation_targets(batch)),
        "betas": nn.functional.mse_loss(out["betas"], batch["betas"]),
    } | ({"smpl_joints": position_loss(out["smpl_joints"], batch["joints"] - batch["joints"][:, :, :1])}
         if "smpl_joints" in out else {})


def total_loss(parts: dict[str, torch.Tensor], weights: dict[str, float] = LOSS_WEIGHTS) -> torch.Tensor:
    return sum(weights.get(k, 1.0) * v for k, v in parts.items())
