"""Network input: farthest point sampling to a fixed count, and the per-window normalisation.

Shapes: B = windows (people), T = frames, N = points per frame before sampling, k = after.
"""

from __future__ import annotations

import torch


def farthest_point_sample(points: torch.Tensor, mask: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Indices of k points per row by farthest point sampling, and which of them are real.

    Written by hand because torch has no FPS (torch-cluster's needs a compiled extension): batched
    over rows, k steps of O(N). Rows with fewer than k points return all of them first and are
    padded with repeats marked invalid. Deterministic: each row starts at its first valid point.

    Args:
        points: ... x N x 3; mask: ... x N (bool).
    Returns:
        index ... x k (long, into N), valid ... x k (bool).
    """
    lead = points.shape[:-2]
    p = points.reshape(-1, points.shape[-2], 3)
    m = mask.reshape(-1, mask.shape[-1])
    R, N = m.shape
    dist = torch.where(m, torch.full((R, N), float("inf"), dtype=p.dtype, device=p.device), torch.full((R, N), -1.0, dtype=p.dtype, device=p.device))
    cur = m.to(torch.int8).argmax(1)  # first valid point (0 for empty rows)
    index = torch.empty(R, k, dtype=torch.long, device=p.device)
    rows = torch.arange(R, device=p.device)
    for i in range(k):
        index[:, i] = cur
        d = ((p - p[rows, cur][:, None]) ** 2).sum(-1)
        dist = torch.where(m, torch.minimum(dist, d), dist)
        cur = dist.argmax(1)
    valid = torch.arange(k, device=p.device)[None] < m.sum(1, keepdim=True)
    return index.reshape(*lead, k), valid.reshape(*lead, k)


def gather_points(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """x ... x N (x C), index ... x k -> ... x k (x C)."""
    if x.dim() == index.dim():
        return torch.gather(x, -1, index)
    return torch.gather(x, -2, index[..., None].expand(*index.shape, x.shape[-1]))


def normalise(points: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Centre each window on its points' mean ground position; heights stay above the ground.

    Args:
        points: B x T x N x 3 (venue frame, z up, ground at 0); mask: B x T x N.
    Returns:
        normalised points B x T x N x 3 (padding zeroed) and the offset B x 3 that was subtracted
        (add it back to anything the network predicts).
    """
    m = mask[..., None].to(points.dtype)
    centre = (points * m).sum((1, 2)) / m.sum((1, 2)).clamp_min(1)
    centre = centre * torch.tensor([1.0, 1.0, 0.0], dtype=points.dtype, device=points.device)
    return (points - centre[:, None, None]) * m, centre


def view_azimuth(points: torch.Tensor, sensor_xy: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The direction a window is seen from: the azimuth (radians) of the mean of the unit ground-plane
    vectors from each valid point to the sensor that saw it (each point votes for its sensor).

    Args:
        points: B x T x N x 3; sensor_xy: B x T x N x 2 (the seeing sensor's position, same frame);
        mask: B x T x N.
    Returns:
        B azimuths; 0 for a window without points.
    """
    d = sensor_xy.to(points.dtype) - points[..., :2]
    d = d / d.norm(dim=-1, keepdim=True).clamp_min(1e-6) * mask[..., None].to(points.dtype)
    s = d.sum((1, 2))
    return torch.atan2(s[:, 1], s[:, 0])


def yaw_matrix(yaw: torch.Tensor) -> torch.Tensor:
    """B angles (radians) -> B x 3 x 3 rotations about the vertical."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    R = torch.zeros(*yaw.shape, 3, 3, dtype=yaw.dtype, device=yaw.device)
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1
    return R


def turn(R: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """B x 3 x 3 rotations applied to B x ... x 3 vectors."""
    return torch.einsum("bij,b...j->b...i", R, x)


def trim(points: torch.Tensor, mask: torch.Tensor, *others: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Drop padding columns no row uses (valid points come first in each row): the batch's N
    becomes its largest point count, which is most of the network's cost on sparse players."""
    n = max(int(mask.sum(-1).max()), 1)
    return (points[..., :n, :], mask[..., :n], *(o[..., :n] for o in others))
