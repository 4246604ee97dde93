"""Report of the vision experiment (:mod:`~screwgraph.experiments.vision_experiment`): the Markdown
tables (:func:`markdown`, written to ``results.md`` and printed) and the figure (:func:`plot`,
``vision.png``) of its results, from the summaries of :mod:`~screwgraph.experiments.vision_tables`, with
the issue's targets on the views whose joint is visible.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from screwgraph.experiments.vision_metrics import MAX_AXIS_ERROR_DEG
from screwgraph.experiments.vision_tables import GROUPS, _finite
from screwgraph.flow_training.flow_dataset import KIND_NAMES

#: The issue's targets on views whose joint is visible: type accuracy and median axis error.
TARGET_TYPE_ACCURACY = 0.9
TARGET_MEDIAN_AXIS_DEG = 5.0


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
    """The tables of ``results`` (what :func:`~screwgraph.experiments.vision_experiment.run_vision_experiment` returns) as Markdown."""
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
