"""Summary tables of the vision experiment (:mod:`~screwgraph.experiments.vision_experiment`).

From the per-view records of :func:`~screwgraph.experiments.vision_experiment.evaluate_view`: per (front
kind, group) row and fit method the flow scores, the ``type right`` / ``joint right`` accuracies with
Wilson intervals and the axis errors (:func:`summarise`, :func:`summary_tables`); on closed fronts, the
balanced accuracy with which each method tells the look-alikes apart, a side-hinged door from the
sliding door that slides to that side (:func:`look_alike_table`; 50 % is chance); and the better method
on the visible views (:func:`better_method`).
"""

from __future__ import annotations

import math

import numpy as np

from screwgraph.experiments.vision_metrics import (
    balanced_accuracy,
    pooled_rmse,
    wilson_interval,
)
from screwgraph.flow_training.flow_dataset import KIND_NAMES

GROUPS = ("visible", "ajar", "closed")
#: Look-alike pairs: a door hinged on one side and a sliding door that slides to that side.
LOOK_ALIKES = (("left", "left"), ("right", "right"))


def _finite(values) -> np.ndarray:
    a = np.asarray([v for v in values if v is not None], dtype=float)
    return a[np.isfinite(a)]


def _accuracy(records, method: str, key: str) -> dict:
    """Count, rate and Wilson interval of ``key`` (type_right / joint_right); a failure counts as wrong."""
    n = len(records)
    k = sum(bool((r["methods"][method] or {}).get(key, False)) for r in records)
    lo, hi = wilson_interval(k, n)
    return {"k": k, "n": n, "rate": k / n if n else math.nan, "ci95": [lo, hi]}


def summarise(records: list[dict], rows) -> dict:
    """Per (kind, group) row and method: flow scores, accuracies and axis errors."""
    from screwgraph.experiments.vision_metrics import FlowScore
    from screwgraph.perception.affordance_prior import METHODS

    flows = [FlowScore(**r["flow"]) for r in rows if r.get("flow")]
    cos = _finite(f.cosine_mean for f in flows)
    out = {"n": len(rows), "failures": sum(bool(r.get("mask_failed", r["failure"] is not None)) for r in rows),
           "mask_iou_median": float(np.median([r["mask_iou"] for r in rows])) if rows else math.nan,
           "flow_cosine_mean": float(cos.mean()) if len(cos) else math.nan,
           "flow_rmse": pooled_rmse(flows), "methods": {}}
    for method in METHODS:
        scored = [r["methods"][method] for r in rows if r["methods"][method] and "type_right" in r["methods"][method]]
        errors = _finite(s["axis_error_deg"] for s in scored)
        offsets = _finite(s["axis_offset_m"] for s in scored)
        out["methods"][method] = {
            "type": _accuracy(rows, method, "type_right"), "joint": _accuracy(rows, method, "joint_right"),
            "axis_error_deg_median": float(np.median(errors)) if len(errors) else math.nan,
            "axis_error_deg_mean": float(errors.mean()) if len(errors) else math.nan,
            "axis_offset_cm_median": 100 * float(np.median(offsets)) if len(offsets) else math.nan,
            "n_axis": int(len(errors))}
    return out


def summary_tables(records: list[dict]) -> dict:
    """Summaries per kind and group, per group over all kinds, and the look-alike comparison."""
    per_kind = {kind: {g: summarise(records, [r for r in records if r["kind"] == kind and r["group"] == g])
                       for g in GROUPS} for kind in KIND_NAMES}
    per_group = {g: summarise(records, [r for r in records if r["group"] == g]) for g in GROUPS}
    return {"per_kind": per_kind, "per_group": per_group, "look_alikes": look_alike_table(records)}


def look_alike_table(records: list[dict]) -> dict:
    """On closed fronts: how well each method tells a side-hinged door from the sliding door that looks
    like it (type right: revolute for the door, prismatic for the slider), as a balanced accuracy with
    an approximate 95 % interval; per pair, and pooled (doors of both sides against sliders of both)."""
    from screwgraph.perception.affordance_prior import METHODS

    closed = [r for r in records if r["group"] == "closed"]
    pairs = {}
    for door, side in LOOK_ALIKES:
        sliders = [r for r in closed if r["kind"] == "slider" and r["slide_to"] == side]
        pairs[f"{door} door / slider to the {side}"] = ([r for r in closed if r["kind"] == door], sliders)
    pairs["pooled"] = ([r for r in closed if r["kind"] in ("left", "right")],
                       [r for r in closed if r["kind"] == "slider"])
    out = {}
    for name, (doors, sliders) in pairs.items():
        out[name] = {"n_doors": len(doors), "n_sliders": len(sliders), "methods": {}}
        for method in METHODS:
            row = {}
            for key in ("type_right", "joint_right"):
                kd = sum(bool((r["methods"][method] or {}).get(key)) for r in doors)
                ks = sum(bool((r["methods"][method] or {}).get(key)) for r in sliders)
                acc, lo, hi = balanced_accuracy(kd, len(doors), ks, len(sliders))
                row[key] = {"doors_right": kd, "sliders_right": ks, "balanced_accuracy": acc, "ci95": [lo, hi]}
            out[name]["methods"][method] = row
    return out


def better_method(tables: dict) -> str:
    """The method with more ``joint right`` on the visible views (then more ``type right``, then the
    smaller median axis error)."""
    from screwgraph.perception.affordance_prior import METHODS

    visible = tables["per_group"]["visible"]["methods"]

    def key(method):
        m = visible[method]
        error = m["axis_error_deg_median"]
        return (-m["joint"]["k"], -m["type"]["k"], error if math.isfinite(error) else math.inf)

    return min(METHODS, key=key)
