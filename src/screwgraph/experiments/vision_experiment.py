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
side has its handle where a door hinged on that side has it): :func:`look_alike_table` gives the
balanced accuracy with which the prior tells each pair apart; 50 % is chance.

Writes ``results.json`` (configuration, every view's record, the summaries), ``results.md`` (the tables
printed on stdout) and ``vision.png`` into ``--out``; progress goes to stderr.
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
from screwgraph.experiments.vision_metrics import (MAX_AXIS_ERROR_DEG, balanced_accuracy, flow_score, pooled_rmse,
                                                   score_prior, wilson_interval)
from screwgraph.experiments.vision_views import ViewConfig, VisionView, generate_views, joint_visible
from screwgraph.perception.flow_dataset import KIND_NAMES

MASKS = ("geometric", "oracle")
GROUPS = ("visible", "ajar", "closed")
#: Look-alike pairs: a door hinged on one side and a sliding door that slides to that side.
LOOK_ALIKES = (("left", "left"), ("right", "right"))
#: The issue's targets on views whose joint is visible: type accuracy and median axis error.
TARGET_TYPE_ACCURACY = 0.9
TARGET_MEDIAN_AXIS_DEG = 5.0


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

    :mod:`~screwgraph.perception.train_flow` trains on stream ``s`` and validates on ``s + 10000``
    (``s`` is the weights' ``metadata["seed"]``, 0 for the committed ones); ``s + 20000`` is its test
    stream of unseen cabinets, the default here.
    """
    from screwgraph.perception.train_flow import VAL_SEED_OFFSET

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
    from screwgraph.perception.flow_dataset import articulation_flow, normalise_flow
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
    from screwgraph.perception.affordance_prior import METHODS, prior_from_flow
    from screwgraph.perception.point_cloud import transform_points
    from screwgraph.perception.vision_prior import vision_prior
    from screwgraph.perception import PerceptionError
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


# ------------------------------------------------------------------------------------------- summaries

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


# -------------------------------------------------------------------------------------------- report

def _pct(acc: dict) -> str:
    if not acc["n"]:
        return "-"
    lo, hi = acc["ci95"]
    return f"{100 * acc['rate']:.0f} % ({100 * lo:.0f}-{100 * hi:.0f})"


def _balanced(d: dict) -> str:
    if not math.isfinite(d["balanced_accuracy"]):
        return "-"
    return f"{100 * d['balanced_accuracy']:.0f} % ({100 * d['ci95'][0]:.0f}-{100 * d['ci95'][1]:.0f})"


def _num(x: float, fmt: str = ".1f") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, fmt)


def _table_rows(tables: dict):
    """(label, group, summary) of each table row: every kind and group with views, then each group pooled."""
    for kind in KIND_NAMES:
        for g in GROUPS:
            if tables["per_kind"][kind][g]["n"]:
                yield kind, g, tables["per_kind"][kind][g]
    for g in GROUPS:
        yield "**all**", g, tables["per_group"][g]


def markdown(results: dict) -> str:
    """The tables of ``results`` (what :func:`run_vision_experiment` returns) as Markdown."""
    from screwgraph.perception.affordance_prior import METHODS

    t, cfg = results["tables"], results["config"]
    lines = [f"# Vision prior on unseen cabinets ({cfg['mask']} mask)", "",
             f"{results['n_views']} views ({cfg['views']['views_per_kind']} per kind) of cabinets of stream "
             f"{cfg['views']['seed']} (the network trained on stream {results['network_train_seed']}); "
             f"visible: open >= {cfg['visible_deg']:g} deg or >= {100 * cfg['visible_m']:g} cm. Accuracies with "
             f"95 % Wilson intervals; a view without a prior (no mask, or a failed fit) counts as wrong. Axis "
             f"errors over the views "
             f"whose type is right. {results['wall_time_s']:.0f} s.", "",
             "## Flow network (moving points) and mask", "",
             "| kind | group | views | mask IoU (median) | flow cosine | flow RMSE | mask failures |",
             "|---|---|---|---|---|---|---|"]
    for label, g, s in _table_rows(t):
        lines.append(f"| {label} | {g} | {s['n']} | {_num(s['mask_iou_median'], '.3f')} | "
                     f"{_num(s['flow_cosine_mean'], '.3f')} | {_num(s['flow_rmse'], '.3f')} | {s['failures']} |")
    for method in METHODS:
        lines += ["", f"## Prior: `{method}` fit", "",
                  "| kind | group | views | type right | joint right | axis error median / mean (deg) | "
                  "hinge offset at grasp, median (cm) |",
                  "|---|---|---|---|---|---|---|"]
        for label, g, s in _table_rows(t):
            m = s["methods"][method]
            lines.append(f"| {label} | {g} | {s['n']} | {_pct(m['type'])} | {_pct(m['joint'])} | "
                         f"{_num(m['axis_error_deg_median'])} / {_num(m['axis_error_deg_mean'])} | "
                         f"{_num(m['axis_offset_cm_median'])} |")
    lines += ["", "## Closed look-alikes: door or sliding door?", "",
              "Balanced accuracy (the mean of the doors' and the sliders' accuracy; 50 % is chance) with an "
              "approximate 95 % interval.", "",
              "| pair | doors | sliders | method | type right: doors, sliders | balanced accuracy (type) | "
              "balanced accuracy (joint right) |",
              "|---|---|---|---|---|---|---|"]
    for name, pair in t["look_alikes"].items():
        for method in METHODS:
            ty, jo = pair["methods"][method]["type_right"], pair["methods"][method]["joint_right"]
            lines.append(f"| {name} | {pair['n_doors']} | {pair['n_sliders']} | {method} | "
                         f"{ty['doors_right']}, {ty['sliders_right']} | {_balanced(ty)} | {_balanced(jo)} |")
    v = t["per_group"]["visible"]["methods"]
    lines += ["", "## Targets (joint visible)", "",
              "Pooled over the visible views, and the mean over the six kinds of each kind's rate (the kinds "
              "have different numbers of visible views).", "",
              "| method | type right (target >= 90 %) | type right, mean over kinds | joint right | "
              "median axis error (target <= 5 deg) | met |", "|---|---|---|---|---|---|"]
    for method in METHODS:
        m = v[method]
        rates = [t["per_kind"][k]["visible"]["methods"][method]["type"]["rate"] for k in KIND_NAMES
                 if t["per_kind"][k]["visible"]["n"]]
        met = m["type"]["rate"] >= TARGET_TYPE_ACCURACY and m["axis_error_deg_median"] <= TARGET_MEDIAN_AXIS_DEG
        mean_rate = 100 * float(np.mean(rates)) if rates else math.nan
        lines.append(f"| {method} | {_pct(m['type'])} | {_num(mean_rate, '.0f')} % | "
                     f"{_pct(m['joint'])} | {_num(m['axis_error_deg_median'])} | {'yes' if met else 'no'} |")
    lines += ["", f"Better method on the visible views (more joint right, then type right, then smaller median "
                  f"axis error): **{results['better_method']}**. `joint right` needs the axis within "
                  f"{MAX_AXIS_ERROR_DEG:g} deg.", ""]
    return "\n".join(lines)


def plot(results: dict, path: Path) -> Path:
    """Type accuracy per kind and group, axis errors of the visible views and the look-alike test."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from screwgraph.perception.affordance_prior import METHODS

    t = results["tables"]
    method = results["better_method"]
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.6))
    ax = axes[0]
    x = np.arange(len(KIND_NAMES))
    for i, g in enumerate(GROUPS):
        acc = [t["per_kind"][k][g]["methods"][method]["type"] for k in KIND_NAMES]
        rate = np.array([a["rate"] if a["n"] else np.nan for a in acc])
        lo = np.array([a["ci95"][0] if a["n"] else np.nan for a in acc])
        hi = np.array([a["ci95"][1] if a["n"] else np.nan for a in acc])
        ax.bar(x + (i - 1) * 0.27, 100 * rate, 0.27, label=g,
               yerr=100 * np.clip(np.vstack([rate - lo, hi - rate]), 0, None), capsize=2)
    ax.axhline(100 * TARGET_TYPE_ACCURACY, color="k", ls=":", lw=1)
    ax.set(xticks=x, xticklabels=KIND_NAMES, ylabel="type right (%)", ylim=(0, 105),
           title=f"joint type of the prior ({method} fit)")
    ax.legend(fontsize=8)
    ax = axes[1]
    visible = [r for r in results["records"] if r["group"] == "visible"]
    data, labels = [], []
    for kind in KIND_NAMES:
        for m in METHODS:
            errors = _finite((r["methods"][m] or {}).get("axis_error_deg") for r in visible if r["kind"] == kind)
            data.append(np.maximum(errors, 0.1) if len(errors) else np.array([np.nan]))
            labels.append(f"{kind}\n{m.replace('_', '-')}")
    ax.boxplot(data, showfliers=True, flierprops={"markersize": 2})
    ax.axhline(TARGET_MEDIAN_AXIS_DEG, color="k", ls=":", lw=1)
    ax.set_yscale("log")
    ax.set_ylim(0.1, 100)
    ax.set_xticks(np.arange(1, len(labels) + 1), labels, fontsize=6)
    ax.set(ylabel="axis error (deg; below 0.1 drawn at 0.1)", title="axis error, joint visible, type right")
    ax = axes[2]
    names = list(t["look_alikes"])
    for i, m in enumerate(METHODS):
        ba = [t["look_alikes"][n]["methods"][m]["type_right"] for n in names]
        acc = np.array([b["balanced_accuracy"] for b in ba])
        lo, hi = np.array([b["ci95"][0] for b in ba]), np.array([b["ci95"][1] for b in ba])
        yerr = 100 * np.clip(np.vstack([acc - lo, hi - acc]), 0, None)
        ax.errorbar(np.arange(len(names)) + (i - 0.5) * 0.2, 100 * acc, yerr=yerr, fmt="o", capsize=3, label=m)
    ax.axhline(50, color="k", ls=":", lw=1)
    ax.set(xticks=np.arange(len(names)), ylim=(0, 100), ylabel="balanced accuracy (%)",
           title="closed look-alikes: door or slider?")
    ax.set_xticklabels([n.replace(" / ", "\nvs ") for n in names], fontsize=7)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# -------------------------------------------------------------------------------------------- driver

def run_vision_experiment(config: VisionExperimentConfig, progress=None, network=None) -> dict:
    """Render the views, run the pipeline on each and summarise (see the module docstring)."""
    from screwgraph.perception.affordance_prior import METHODS
    from screwgraph.perception.flow_dataset import prefer_single_thread_rendering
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
