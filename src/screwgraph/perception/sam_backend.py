"""The ``sam`` backend of click segmentation: Segment Anything with a local checkpoint.

Needs the optional ``segment_anything`` package and the path of a local checkpoint (``.pth``); nothing
is ever downloaded. Predictors are cached per checkpoint and model type.
"""

from __future__ import annotations

import functools
import os

import numpy as np

from screwgraph.errors import InputError


def sam_mask(frame, ui, vi, checkpoint: str | None, model_type: str | None) -> np.ndarray:
    try:
        import segment_anything  # noqa: F401  (an optional dependency)
    except ImportError:
        raise InputError("the 'sam' backend needs the segment_anything package (pip install "
                         "segment-anything); use backend='geometric' without it") from None
    if checkpoint is None or not os.path.isfile(checkpoint):
        raise InputError(f"the 'sam' backend needs sam_checkpoint, the path of a local Segment Anything "
                         f"checkpoint (.pth); got {checkpoint!r} (nothing is downloaded)")
    predictor = _sam_predictor(os.path.abspath(checkpoint), model_type or _sam_model_type(checkpoint))
    predictor.set_image(np.ascontiguousarray(frame.rgb))
    masks, scores, _ = predictor.predict(point_coords=np.array([[ui, vi]], dtype=float),
                                         point_labels=np.array([1]), multimask_output=True)
    return np.asarray(masks[int(np.argmax(scores))], dtype=bool)


def _sam_model_type(checkpoint: str) -> str:
    name = os.path.basename(checkpoint).lower()
    for model_type in ("vit_h", "vit_l", "vit_b"):
        if model_type in name:
            return model_type
    raise InputError(f"cannot tell the SAM model type from {name!r}; pass sam_model_type "
                     "('vit_h', 'vit_l' or 'vit_b')")


@functools.lru_cache(maxsize=2)
def _sam_predictor(checkpoint: str, model_type: str):
    import segment_anything

    if model_type not in segment_anything.sam_model_registry:
        raise InputError(f"unknown SAM model type {model_type!r}; use vit_h, vit_l or vit_b")
    return segment_anything.SamPredictor(segment_anything.sam_model_registry[model_type](checkpoint=checkpoint))
