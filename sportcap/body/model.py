"""The body model as a torch module: SMPL's inputs in, vertices, joints and joint transforms out."""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from sportcap.atomic import NPZ_ERRORS
from sportcap.body import asset
from sportcap.body.asset import BodyModelData
from sportcap.body.lbs import batch_rodrigues, pose_shaped, posed_joints, shape
from sportcap.body.skeleton import NUM_JOINTS


@dataclass
class BodyOutput:
    """vertices B x V x 3, joints B x 24 x 3, transforms B x 24 x 4 x 4 (world, per joint)."""

    vertices: torch.Tensor
    joints: torch.Tensor
    transforms: torch.Tensor


class BodyModel(torch.nn.Module):
    """SMPL-format body: `global_orient (B,3)`, `body_pose (B,69)`, `betas (B,S)`, `transl (B,3)`.

    Any input left out is zero; batch size comes from the inputs given. Float32 by default;
    `.double()` / `.to(device)` move it like any module.
    """

    def __init__(self, data: BodyModelData):
        super().__init__()
        self.data = data
        reg = data.j_regressor
        t = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)  # noqa: E731
        self.register_buffer("v_template", t(data.v_template))
        self.register_buffer("shapedirs", t(data.shapedirs))
        self.register_buffer("j_template", t(reg @ data.v_template))
        self.register_buffer("j_shapedirs", t(np.einsum("jv,vks->jks", reg, data.shapedirs)))
        self.register_buffer("weights", t(data.weights))
        self.register_buffer("posedirs", t(data.posedirs) if data.posedirs is not None else None)
        self.register_buffer("parents", torch.as_tensor(data.parents, dtype=torch.long))
        self.register_buffer("faces", torch.as_tensor(data.faces, dtype=torch.long))
        self.num_betas = int(data.shapedirs.shape[2])

    @property
    def num_vertices(self) -> int:
        return int(self.v_template.shape[0])

    def forward(
        self,
        global_orient: torch.Tensor | None = None,
        body_pose: torch.Tensor | None = None,
        betas: torch.Tensor | None = None,
        transl: torch.Tensor | None = None,
    ) -> BodyOutput:
        given = [x for x in (global_orient, body_pose, betas, transl) if x is not None]
        B = given[0].shape[0] if given else 1
        ref = self.v_template
        z = lambda n: torch.zeros(B, n, dtype=ref.dtype, device=ref.device)  # noqa: E731
        global_orient = z(3) if global_orient is None else global_orient
        body_pose = z(3 * (NUM_JOINTS - 1)) if body_pose is None else body_pose
        betas = z(self.num_betas) if betas is None else betas
        if betas.shape[1] < self.num_betas:  # fewer coefficients than the model: pad with the mean
            betas = torch.cat([betas, z(self.num_betas - betas.shape[1])], dim=1)
        betas = betas[:, : self.num_betas]
        return self.forward_shaped(self.shaped(betas), global_orient, body_pose, transl)

    def shaped(self, betas: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """B x S betas to (shaped T-pose vertices B x V x 3, rest joints B x 24 x 3): reusable across poses."""
        return shape(betas, self.v_template, self.shapedirs[..., : betas.shape[1]], self.j_template, self.j_shapedirs[..., : betas.shape[1]])

    def forward_shaped(self, shaped, global_orient: torch.Tensor, body_pose: torch.Tensor, transl: torch.Tensor | None = None) -> BodyOutput:
        """Pose bodies whose shape was computed once by `shaped` (the simulator poses them every 20 ms)."""
        v_shaped, j_rest = shaped
        B = global_orient.shape[0]
        pose = torch.cat([global_orient, body_pose], dim=1).reshape(B, NUM_JOINTS, 3)
        verts, joints, world = pose_shaped(v_shaped, j_rest, pose, self.parents, self.weights, self.posedirs)
        if transl is not None:
            verts = verts + transl[:, None]
            joints = joints + transl[:, None]
            world = world.clone()
            world[:, :, :3, 3] += transl[:, None]
        return BodyOutput(verts, joints, world)

    def rest_joints(self, betas: torch.Tensor) -> torch.Tensor:
        """B x S betas to B x 24 x 3 T-pose joints."""
        return self.j_template + torch.einsum("bs,jks->bjk", betas[:, : self.num_betas], self.j_shapedirs[..., : betas.shape[1]])

    def posed_joints(self, global_orient: torch.Tensor, body_pose: torch.Tensor, betas: torch.Tensor, pelvis: torch.Tensor) -> torch.Tensor:
        """Joints only, no mesh: global_orient B x T x 3, body_pose B x T x 69, betas B x S and
        the pelvis's position B x T x 3 -> B x T x 24 x 3, in the inputs' dtype (forward kinematics
        on the rest joints: what joint motion needs, at a fraction of the mesh's cost)."""
        B, T = global_orient.shape[:2]
        R = batch_rodrigues(torch.cat([global_orient, body_pose], -1).reshape(-1, 3)).reshape(B, T, NUM_JOINTS, 3, 3)
        rest = self.rest_joints(betas.to(self.j_template.dtype)).to(global_orient.dtype)
        return posed_joints(R, rest, self.parents) + pelvis[:, :, None]

    def rest_vertices(self, betas: torch.Tensor) -> torch.Tensor:
        """B x S betas to B x V x 3 T-pose vertices."""
        return self.shaped(betas[:, : self.num_betas])[0]


@lru_cache(maxsize=4)
def _load_data(path: str) -> BodyModelData:
    if path.endswith(".pkl") or not _is_sportcap_asset(path):
        from sportcap.body import smpl_file

        return smpl_file.read(path)
    return asset.read(path)


def _is_sportcap_asset(path: str) -> bool:
    try:
        with np.load(path, allow_pickle=False) as z:
            return "format_version" in z.files
    except NPZ_ERRORS:
        return True  # let asset.read report the problem with its own message


def load_body_model(path: str | os.PathLike | None = None) -> BodyModel:
    """The default anny-derived model, or a user's sportcap asset or official SMPL .npz / .pkl."""
    return BodyModel(_load_data(str(path or asset.DEFAULT_ASSET)))
