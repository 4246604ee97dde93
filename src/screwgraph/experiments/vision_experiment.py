"""``screwgraph experiment vision``: the vision prior on procedural cabinets the flow network never saw.

Usage:
    screwgraph experiment vision [--views 50] [--seed 20000] [--mask geometric|oracle]
                                 [--visible-deg 10] [--visible-cm 5] [--out results/vision]

For every front kind (left, right, top, bottom, drawer, slider) ``--views`` views are rendered
(:mod:`~screwgraph.experiments.vision_views`: random cabinets of a stream the network was not trained
on, random cameras, joint states and depth noise); the user's click is the handle site's pixel. Each view
goes through the vision pipeline of the closed loop,
:func:`~screwgraph.perception.vision_prior.vision_prior` (mask, masked cloud, flow network, fit), with
the ``--mask`` backend (``geometric`` region growing by default, ``oracle``, the simulator's
segmentation, as the ablation), and the network's flow is fitted by every method of
:data:`~screwgraph.perception.affordance_prior.METHODS` (the paper's ``two_plane`` and the ``linear``
screw fit). Scores (:mod:`~screwgraph.experiments.vision_metrics`): flow cosine and RMSE on the moving
points, the prior's joint type (``type right``), the whole motion (``joint right``: type, axis within
20 deg, opening the right way, hinge on the right side of the grasp point), the axis angle error and,
for hinges, the axis offset at the grasp point.

Views are grouped by how far the front is open: ``visible`` (at least ``--visible-deg`` for a hinge or
``--visible-cm`` for a slide: a 10 deg door's free edge stands 5-10 cm out of its neighbours' plane and
shows its edge and the carcass behind it, a drawer 5 cm out shows its box), ``ajar`` (open, less than
that) and ``closed``. Closed side-hinged doors and sliding doors are look-alikes (a door sliding to one
side has its handle where a door hinged on that side has it):
:func:`~screwgraph.experiments.vision_tables.look_alike_table` gives the balanced accuracy with which the
prior tells each pair apart; 50 % is chance.

Writes ``results.json`` (configuration, every view's record, the summaries), ``results.md`` (the tables
printed on stdout) and ``vision.png`` into ``--out``; progress goes to stderr.

This module holds the configuration and the running of the experiment (rendering, the pipeline on each
view, the records); the summary tables are in :mod:`~screwgraph.experiments.vision_tables`, the Markdown
and the figure in :mod:`~screwgraph.experiments.vision_report`. Their names are re-exported here.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from screwgraph.errors import InputError
from screwgraph.experiments.vision_metrics import flow_score, score_prior
from screwgraph.experiments.vision_report import (
    markdown,
    plot,
)
from screwgraph.experiments.vision_tables import (
    better_method,
    summary_tables,
)
from screwgraph.experiments.vision_views import (
    ViewConfig,
    VisionView,
    generate_views,
    joint_visible,
)
from screwgraph.flow_training.flow_dataset import KIND_NAMES

__all__ = ["MASKS", "VisionExperimentConfig", "check_unseen_seed", "evaluate_view", "run_from_args",
           "run_vision_experiment", "true_flow_of_points", "view_group"]

MASKS = ("geometric", "oracle")


@dataclass(frozen=True)
class VisionExperimentConfig:
    """The experiment's settings (see the module docstring); lengths in metres, angles in degrees."""

    views: ViewConfig = field(default_factory=ViewConfig)
    mask: str = "geometric"
    visible_deg: float = 10.0
    visible_m: float = 0.05

    def __post_init__(self):
        if self.mask not in MASKS:
            raise InputError(f"unknown mask {self.mask!r}; use one of {', '.join(MASKS)}")
        if not (self.visible_deg > 0 and self.visible_m > 0):
            raise InputError(f"the visibility thresholds must be positive, got {self.visible_deg} deg and "
                             f"{self.visible_m} m")


def check_unseen_seed(seed: int, network_metadata: dict) -> None:
    """InputError if cabinet stream ``seed`` is one the network was trained or validated on.

    :mod:`~screwgraph.flow_training.train_flow` trains on stream ``s`` and validates on ``s + 10000``
    (``s`` is the weights' ``metadata["seed"]``, 0 for the committed ones); ``s + 20000`` is its test
    stream of unseen cabinets, the default here.
    """
    from screwgraph.flow_training.train_flow import VAL_SEED_OFFSET

    train_seed = int(network_metadata.get("seed", 0))
    if seed in (train_seed, train_seed + VAL_SEED_OFFSET):
        raise InputError(f"--seed {seed} is a cabinet stream the network was trained or validated on "
                         f"({train_seed} and {train_seed + VAL_SEED_OFFSET}); pick another, e.g. "
                         f"{train_seed + 20000}")


def view_group(view: VisionView, config: VisionExperimentConfig) -> str:
    if view.joint_state == 0.0:
        return "closed"
    return "visible" if joint_visible(view, config.visible_deg, config.visible_m) else "ajar"


def true_flow_of_points(view: VisionView, points_cam: np.ndarray) -> np.ndarray:
    """Normalised true flow (camera frame) of network points: the front's articulation flow on the
    points whose pixel shows the front (normalised over those), 0 on the others (what a leaky mask adds)."""
    from screwgraph.perception.articulation_flow import (
        articulation_flow,
        normalise_flow,
    )
    from screwgraph.perception.point_cloud import pixels_from_points_cam

    frame = view.frame
    uv = np.rint(pixels_from_points_cam(frame.K, points_cam)).astype(int)
    h, w = frame.depth_m.shape
    u, v = np.clip(uv[:, 0], 0, w - 1), np.clip(uv[:, 1], 0, h - 1)
    on_front = frame.segmentation[v, u] == view.body_id
    flow = np.zeros_like(points_cam, dtype=float)
    if not on_front.any():
        return flow
    T_cam_world = np.linalg.inv(frame.T_world_cam)
    axis_cam = T_cam_world[:3, :3] @ view.axis_direction_world
    point_cam = None if view.axis_point_world is None else \
        T_cam_world[:3, :3] @ view.axis_point_world + T_cam_world[:3, 3]
    try:
        flow[on_front] = normalise_flow(articulation_flow(points_cam[on_front], axis_cam, point_cam))[0]
    except InputError:  # every front point on the hinge line
        pass
    return flow


def evaluate_view(view: VisionView, network, config: VisionExperimentConfig) -> dict:
    """The record of one view: its setting, the mask's IoU, the flow scores and each method's scores."""
    from screwgraph.perception import PerceptionError
    from screwgraph.perception.affordance_prior import METHODS, prior_from_flow
    from screwgraph.perception.point_cloud import transform_points
    from screwgraph.perception.vision_prior import vision_prior
    from screwgraph.screw import JointType

    state = view.joint_state
    record = {"cabinet": view.cabinet_index, "front": view.front_name, "kind": view.kind, "slide_to": view.slide_to,
              "joint_state": state, "opening": math.degrees(state) if view.revolute else 100.0 * state,
              "opening_unit": "deg" if view.revolute else "cm", "group": view_group(view, config)}
    result = vision_prior(view.frame, view.click_uv, backend=config.mask, method=METHODS[0], network=network)
    oracle = view.oracle_mask
    record["mask_iou"] = (float((result.mask & oracle).sum() / max((result.mask | oracle).sum(), 1))
                          if result.mask is not None else 0.0)
    record["failure"] = result.failure
    record["mask_failed"] = result.mask is None
    record["methods"] = {m: None for m in METHODS}
    if result.flow_cam is None:  # no mask, or no points to run the network on
        return record
    score = flow_score(result.flow_cam, true_flow_of_points(view, result.points_cam))
    record["flow"] = asdict(score)
    grasp_world = transform_points(view.frame.T_world_cam, result.grasp_point_cam[None])[0]
    for method in METHODS:
        try:
            fit = result.fit if method == METHODS[0] and result.fit is not None else prior_from_flow(
                result.points_cam, result.flow_cam, view.frame.T_world_cam, result.grasp_point_cam, method=method)
        except PerceptionError as error:
            record["methods"][method] = {"failure": str(error)}
            continue
        s = score_prior(fit.twist_world, fit.joint_type is JointType.REVOLUTE, view.axis_direction_world,
                        view.axis_point_world, grasp_world)
        record["methods"][method] = {"joint_type": fit.joint_type.value, **asdict(s)}
    return record


# -------------------------------------------------------------------------------------------- driver

def run_vision_experiment(config: VisionExperimentConfig, progress=None, network=None) -> dict:
    """Render the views, run the pipeline on each and summarise (see the module docstring)."""
    from screwgraph.flow_training.random_front_views import prefer_single_thread_rendering
    from screwgraph.perception.affordance_prior import METHODS
    from screwgraph.perception.flow_network import load_flow_network

    prefer_single_thread_rendering()
    network = load_flow_network() if network is None else network
    check_unseen_seed(config.views.seed, getattr(network, "metadata", {}))
    start = time.perf_counter()
    records = []
    total = config.views.views_per_kind * len(KIND_NAMES)
    for view in generate_views(config.views):
        record = evaluate_view(view, network, config)
        records.append(record)
        if progress is not None:
            verdicts = ", ".join(f"{m} {(record['methods'][m] or {}).get('joint_type', 'failed')}"
                                 f"{' ok' if (record['methods'][m] or {}).get('joint_right') else ''}" for m in METHODS)
            progress(f"view {len(records)}/{total} {record['kind']:6s} {record['group']:7s} "
                     f"IoU {record['mask_iou']:.2f}: {verdicts}")
    tables = summary_tables(records)
    results = {"config": asdict(config), "network_train_seed": int(getattr(network, "metadata", {}).get("seed", 0)),
               "n_views": len(records), "tables": tables, "wall_time_s": time.perf_counter() - start,
               "records": records}
    results["better_method"] = better_method(tables)
    return results


def run_from_args(args) -> int:
    if args.views < 1:
        raise InputError(f"--views must be at least 1 (views per front kind); got {args.views}")
    if not (args.visible_deg > 0 and args.visible_cm > 0):
        raise InputError(f"--visible-deg and --visible-cm must be positive; got {args.visible_deg} and "
                         f"{args.visible_cm}")
    config = VisionExperimentConfig(views=ViewConfig(views_per_kind=args.views, seed=args.seed), mask=args.mask,
                                    visible_deg=args.visible_deg, visible_m=args.visible_cm / 100.0)
    start = time.perf_counter()

    def progress(message: str) -> None:
        print(f"[{time.perf_counter() - start:7.1f} s] {message}", file=sys.stderr, flush=True)

    results = run_vision_experiment(config, progress)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1, default=_json_default))
    table = markdown(results)
    (out / "results.md").write_text(table)
    png = plot(results, out / "vision.png")
    print(table)
    print(f"wrote {out / 'results.json'}, {out / 'results.md'} and {png}", file=sys.stderr)
    return 0


def _json_default(value):
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
