"""The demo's summaries: ``summary.json`` for programs, ``summary.md`` and a few printed lines for people.

``summary.json`` holds the outcome, the ``vision`` record of ``screwgraph open --json``, ``files`` (every
file written, the summaries included), the trial's and the demo's wall times and the whole trial record,
less its history, as ``trial``. ``summary.md`` says the same in a list and shows the pictures.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def demo_summary(result, trial_wall_s: float, files: dict, out: Path) -> dict:
    """The summary of a demo's :class:`~screwgraph.trials.trial_result.TrialResult`, still without ``wall_time_s``.

    ``files`` (the pictures written so far) gains the paths of the two summaries in ``out``.
    """
    record = result.to_json_dict()
    record.pop("history", None)
    summary = {
        "front": result.front, "front_kind": result.front_kind, "success": result.success,
        "failure": result.failure, "opened": result.opened, "target": result.target, "unit": result.unit,
        "joint_type_true": result.joint_type_true, "joint_type_est": result.joint_type_est,
        "tangent_similarity": record["tangent_similarity"], "vision": result.vision,
        "sim_time_s": result.sim_time_s, "trial_wall_time_s": trial_wall_s, "files": files, "trial": record,
    }
    files["summary_json"] = str(out / "summary.json")
    files["summary_md"] = str(out / "summary.md")
    return summary


def write_summaries(summary: dict, result, out: Path) -> None:
    """Write ``summary.json`` and ``summary.md`` into ``out``."""
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    (out / "summary.md").write_text(summary_markdown(summary, result))


def summary_text(summary: dict, result) -> str:
    """The few lines printed for people."""
    lines = [result.summary(),
             f"demo took {summary['wall_time_s']:.1f} s of wall time; files in "
             f"{Path(summary['files']['summary_md']).parent}:"]
    lines.extend(f"  {path}" for path in summary["files"].values())
    return "\n".join(lines)


def summary_markdown(summary: dict, result) -> str:
    v = summary["vision"]
    scale, unit = (180.0 / np.pi, "deg") if result.unit == "rad" else (100.0, "cm")
    similarity = summary["tangent_similarity"]
    lines = [f"# screwgraph demo: {result.front} ({result.front_kind})", "",
             f"* outcome: {'opened' if result.success else f'FAILED ({result.failure})'}, "
             f"{scale * result.opened:.1f} of {scale * result.target:.1f} {unit}",
             f"* click: ({v['click_uv'][0]:.1f}, {v['click_uv'][1]:.1f}) px ({v['click_source']})",
             ]
    if v["failure"] is not None:
        lines.append(f"* vision: no prior: {v['failure']}")
    else:
        truth = ("" if v["type_right"] is None else " (WRONG type)" if not v["type_right"] else
                 f", axis {v['axis_error_deg']:.1f} deg from the truth" if v["axis_error_deg"] is not None else "")
        if v.get("axis_offset_m") is not None:
            truth += f", hinge {100 * v['axis_offset_m']:.1f} cm from the true one at the handle"
        lines.append(f"* vision prior: {v['prior_type']} (true {result.joint_type_true}){truth}; mask "
                     f"{v['mask_pixels']} px, {v['n_points']} mask points and "
                     f"{v['n_context_points']} context points to the network ({v['method']} fit)")
    t = v["timings_s"]
    lines.append("* vision timings: " + ", ".join(f"{k} {1000 * s:.0f} ms" for k, s in t.items()))
    lines += [f"* final estimate: {result.joint_type_est}, tangent similarity "
              f"{'n/a' if similarity is None else f'{similarity:.3f}'}",
              f"* {result.sim_time_s:.1f} s simulated (of which {v['observe_sim_s']:.1f} s turning out of the "
              f"camera's view and back); {summary['wall_time_s']:.1f} s of wall time", "",
              "| what | file |", "|---|---|"]
    names = {"camera": "camera image and click", "mask": "mask", "flow": "flow and prior",
             "estimate": "estimate over time", "video": "video"}
    for key, path in summary["files"].items():
        if key in names:
            lines.append(f"| {names[key]} | [{Path(path).name}]({Path(path).name}) |")
    lines.append("")
    lines += [f"![{names[k]}]({Path(summary['files'][k]).name})" for k in ("camera", "mask", "flow", "estimate")
              if k in summary["files"]]
    return "\n".join(lines) + "\n"
