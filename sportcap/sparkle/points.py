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


def trim(points: torch.Tensor, mask: torch.Tensor, *others: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Drop padding columns no row uses (valid points come first in each row): the batch's N
    becomes its largest point count, which is most of the network's cost on sparse players."""
    n = max(int(mask.sum(-1).max()), 1)
    return (points[..., :n, :], mask[..., :n], *(o[..., :n] for o in others))
