"""The full-system experiment's picture: per front kind, successes and failures by cause.

Usage:
    from screwgraph.experiments.full_system_report import plot_outcomes
    plot_outcomes(results, "results/full-system/results.png")   # results: run_full_system's dict
"""

from __future__ import annotations

from pathlib import Path

#: Bar colours: success, then each failure cause (anything else is grey).
COLOURS = {"success": "#2e8b57", "unreachable": "#d95f02", "slipped": "#7570b3", "stopped_short": "#e7298a",
           "timeout": "#66a61e", "no_motion": "#e6ab02", "grasp_failed": "#a6761d"}


def plot_outcomes(results: dict, path: str | Path) -> Path:
    """One horizontal bar per front kind, split into successes and failures by cause; returns ``path``.

    Each bar is labelled with how often the starting guess was of the wrong type for that kind.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_kind = results["summary"]["by_kind"]
    kinds = list(by_kind)
    causes = sorted({c for k in by_kind.values() for c in k["failures"]})
    fig, ax = plt.subplots(figsize=(7.0, 0.55 * len(kinds) + 1.6))
    left = [0] * len(kinds)
    for label in ["success", *causes]:
        counts = [by_kind[k]["successes"] if label == "success" else by_kind[k]["failures"].get(label, 0)
                  for k in kinds]
        ax.barh(kinds, counts, left=left, color=COLOURS.get(label, "grey"), label=label.replace("_", " "))
        left = [a + b for a, b in zip(left, counts)]
    for y, k in enumerate(kinds):
        wrong = by_kind[k]["prior_wrong"]
        ax.text(left[y] + 0.1, y, f"guess wrong {wrong}/{by_kind[k]['trials']}", va="center", fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("trials")
    ax.set_xlim(0, max(left) * 1.6)
    rate = results["summary"]["success_rate_doors_and_drawers"]
    ax.set_title(f"full system, prior {results['prior']}, {results.get('placement', 'side')} placement, seed "
                 f"{results['seed']}: hinged doors and drawers "
                 f"{'-' if rate is None else f'{100 * rate:.0f} %'}", fontsize=10)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
