"""The direct-regression baseline (LiveHPS-style): points -> PointNet -> biGRU -> SMPL parameters.

No skeleton, no anchors, no solver: what a first attempt at LiDAR mocap looks like, trained on
the same data with the same budget as Sparkle so the comparison isolates the method. Joints come
from the predicted rotations by forward kinematics on the predicted shape.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from sportcap.body.lbs import blend_shapes, posed_joints
from sportcap.body.skeleton import NUM_BETAS, NUM_JOINTS, PARENTS
from sportcap.errors import ConfigError
from sportcap.sparkle.model import GROUND_PLANE, centre_frames, mlp, rotation_6d


@dataclass(frozen=True)
class BaselineConfig:
    point_width: int = 256
    traj_width: int = 32
    gru_width: int = 192
    head_widths: tuple[int, ...] = (256, 128)
    view_align: bool = False  # as Sparkle's (sparkle.model.ModelConfig)

    @staticmethod
    def from_dict(d: dict) -> BaselineConfig:
        names = set(BaselineConfig.__dataclass_fields__)
        bad = sorted(set(d) - names)
        if bad:
            raise ConfigError(f"model: unknown key {bad[0]!r} (known: {', '.join(sorted(names))})")
        return BaselineConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


class DirectRegression(nn.Module):
    def __init__(self, cfg: BaselineConfig, body_data):
        super().__init__()
        from sportcap.body.model import BodyModel

        self.cfg = cfg
        self.point_mlp = mlp([3, 64, 128, cfg.point_width], per_point=True)
        self.traj_mlp = mlp([3, 64, cfg.traj_width])
        self.gru = nn.GRU(cfg.point_width + cfg.traj_width, cfg.gru_width, batch_first=True, bidirectional=True)
        g = 2 * cfg.gru_width
        self.pose_head = mlp([g, *cfg.head_widths, NUM_JOINTS * 6], last_act=False)
        self.transl_head = mlp([g, *cfg.head_widths, 3], last_act=False)
        self.shape_head = mlp([g, *cfg.head_widths, NUM_BETAS], last_act=False)
        body = BodyModel(body_data)
        self.register_buffer("j_template", body.j_template.clone())  # 24 x 3
        self.register_buffer("j_shapedirs", body.j_shapedirs[..., :NUM_BETAS].clone())  # 24 x 3 x S
        self.register_buffer("parents", torch.as_tensor(PARENTS, dtype=torch.long))
        self.register_buffer("pelvis_template", body.j_template[0].clone())
        self.register_buffer("pelvis_dirs", body.j_shapedirs[0, :, :NUM_BETAS].clone())

    def forward(self, points: torch.Tensor, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        """points B x T x N x 3 (normalised), mask B x T x N -> rotations, betas, joints, transl."""
        B, T = points.shape[:2]
        m = mask[..., None].to(points.dtype)
        local_in, centroid = centre_frames(points, mask)  # the same input as Sparkle's PST
        f = (self.point_mlp(local_in) + (m - 1) * 1e4).max(2).values
        h, _ = self.gru(torch.cat([f, self.traj_mlp(centroid)], -1))
        R = rotation_6d(self.pose_head(h).reshape(B, T, NUM_JOINTS, 6))
        betas = self.shape_head(h).mean(1)
        pelvis = self.transl_head(h) + centroid * GROUND_PLANE.to(centroid)  # B x T x 3
        rest = self.j_template + blend_shapes(betas, self.j_shapedirs)  # B x 24 x 3
        joints = posed_joints(R, rest, self.parents) + pelvis[:, :, None]
        return {"rotations": R, "betas": betas, "joints": joints, "transl": pelvis}


def losses(out: dict, batch: dict) -> dict[str, torch.Tensor]:
    """Same pose / shape / joint / translation terms as Sparkle's (sparkle.model.losses)."""
    from sportcap.sparkle.model import position_loss, rotation_targets

    return {
        "joints": position_loss(out["joints"], batch["joints"]),
        "transl": position_loss(out["transl"], batch["joints"][:, :, 0]),
        "pose": nn.functional.mse_loss(out["rotations"], rotation_targets(batch)),
        "betas": nn.functional.mse_loss(out["betas"], batch["betas"]),
    }
