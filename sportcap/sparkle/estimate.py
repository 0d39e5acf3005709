"""Run a trained Sparkle on people's points: venue-frame points in, SMPL-format bodies out.

Shapes: B = people, T = window frames, N = points per frame (any count; sampled to 256).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from sportcap.body.lbs import matrix_to_axis_angle
from sportcap.body.skeleton import NUM_ANCHORS
from sportcap.sparkle.model import NUM_JOINTS, Sparkle
from sportcap.sparkle.points import farthest_point_sample, gather_points, normalise, trim, turn, view_azimuth, yaw_matrix

NUM_POINTS = 256  # the paper's farthest-point-sampled input size


@dataclass(frozen=True)
class BodyEstimate:
    """Per person per frame, venue frame (metres, radians axis-angle)."""

    joints: np.ndarray  # B x T x 24 x 3
    anchors: np.ndarray  # B x T x 32 x 3
    global_orient: np.ndarray  # B x T x 3
    body_pose: np.ndarray  # B x T x 69
    betas: np.ndarray  # B x 10
    transl: np.ndarray  # B x T x 3 (SMPL transl: pelvis = rest pelvis(betas) + transl)
    joint_confidence: np.ndarray  # B x T x 24 in [0, 1]


def prepare(points: torch.Tensor, mask: torch.Tensor, k: int = NUM_POINTS, sensor_xy: torch.Tensor | None = None):
    """Sample each frame to k points, normalise each window, trim unused padding; with sensor_xy
    (B x T x N x 2, the position of the sensor that saw each point) also the window's view azimuth
    over the sampled points (sparkle.points.view_azimuth), else None.

    points B x T x N x 3 venue frame, mask B x T x N -> (points B x T x k' x 3, mask, centre B x 3, view B).
    """
    prefix = bool((mask[..., 1:] <= mask[..., :-1]).all())  # valid points first in every row
    if points.shape[-2] > k or not prefix:
        idx, valid = farthest_point_sample(points, mask, min(k, points.shape[-2]))
        points, mask = gather_points(points, idx), valid
        sensor_xy = None if sensor_xy is None else gather_points(sensor_xy, idx)
    view = None if sensor_xy is None else view_azimuth(points, sensor_xy, mask)
    points, centre = normalise(points, mask)
    points, mask = trim(points, mask)
    return points, mask, centre, view


def joint_confidence(part_logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """B x T x N x 25 logits -> B x T x 24: 1 - exp(-n / 2), n = the soft count of points on the joint.

    A joint no point lands on is a guess from its neighbours and the window: confidence near 0;
    two or more points on it: above 0.6.
    """
    p = part_logits.softmax(-1)[..., :NUM_JOINTS] * mask[..., None]
    return 1 - torch.exp(-p.sum(2) / 2)


@torch.no_grad()
def estimate(model: torch.nn.Module, points: torch.Tensor, mask: torch.Tensor, refine: bool = True,
             smooth: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
             sensor_xy: torch.Tensor | None = None) -> BodyEstimate:
    """Bodies for B windows of venue-frame points (refine=False keeps the swing-twist pose).

    model: a Sparkle, or the direct-regression baseline (sparkle.baseline), which gives the SMPL
    body straight from the points: its joints are the body's, it has no anchors (NaN), no joint
    confidence (NaN) and no skeleton for the temporal step, so `smooth` and `refine` do not apply.

    sensor_xy: B x T x N x 2, where the sensor that saw each point stands (venue frame); a
    view-aligned model (ModelConfig.view_align) needs it, others ignore it. Such a model sees each
    window rotated about its centre so the view azimuth is 0, and its outputs are rotated back.

    smooth: the temporal step, B x T x 24 x 3 joints and B x T x 24 confidence -> adjusted joints
    (sparkle.temporal.smooth). It runs between the Sparkle and the solver, and each anchor moves
    with its joint, so the SMPL body is solved from the adjusted skeleton and agrees with it.
    """
    model.eval()
    align = model.cfg.view_align
    if align and sensor_xy is None:
        raise ValueError("this checkpoint is view-aligned: estimate needs each point's sensor position (sensor_xy)")
    pts, m, centre, view = prepare(points, mask, sensor_xy=sensor_xy if align else None)
    if align:
        pts = turn(yaw_matrix(-view), pts)
    B, T = m.shape[:2]
    if isinstance(model, Sparkle):
        out = model.perceive(pts, m)
        confidence = joint_confidence(out["part_logits"], m)
        if smooth is not None:
            j = out["joints"].double().cpu().numpy()
            moved = torch.as_tensor(smooth(j, confidence.cpu().numpy()) - j, dtype=out["joints"].dtype, device=out["joints"].device)
            out.update(joints=out["joints"] + moved, anchors=out["anchors"] + moved[:, :, model.layout.anchor_joints],
                       transl=out["transl"] + moved[:, :, 0])
        out.update(model.solve(out["joints"], out["anchors"], out["transl"]))
        R = out["rotations"] if refine else out["R_init"]
        anchors = out["anchors"]
    else:
        out = model(pts, m)
        R = out["rotations"]
        anchors = torch.full((B, T, NUM_ANCHORS, 3), float("nan"), dtype=pts.dtype)
        confidence = torch.full((B, T, NUM_JOINTS), float("nan"), dtype=pts.dtype)
    joints = out["joints"]
    if align:  # back to the venue's axes: positions, and the root rotation (the others are local)
        back = yaw_matrix(view)
        joints, anchors = turn(back, joints), turn(back, anchors)
        R = torch.cat([back[:, None, None] @ R[:, :, :1], R[:, :, 1:]], 2)
    aa = matrix_to_axis_angle(R.reshape(-1, 3, 3)).reshape(B, T, NUM_JOINTS * 3)
    betas = out["betas"]
    c = centre[:, None, None]
    joints, anchors = joints + c, anchors + c
    rest_pelvis = model.pelvis_template + betas @ model.pelvis_dirs[:, : betas.shape[1]].T  # B x 3
    transl = joints[:, :, 0] - rest_pelvis[:, None]
    f = lambda x: x.float().cpu().numpy()  # noqa: E731
    return BodyEstimate(f(joints), f(anchors), f(aa[..., :3]), f(aa[..., 3:]), f(betas), f(transl), f(confidence))
