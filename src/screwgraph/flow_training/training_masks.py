"""The masks a training sample takes its points from, made to fail as the run-time geometric mask does.

The simulator's segmentation gives the target front's exact pixels, but the mask the network gets at run
time is grown on the panel's plane (:mod:`~screwgraph.perception.click_segmentation`): it keeps only the
panel's face and the handle, leaving the panel's edges and a drawer's box to the context ring, and it can
run into a closed neighbouring front across a gap that neither depth nor colour shows. A network trained on
exact masks meets different inputs at run time, so these masks imitate both failures, with the
probabilities of :class:`~screwgraph.flow_training.flow_dataset.FlowDatasetConfig`. Depth noise, the
context ring and the subsampling to the sample's fixed number of points are applied here too.
"""

from __future__ import annotations

import numpy as np

from screwgraph.flow_training.flow_dataset import FlowDatasetConfig

#: A mask that keeps only the front face (``p_mask_face_only``) drops the target's pixels farther than
#: this behind the face: the panel's edges (18 mm deep) and a drawer's box, not the face itself.
FACE_BEHIND_M = 0.006


def masked_sample_points(frame, body_id: int, rng: np.random.Generator, cfg: FlowDatasetConfig,
                         leak_candidates=(), face_cam=None):
    """``(points, is_part, on_target)``: back-projected, noisy, subsampled points of the mask and of a ring
    of context pixels around it; whether each is in the mask; whether it is in the mask and on the target
    front (the points with flow).

    The mask is the target's pixels (with ``face_cam = (point, normal)`` and the camera in front of that
    face, only those at most :data:`FACE_BEHIND_M` behind it: the face and the handle), plus, when
    ``leak_candidates`` (body ids) is not empty, the pixels of one of them, drawn at random among those
    whose pixels touch the target's: the way a mask grown on a plane runs into a coplanar neighbour across
    a gap that neither depth nor colour shows.
    """
    from scipy import ndimage

    from screwgraph.perception.point_cloud import context_ring, organized_points_cam

    depth = frame.depth_m.astype(float)
    target = (frame.segmentation == body_id) & (depth > 0)
    if face_cam is not None and -face_cam[0] @ face_cam[1] > 0:  # (a camera behind the face sees the back)
        behind = (organized_points_cam(frame.depth_m, frame.K) - face_cam[0]) @ face_cam[1]
        target &= ~(behind < -FACE_BEHIND_M)
    if target.sum() < cfg.min_mask_px:
        return None, None, None
    mask = target
    if len(leak_candidates):
        touching = np.unique(frame.segmentation[ndimage.binary_dilation(target, iterations=4) & ~target])
        touching = [int(b) for b in touching if b in set(leak_candidates)]
        if touching:
            mask = target | ((frame.segmentation == touching[int(rng.integers(len(touching)))]) & (depth > 0))
    noise_at_1m = rng.uniform(*cfg.depth_noise_at_1m_m)
    depth = depth + noise_at_1m * depth**2 * rng.normal(0.0, 1.0, depth.shape)
    n_context = int(round(cfg.context_fraction * cfg.n_points))
    part_px = np.argwhere(mask)
    n_part = cfg.n_points - n_context
    chosen = part_px[rng.choice(len(part_px), n_part, replace=len(part_px) < n_part)]
    if n_context:
        ring_px = np.argwhere(context_ring(mask, frame.depth_m, frame.K, cfg.context_ring_m))
        if len(ring_px) == 0:
            ring_px = part_px
        chosen = np.vstack([chosen, ring_px[rng.choice(len(ring_px), n_context, replace=len(ring_px) < n_context)]])
    is_part = mask[chosen[:, 0], chosen[:, 1]]
    on_target = target[chosen[:, 0], chosen[:, 1]]
    v, u = chosen[:, 0].astype(float), chosen[:, 1].astype(float)
    z = depth[chosen[:, 0], chosen[:, 1]]
    K = frame.K
    points = np.column_stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z])
    return points, is_part, on_target
