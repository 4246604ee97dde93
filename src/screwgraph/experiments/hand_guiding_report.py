"""Markdown tables and the paper-style figure (tangent similarity vs window / N) of the hand-guiding results."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from screwgraph.experiments.hand_guiding_scoring import METHODS

N_ROWS_SHOWN = ("2", "3", "4", "5", "10", "20")


def _cell(entry) -> str:
    if entry is None or entry["mean"] is None:
        return "n/a"
    return f"{entry['mean']:.3f} ± {entry['std']:.3f} ({100 * entry['type_accuracy']:.0f} %)"


def _methods(rows: dict) -> list[str]:
    """The methods scored in a study's cells, in the order they were scored."""
    return next((list(cell) for cell in rows.values() if cell), list(METHODS))


def _table(title: str, rows: dict, row_label: str, keys=None) -> list[str]:
    methods = _methods(rows)
    lines = [f"#### {title}", "", f"| {row_label} | " + " | ".join(methods) + " |",
             "|---|" + "---|" * len(methods)]
    for key in keys or rows:
        cell = rows.get(key)
        values = [_cell(None if cell is None else cell[m]) for m in methods]
        lines.append(f"| {key} | " + " | ".join(values) + " |")
    return lines + [""]


def markdown(results: dict) -> str:
    cfg = results["config"]
    out = ["# Hand-guiding experiment", "",
           f"Tangent similarity, mean ± std over {cfg['trials']} trajectories (joint-type accuracy in brackets).",
           f"Window study: {cfg['window_measurements']} evenly spaced poses in the window. "
           "Scored over the path to 90 degrees (doors) / 0.40 m (drawers).", ""]
    for profile, kinds in results["synthetic"].items():
        out.append(f"## Synthetic, `{profile}` profile")
        out.append("")
        for kind, cell in kinds.items():
            out += _table(f"{kind}: fixed window (degrees of a door; drawers the same arc at 0.45 m)", cell["window"], "window deg")
            out += _table(f"{kind}: N poses evenly spaced over the range", cell["n"], "N", N_ROWS_SHOWN)
    real = results.get("real")
    if real and "skipped" not in real:
        out += ["## Real recordings (pseudo ground truth: circle/line fit of each whole opening)", ""]
        for group, cell in real.items():
            out += _table(f"{group}, {len(cell['files'])} tracks: fixed window", cell["window"], "window deg")
            out += _table(f"{group}: N poses evenly spaced", cell["n"], "N", N_ROWS_SHOWN)
    elif real:
        out += [f"Real recordings: {real['skipped']}", ""]
    return "\n".join(out)


def plot(results: dict, out_dir: Path) -> list[Path]:
    """One PNG per noise profile: rows door/drawer, columns window study / N study."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for profile, kinds in results["synthetic"].items():
        fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharey=True)
        for row, (kind, cell) in enumerate(kinds.items()):
            for col, (study, xlabel) in enumerate((("window", "window (deg)"), ("n", "N evenly spaced poses"))):
                ax = axes[row, col]
                xs = [float(k) for k in cell[study]]
                for method in _methods(cell[study]):
                    mean = np.array([np.nan if v[method]["mean"] is None else v[method]["mean"] for v in cell[study].values()])
                    std = np.array([np.nan if v[method]["std"] is None else v[method]["std"] for v in cell[study].values()])
                    ax.plot(xs, mean, marker="o", ms=3, label=method)
                    ax.fill_between(xs, mean - std, mean + std, alpha=0.15)
                if study == "window":
                    ax.set_xscale("log")
                ax.set_xlabel(xlabel)
                ax.set_title(f"{kind}, {study} study ({profile})")
                ax.set_ylim(0.0, 1.02)
                ax.grid(alpha=0.3)
        axes[0, 0].set_ylabel("tangent similarity")
        axes[1, 0].set_ylabel("tangent similarity")
        axes[0, 1].legend(loc="lower right", fontsize=8)
        fig.tight_layout()
        path = Path(out_dir) / f"hand_guiding_{profile}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written
