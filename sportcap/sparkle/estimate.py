"""Run a trained Sparkle on people's points: venue-frame points in, SMPL-format bodies out.

Shapes: B = people, T = window frames, N = points per frame (any count; sampled to 256).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from sportcap.body.lbs import matrix_to_axis_angle, rotation_mean
from sportcap.body.skeleton import MIRROR, NUM_ANCHORS
from sportcap.sparkle.model import NUM_JOINTS, Sparkle
from sportcap.sparkle.points import (
    farthest_point_sample,
    gather_points,
    normalise,
    trim,
    turn,
    view_azimuth,
    yaw_matrix,
)

NUM_POINTS = 256  # the paper's farthest-point-sampled input size
# The mirror pass reflects the network's input y -> -y: a view-aligned window's sensors stay on +x,
# and training saw mirrored motions, so the mirror image is as likely an input as the window.
FLIP_WORLD = torch.diag(torch.tensor([1.0, -1.0, 1.0]))
FLIP_BODY = torch.diag(torch.tensor([-1.0, 1.0, 1.0]))  # x is the subject's left in SMPL's body frame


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
    rotations: np.ndarray  # B x T x 24 x 3 x 3: global_orient and body_pose as matrices


def cpu_has_bf16() -> bool:
    """Whether this CPU has bfloat16 matrix instructions (AVX512-BF16 or AMX), without which
    bfloat16 autocast is emulated and several times slower than float32. torch exposes the test
    only privately; where it is missing, assume it has them."""
    check = [getattr(torch.cpu, n, None) for n in ("_is_avx512_bf16_supported", "_is_amx_tile_supported")]
    return any(f() for f in check if f is not None) or all(f is None for f in check)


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


def with_mirror(points: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """B windows -> 2B: the windows, then their mirror images (y -> -y), for one forward call.

    points B x T x N x 3, mask B x T x N -> 2B x T x N x 3, 2B x T x N.
    """
    return torch.cat([points, points @ FLIP_WORLD.to(points)]), torch.cat([mask, mask])


def unmirror(joints: torch.Tensor, R: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A mirror image's body (input points y -> -y) as the original's: left and right joints swap,
    positions reflect back, the root rotation R0 becomes F_w R0 F_b and each local one F_b R F_b
    (F_w: y -> -y in the window, F_b: x -> -x in the body; axis-angle (x, y, z) -> (x, -y, -z)).

    joints ... x 24 x 3, R ... x 24 x 3 x 3 (root global, the rest local) -> the same shapes.
    """
    Fw, Fb = FLIP_WORLD.to(R), FLIP_BODY.to(R)
    R = R[..., MIRROR, :, :]
    return joints[..., MIRROR, :] @ Fw, torch.cat([Fw @ R[..., :1, :, :] @ Fb, Fb @ R[..., 1:, :, :] @ Fb], -3)


def mirror_average(joints: torch.Tensor, R: torch.Tensor, *per_joint: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Outputs of a batch of 2B windows, B windows then their mirror images, as B: joints averaged
    with the mirror's mapped back (unmirror), rotations by their chordal mean, and any other ...
    x 24 (x C) per-joint values (confidences) averaged with the mirror's, left and right swapped.

    joints 2B x T x 24 x 3, R 2B x T x 24 x 3 x 3 -> joints B x T x 24 x 3, R B x T x 24 x 3 x 3, ...
    """
    B = joints.shape[0] // 2
    j_m, R_m = unmirror(joints[B:], R[B:])
    rest = tuple((x[:B] + x[B:][:, :, MIRROR]) / 2 for x in per_joint)
    return ((joints[:B] + j_m) / 2, rotation_mean(R[:B], R_m), *rest)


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
             sensor_xy: torch.Tensor | None = None, mirror: bool = False, bf16: bool = False) -> BodyEstimate:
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

    mirror: also run each window's mirror image (in the same batch) and average the two bodies
    (mirror_average; betas averaged, anchors those of the window itself, moved with their joints):
    twice the network's work for a test-time average. The anchors have no mirror partners (the 32
    are not a symmetric set), so they are not averaged.

    bf16: run the Sparkle's perception (PST and SAE, the matrix products that take most of the
    time) under bfloat16 autocast, its outputs back in the points' dtype; the solver stays float32
    (its SVDs have no bfloat16 kernels). Faster only on CPUs with bfloat16 instructions.
    """
    model.eval()
    align = model.cfg.view_align
    if align and sensor_xy is None:
        raise ValueError("this checkpoint is view-aligned: estimate needs each point's sensor position (sensor_xy)")
    pts, m, centre, view = prepare(points, mask, sensor_xy=sensor_xy if align else None)
    if align:
        pts = turn(yaw_matrix(-view), pts)
    B, T = m.shape[:2]
    if mirror:
        pts, m = with_mirror(pts, m)
    if isinstance(model, Sparkle):
        with torch.autocast(pts.device.type, dtype=torch.bfloat16, enabled=bf16):
            out = model.perceive(pts, m)
        out = {k: v.to(pts.dtype) if v.is_floating_point() else v for k, v in out.items()}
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
        anchors = torch.full((len(pts), T, NUM_ANCHORS, 3), float("nan"), dtype=pts.dtype, device=pts.device)
        confidence = torch.full((len(pts), T, NUM_JOINTS), float("nan"), dtype=pts.dtype, device=pts.device)
    joints, betas = out["joints"], out["betas"]
    if mirror:
        j_self = joints[:B]
        joints, R, confidence = mirror_average(joints, R, confidence)
        anchors = anchors[:B] + (joints - j_self)[:, :, model.layout.anchor_joints] if isinstance(model, Sparkle) else anchors[:B]
        betas = (betas[:B] + betas[B:]) / 2
    if align:  # back to the venue's axes: positions, and the root rotation (the others are local)
        back = yaw_matrix(view)
        joints, anchors = turn(back, joints), turn(back, anchors)
        R = torch.cat([back[:, None, None] @ R[:, :, :1], R[:, :, 1:]], 2)
    aa = matrix_to_axis_angle(R.reshape(-1, 3, 3)).reshape(B, T, NUM_JOINTS * 3)
    c = centre[:, None, None]
    joints, anchors = joints + c, anchors + c
    rest_pelvis = model.pelvis_template + betas @ model.pelvis_dirs[:, : betas.shape[1]].T  # B x 3
    transl = joints[:, :, 0] - rest_pelvis[:, None]
    f = lambda x: x.float().cpu().numpy()  # noqa: E731
    return BodyEstimate(f(joints), f(anchors), f(aa[..., :3]), f(aa[..., 3:]), f(betas), f(transl), f(confidence), f(R))
