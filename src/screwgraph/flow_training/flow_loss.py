"""The flow network's training loss (FlowBot3D's): the flow's mean squared error plus a direction term."""

from __future__ import annotations

import torch
from torch import nn

from screwgraph.perception.articulation_flow import MOVING_FLOW_MIN


def flow_loss(predicted: torch.Tensor, target: torch.Tensor, cosine_weight: float = 0.1) -> torch.Tensor:
    """FlowBot3D's loss: mean squared error of the normalised flow (summed over x, y, z, averaged over
    points), plus ``cosine_weight`` times the mean ``1 - cos`` on points whose true flow is at least
    :data:`~screwgraph.perception.articulation_flow.MOVING_FLOW_MIN` long."""
    mse = ((predicted - target) ** 2).sum(-1).mean()
    if cosine_weight == 0.0:
        return mse
    moving = target.norm(dim=-1) >= MOVING_FLOW_MIN
    if not moving.any():
        return mse
    cos = nn.functional.cosine_similarity(predicted[moving], target[moving], dim=-1, eps=1e-6)
    return mse + cosine_weight * (1.0 - cos).mean()
