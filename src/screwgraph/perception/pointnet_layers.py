"""The PointNet++ building blocks of the flow network (Qi et al. 2017): sampling, grouping, propagation.

Farthest point sampling picks the centres, each centre groups its nearest neighbours and a shared MLP
max-pools their offsets and features (:class:`SetAbstraction`); features go back to the finer level by
inverse-distance interpolation of the 3 nearest coarser points (:class:`FeaturePropagation`). The neighbour
indices depend only on the points, so they are computed once per cloud (:func:`point_geometry`) and reused
across training epochs.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import nn


def shared_mlp(widths: list[int], dims: int) -> nn.Sequential:
    """Shared MLP of 1x1 convolutions with batch norm and ReLU (``dims`` = 1 for (B, C, N), 2 for (B, C, M, K))."""
    conv, norm = (nn.Conv1d, nn.BatchNorm1d) if dims == 1 else (nn.Conv2d, nn.BatchNorm2d)
    layers: list[nn.Module] = []
    for c_in, c_out in zip(widths[:-1], widths[1:]):
        layers += [conv(c_in, c_out, 1, bias=False), norm(c_out), nn.ReLU(inplace=True)]
    return nn.Sequential(*layers)


def farthest_point_sampling(xyz: torch.Tensor, m: int) -> torch.Tensor:
    """Indices (B, m) of ``m`` points of ``xyz`` (B, N, 3) spread by farthest point sampling.

    Starts from the point farthest from the centroid, so the result is deterministic. The loop runs in
    numpy on CPU tensors (the same float32 arithmetic as torch, the same indices): each of its ``m`` steps
    is a few tiny operations, for which torch's per-call overhead dominates (see docs/design-measurements.md).
    """
    b, n, _ = xyz.shape
    if m >= n:
        return torch.arange(n, device=xyz.device).expand(b, n)
    if xyz.device.type != "cpu" or xyz.requires_grad:
        return _farthest_point_sampling_torch(xyz, m)
    points = xyz.numpy()
    x, y, z = (np.ascontiguousarray(points[..., k]) for k in range(3))
    idx = np.empty((b, m), dtype=np.int64)
    batch = np.arange(b)
    dist = np.full((b, n), np.inf, dtype=points.dtype)
    farthest = ((points - points.mean(axis=1, keepdims=True)) ** 2).sum(-1).argmax(-1)
    for i in range(m):
        idx[:, i] = farthest
        dx, dy, dz = (c - c[batch, farthest][:, None] for c in (x, y, z))
        np.minimum(dist, dx * dx + dy * dy + dz * dz, out=dist)  # summed in torch's order: (x + y) + z
        farthest = dist.argmax(-1)
    return torch.from_numpy(idx)


def _farthest_point_sampling_torch(xyz: torch.Tensor, m: int) -> torch.Tensor:
    b, n, _ = xyz.shape
    idx = torch.empty(b, m, dtype=torch.long, device=xyz.device)
    batch = torch.arange(b, device=xyz.device)
    dist = torch.full((b, n), float("inf"), device=xyz.device)
    farthest = ((xyz - xyz.mean(dim=1, keepdim=True)) ** 2).sum(-1).argmax(-1)
    for i in range(m):
        idx[:, i] = farthest
        dist = torch.minimum(dist, ((xyz - xyz[batch, farthest][:, None]) ** 2).sum(-1))
        farthest = dist.argmax(-1)
    return idx


def gather_points(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``x`` (B, N, C) at ``idx`` (B, ...) -> (B, ..., C), as one flat index_select (faster than gather)."""
    b, n, c = x.shape
    offset = (torch.arange(b, device=x.device) * n).view(b, *([1] * (idx.dim() - 1)))
    return x.reshape(b * n, c).index_select(0, (idx + offset).reshape(-1)).reshape(*idx.shape, c)


def nearest_points(query: torch.Tensor, points: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Distances and indices (B, Q, k) of the ``k`` nearest of ``points`` (B, N, 3) to each query (B, Q, 3)."""
    return torch.cdist(query, points).topk(min(k, points.shape[1]), dim=-1, largest=False)


def interpolate_features(features: torch.Tensor, idx: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Weighted sum over the last axis of ``idx``/``weight`` (B, Q, 3) of ``features`` (B, N, C) -> (B, Q, C)."""
    out = weight[..., 0:1] * gather_points(features, idx[..., 0])
    for j in range(1, idx.shape[-1]):
        out = out + weight[..., j:j + 1] * gather_points(features, idx[..., j])
    return out


def inverse_distance_weights(dist: torch.Tensor) -> torch.Tensor:
    weights = 1.0 / (dist + 1e-8)
    return weights / weights.sum(-1, keepdim=True)


class PointGeometry(NamedTuple):
    """Everything about a batch of clouds that does not depend on the weights: sampled centres, their
    neighbourhoods and the interpolation back to finer levels. It is invariant under rotations and
    reflections of the input, so training can compute it once per sample (see :func:`point_geometry`)."""

    centres1: torch.Tensor  # (B, M1) indices of SA1's centres among the points
    knn1: torch.Tensor  # (B, M1, K) their neighbours among the points
    centres2: torch.Tensor  # (B, M2) indices of SA2's centres among SA1's centres
    knn2: torch.Tensor  # (B, M2, K) their neighbours among SA1's centres
    up1_idx: torch.Tensor  # (B, M1, 3) the 3 nearest SA2 centres of each SA1 centre
    up1_weight: torch.Tensor  # (B, M1, 3) inverse-distance weights
    up0_idx: torch.Tensor  # (B, N, 3) the 3 nearest SA1 centres of each point
    up0_weight: torch.Tensor  # (B, N, 3)

    def select(self, rows) -> "PointGeometry":
        return PointGeometry(*(t[rows] for t in self))


@torch.no_grad()
def point_geometry(points_norm: torch.Tensor, m1: int = 128, m2: int = 32, k: int = 16) -> PointGeometry:
    """Farthest-point centres, kNN groups and 3-NN interpolation of normalised clouds (B, N, 3)."""
    centres1 = farthest_point_sampling(points_norm, m1)
    xyz1 = gather_points(points_norm, centres1)
    knn1 = nearest_points(xyz1, points_norm, k)[1]
    centres2 = farthest_point_sampling(xyz1, m2)
    xyz2 = gather_points(xyz1, centres2)
    knn2 = nearest_points(xyz2, xyz1, k)[1]
    d1, up1 = nearest_points(xyz1, xyz2, 3)
    d0, up0 = nearest_points(points_norm, xyz1, 3)
    return PointGeometry(centres1, knn1, centres2, knn2, up1, inverse_distance_weights(d1), up0,
                         inverse_distance_weights(d0))


class SetAbstraction(nn.Module):
    """PointNet++ set abstraction with kNN grouping: a shared MLP on each neighbour's offset from its
    centre (and its features), max-pooled over the neighbours."""

    def __init__(self, widths: list[int]):
        super().__init__()
        self.mlp = shared_mlp(widths, dims=2)

    def forward(self, xyz, features, centres_idx, knn_idx):
        centres = gather_points(xyz, centres_idx)  # (B, M, 3)
        grouped = gather_points(xyz, knn_idx) - centres[:, :, None]  # (B, M, K, 3)
        if features is not None:
            grouped = torch.cat([grouped, gather_points(features, knn_idx)], dim=-1)
        pooled = self.mlp(grouped.permute(0, 3, 1, 2)).max(dim=-1).values  # (B, C, M)
        return centres, pooled.transpose(1, 2)


class FeaturePropagation(nn.Module):
    """PointNet++ feature propagation: coarse features interpolated to the fine points from their 3
    nearest coarse points, concatenated with the fine points' own features, then a shared MLP."""

    def __init__(self, widths: list[int]):
        super().__init__()
        self.mlp = shared_mlp(widths, dims=1)

    def forward(self, features_coarse, features_fine, idx, weight):
        interpolated = interpolate_features(features_coarse, idx, weight)
        return self.mlp(torch.cat([interpolated, features_fine], dim=-1).transpose(1, 2)).transpose(1, 2)
