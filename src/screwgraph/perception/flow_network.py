"""The articulation-flow network of the paper's "Initialization" section: FlowBot3D's idea, camera frame.

Usage:
    from screwgraph.perception.flow_network import load_flow_network, predict_flow
    flow_cam = predict_flow(points_cam)            # (N, 3) points of the masked part, OpenCV camera frame
    network = load_flow_network()                  # the committed weights, src/screwgraph/data/flow_network.pt
    flow_cam = network.predict_flow(points_cam)    # the same, with a network of your choice

Given the points of one masked part in the camera frame, :class:`FlowNetwork` predicts each point's
articulation flow in the same frame: the direction in which the point moves when the part starts to
open, scaled so that the fastest point of the part has flow 1 (FlowBot3D's normalised flow; see
:mod:`~screwgraph.perception.articulation_flow` for its definition). The paper predicts the flow in the
camera frame rather than a world frame so that it works for objects in any pose.

Architecture: a compact PointNet++ (Qi et al. 2017), the backbone FlowBot3D uses, shrunk to 133 k
parameters so that it trains in minutes on a CPU:

* SA1: 128 centres by farthest point sampling, 16 nearest neighbours each, a shared MLP on their offsets
  (3 -> 32 -> 32 -> 64), max-pooled;
* SA2: 32 centres, 16 neighbours among SA1's centres, MLP on offsets and SA1 features (67 -> 64 -> 64 -> 128);
* global: MLP on every SA2 centre (131 -> 128 -> 192), max-pooled;
* the global feature is appended to every SA2 centre (MLP 320 -> 128), then propagated back to SA1 and
  to every point by inverse-distance interpolation of the 3 nearest coarser points, concatenated with
  that level's own features (SA1's, the point's coordinates), each followed by an MLP (192 -> 96,
  99 -> 64 -> 64);
* a per-point linear head (64 -> 3).

Input points are normalised first (centred, scaled into the unit ball; orientation kept): see
:func:`~screwgraph.perception.articulation_flow.normalise_points`. The flow is scale- and translation-free,
so the network's output needs no un-normalising. Loss (FlowBot3D): the mean squared error of the
normalised flow, plus ``cosine_weight`` times the mean ``1 - cos`` between predicted and true flow on
the moving points (:func:`~screwgraph.flow_training.flow_loss.flow_loss`, on the training side).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from screwgraph.errors import InputError
from screwgraph.perception.articulation_flow import normalise_points
from screwgraph.perception.pointnet_layers import (
    FeaturePropagation,
    PointGeometry,
    SetAbstraction,
    interpolate_features,
    inverse_distance_weights,
    nearest_points,
    point_geometry,
    shared_mlp,
)

#: The committed weights.
DEFAULT_WEIGHTS_PATH = Path(__file__).resolve().parent.parent / "data" / "flow_network.pt"
#: Points the network is run on; larger clouds are subsampled and the flow interpolated back.
NETWORK_POINTS = 512


class FlowNetwork(nn.Module):
    """Per-point articulation flow (B, N, 3) of normalised points (B, N, 3); see the module docstring.

    With ``part_indicator`` each point also carries one input feature, 1 on the clicked part and 0 on
    the context around it (:class:`~screwgraph.flow_training.flow_dataset.FlowDatasetConfig`'s
    ``context_fraction``); SA1's and the last propagation's MLPs take it with the coordinates.
    ``context_points`` is how many of the :data:`NETWORK_POINTS` input points are context (0 without).
    """

    def __init__(self, part_indicator: bool = False, context_points: int = 0):
        super().__init__()
        if not 0 <= context_points < NETWORK_POINTS or (context_points and not part_indicator):
            raise InputError(f"context_points must be in [0, {NETWORK_POINTS}) and needs part_indicator, "
                             f"got {context_points}")
        self.part_indicator, self.context_points = bool(part_indicator), int(context_points)
        extra = 1 if part_indicator else 0
        self.sa1 = SetAbstraction([3 + extra, 32, 32, 64])
        self.sa2 = SetAbstraction([3 + 64, 64, 64, 128])
        self.global_mlp = shared_mlp([3 + 128, 128, 192], dims=1)
        self.fuse_global = shared_mlp([192 + 128, 128], dims=1)
        self.fp1 = FeaturePropagation([128 + 64, 96])
        self.fp0 = FeaturePropagation([96 + 3 + extra, 64, 64])
        self.head = nn.Conv1d(64, 3, 1)

    def forward(self, points_norm: torch.Tensor, geometry: PointGeometry | None = None,
                is_part: torch.Tensor | None = None) -> torch.Tensor:
        """``is_part`` (B, N) bool: which points are on the part (default: all); ignored without
        ``part_indicator``."""
        g = point_geometry(points_norm) if geometry is None else geometry
        fine, features = points_norm, None
        if self.part_indicator:
            features = (torch.ones(points_norm.shape[:2], dtype=points_norm.dtype) if is_part is None
                        else is_part.to(points_norm.dtype))[..., None]
            fine = torch.cat([points_norm, features], dim=-1)
        xyz1, f1 = self.sa1(points_norm, features, g.centres1, g.knn1)
        xyz2, f2 = self.sa2(xyz1, f1, g.centres2, g.knn2)
        glob = self.global_mlp(torch.cat([xyz2, f2], dim=-1).transpose(1, 2)).max(dim=-1).values  # (B, C)
        f2 = torch.cat([glob[:, None].expand(-1, f2.shape[1], -1), f2], dim=-1)
        f2 = self.fuse_global(f2.transpose(1, 2)).transpose(1, 2)
        f1 = self.fp1(f2, f1, g.up1_idx, g.up1_weight)
        f0 = self.fp0(f1, fine, g.up0_idx, g.up0_weight)
        return self.head(f0.transpose(1, 2)).transpose(1, 2)

    def predict_flow(self, points_cam: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Normalised flow (N, 3) in the camera frame of the masked part's points ``points_cam`` (N, 3).

        Clouds larger than :data:`NETWORK_POINTS` are subsampled (by ``rng``, default seed 0, so the result
        is repeatable) and the flow is interpolated back to every point from its 3 nearest subsampled
        neighbours. Raises ``InputError`` for fewer than 16 points or non-finite values.
        """
        points_cam = np.asarray(points_cam, dtype=float)
        if points_cam.ndim != 2 or points_cam.shape[1] != 3 or len(points_cam) < 16:
            raise InputError(f"points_cam must be an (N, 3) array with N >= 16, got shape {points_cam.shape}")
        points_norm, _, _ = normalise_points(points_cam)
        rng = np.random.default_rng(0) if rng is None else rng
        subset = (np.arange(len(points_norm)) if len(points_norm) <= NETWORK_POINTS
                  else np.sort(rng.choice(len(points_norm), NETWORK_POINTS, replace=False)))
        was_training = self.training
        self.eval()
        with torch.no_grad():
            sub = torch.as_tensor(points_norm[subset], dtype=torch.float32)[None]
            flow_sub = self(sub)
            if len(subset) < len(points_norm):
                full = torch.as_tensor(points_norm, dtype=torch.float32)[None]
                dist, idx = nearest_points(full, sub, 3)
                flow_sub = interpolate_features(flow_sub, idx, inverse_distance_weights(dist))
        self.train(was_training)
        return flow_sub[0].numpy().astype(float)

    def predict_flow_batch(self, clouds_cam: list[np.ndarray],
                           contexts_cam: list[np.ndarray] | None = None) -> list[np.ndarray]:
        """:meth:`predict_flow` of several clouds of the same size (at most :data:`NETWORK_POINTS` points
        each, so none is subsampled) in one forward pass.

        Each cloud is normalised on its own and the network treats the samples of a batch independently
        (batch norm runs on its running statistics in evaluation mode), so the result equals calling
        :meth:`predict_flow` on each cloud, at less cost than one pass per cloud. ``contexts_cam``: for a network with ``part_indicator``, one cloud of
        context points per part cloud (all of one size), normalised together with it and marked as context;
        only the part points' flow is returned. Raises ``InputError`` for clouds of different sizes, of
        more than ``NETWORK_POINTS`` or fewer than 16 points (part and context together).
        """
        clouds = [np.asarray(c, dtype=float) for c in clouds_cam]
        if not clouds:
            return []
        contexts = [np.zeros((0, 3))] * len(clouds) if contexts_cam is None else \
            [np.asarray(c, dtype=float).reshape(-1, 3) for c in contexts_cam]
        if len(contexts) != len(clouds) or len({len(c) for c in contexts}) != 1 or \
                (len(contexts[0]) and not self.part_indicator):
            raise InputError("contexts_cam needs one context cloud per part cloud, all of one size, and a "
                             "network trained with context (part_indicator)")
        n = len(clouds[0])
        for c in clouds:
            if c.ndim != 2 or c.shape[1] != 3 or len(c) != n or not 16 <= n + len(contexts[0]) <= NETWORK_POINTS:
                raise InputError(f"predict_flow_batch needs (N, 3) clouds of one size N, 16 <= N <= "
                                 f"{NETWORK_POINTS} with the context; got shapes {[c.shape for c in clouds]}")
        batch = torch.as_tensor(np.stack([normalise_points(np.vstack([c, x]))[0] for c, x in zip(clouds, contexts)]),
                                dtype=torch.float32)
        is_part = torch.arange(batch.shape[1])[None].expand(len(clouds), -1) < n
        was_training = self.training
        self.eval()
        with torch.no_grad():
            flow = self(batch, is_part=is_part)
        self.train(was_training)
        return [f[:n].numpy().astype(float) for f in flow]


def parameter_count(network: nn.Module) -> int:
    return sum(p.numel() for p in network.parameters())


def save_flow_network(network: FlowNetwork, path: str | Path, metadata: dict | None = None) -> Path:
    """Write the weights (half precision, to keep the committed file small) and ``metadata``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: (v.half() if v.is_floating_point() else v) for k, v in network.state_dict().items()}
    metadata = {**(metadata or {}), "part_indicator": network.part_indicator,
                "context_points": network.context_points}
    torch.save({"state_dict": state, "metadata": metadata}, path)
    return path


def load_flow_network(path: str | Path | None = None) -> FlowNetwork:
    """The network with weights from ``path`` (default: the committed :data:`DEFAULT_WEIGHTS_PATH`), in eval mode.

    Raises ``InputError`` if the file is missing or holds no flow-network weights.
    """
    path = Path(DEFAULT_WEIGHTS_PATH if path is None else path)
    if not path.is_file():
        raise InputError(f"no flow-network weights at {path}; train them with "
                         f"`python -m screwgraph.flow_training.train_flow --out {path}`")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
        metadata = checkpoint.get("metadata", {})
        network = FlowNetwork(bool(metadata.get("part_indicator", False)), int(metadata.get("context_points", 0)))
        network.load_state_dict({k: v.float() if v.is_floating_point() else v
                                 for k, v in checkpoint["state_dict"].items()})
    except (KeyError, RuntimeError, TypeError, ValueError) as exc:
        raise InputError(f"{path}: not flow-network weights ({exc})") from exc
    network.metadata = metadata
    return network.eval()


_committed_network: FlowNetwork | None = None


def predict_flow(points_cam: np.ndarray, network: FlowNetwork | None = None) -> np.ndarray:
    """Normalised flow (N, 3) in the camera frame of ``points_cam`` (N, 3), by ``network`` or, by default,
    the committed weights (loaded once); see :meth:`FlowNetwork.predict_flow`."""
    global _committed_network
    if network is None:
        if _committed_network is None:
            _committed_network = load_flow_network()
        network = _committed_network
    return network.predict_flow(points_cam)
