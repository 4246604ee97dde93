"""The report of a campaign (:mod:`screwgraph.experiments.campaign`): tables, the failure taxonomy, pictures.

Usage::

    summary = write_report(records, Path("results/campaign"), meta)   # report.md, summary.json, two PNGs
    print(summary["headline"])

:func:`failure_class` puts every failed trial in one class of :data:`FAILURE_CLASSES` (what went wrong,
in the order of a trial's steps), so the report's taxonomy covers every failure; trials whose vision step
gave no prior, or whose prior was of the wrong type, are counted beside (the trial still ran).
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

#: Every failed trial falls in exactly one of these, in the order of a trial's steps.
FAILURE_CLASSES = {
    "crashed": "the trial raised an error (its message is in the record)",
    "no grasp from the view": "the camera's view at the click gave no handle to grasp",
    "no base pose": "no base pose on the floor reaches the grasp with its pre-grasp",
    "unreachable before the grasp": "the approach did not reach the pre-grasp or the grasp",
    "grasp failed": "the pads closed but did not hold the handle",
    "slipped": "the grasp slipped off or lost the handle while opening",
    "left the workspace": "the opening path left the arm's workspace (IK) after the grasp",
    "no motion": "the part moved in no direction the controller tried",
    "stopped short": "the opening ended (end stop or stall) before the target",
    "timeout": "the trial ran out of time before the target",
}


def failure_class(record: dict) -> str | None:
    """The class of a failed trial (None for a success); see :data:`FAILURE_CLASSES`."""
    if record.get("success"):
        return None
    failure = record.get("failure")
    if failure == "error":
        return "no grasp from the view" if str(record.get("error", "")).startswith("PerceptionError") else "crashed"
    if failure == "unreachable":
        events = [event for _, event in record.get("events", [])]
        # In the last stance (a second stance begins after the part was carried back): did the opening start?
        last_return = max((i for i, event in enumerate(events) if event == "return"), default=-1)
        if "open" in events[last_return + 1:]:
            return "left the workspace"
        # The base stayed where it was because no pose reached the grasp, and then the approach failed.
        return "no base pose" if (record.get("base") or {}).get("failure") else "unreachable before the grasp"
    return {"grasp_failed": "grasp failed", "slipped": "slipped", "no_motion": "no motion",
            "stopped_short": "stopped short", "timeout": "timeout"}.get(failure, "crashed")


def _rate(ok: int, n: int) -> str:
    return "-" if n == 0 else f"{100.0 * ok / n:.1f} %"


def summarise(records: list[dict]) -> dict:
    """The numbers of the report: per kind, per row, failures by class, violations, vision."""
    by_kind, by_row = {}, {}
    for r in records:
        k = by_kind.setdefault(r["kind"], {"trials": 0, "successes": 0, "failures": Counter(), "prior_wrong": 0,
                                           "vision_failed": 0})
        k["trials"] += 1
        k["successes"] += bool(r.get("success"))
        cls = failure_class(r)
        if cls is not None:
            k["failures"][cls] += 1
        k["prior_wrong"] += bool(r.get("prior_wrong"))
        k["vision_failed"] += bool((r.get("vision") or {}).get("failure"))
        if r.get("source") == "cabinet":
            row = by_row.setdefault(r.get("row", r.get("spec", {}).get("row")), {"trials": 0, "successes": 0})
            row["trials"] += 1
            row["successes"] += bool(r.get("success"))
    n = len(records)
    ok = sum(k["successes"] for k in by_kind.values())
    failures = Counter(failure_class(r) for r in records if not r.get("success"))
    return {
        "trials": n, "successes": ok, "success_rate": ok / n if n else None,
        "by_kind": {kind: {**v, "failures": dict(v["failures"]), "success_rate": v["successes"] / v["trials"]}
                    for kind, v in sorted(by_kind.items())},
        "by_row": {str(row): v for row, v in sorted(by_row.items())},
        "failures": dict(failures),
        "unclassified": sum(1 for r in records if not r.get("success") and failure_class(r) not in FAILURE_CLASSES),
        "limit_violations": sum(int(r.get("limit_violations") or 0) for r in records),
        "velocity_violations": sum(int(r.get("velocity_violations") or 0) for r in records),
        "second_stances": sum(1 for r in records if _stood_again(r)),
        "second_stances_opened": sum(1 for r in records if _stood_again(r) and r.get("success")),
        "pushes": sum(1 for r in records if _pushed(r)),
        "pushes_opened": sum(1 for r in records if _pushed(r) and r.get("success")),
        "sim_time_s": sum(float(r.get("sim_time_s") or 0.0) for r in records),
        "cpu_time_s": sum(float(r.get("cpu_time_s") or 0.0) for r in records),
    }


def _stood_again(record: dict) -> bool:
    """Whether the trial stood again after its opening left the workspace (trials/restand_step.py)."""
    stance = record.get("second_stance")
    return bool(stance) and stance.get("reason") is None


def _pushed(record: dict) -> bool:
    """Whether the trial let go and pushed a flap on after its opening left the workspace (trials/push_step.py)."""
    push = record.get("push")
    return bool(push) and bool(push.get("pushed"))


def write_report(records: list[dict], out: Path, meta: dict) -> dict:
    """Write ``report.md``, ``summary.json``, ``outcomes.png`` and ``failures.png`` into ``out``; returns the summary."""
    out = Path(out)
    s = summarise(records)
    worst = min(s["by_kind"].items(), key=lambda kv: kv[1]["success_rate"], default=(None, None))
    s["headline"] = (f"{s['successes']}/{s['trials']} trials succeeded ({_rate(s['successes'], s['trials'])}; "
                     f"prior {meta['prior']}, seed {meta['seed']})"
                     + (f"; worst kind {worst[0]}: {_rate(worst[1]['successes'], worst[1]['trials'])}" if worst[0]
                        else "")
                     + f"; {s['limit_violations']} joint-limit and {s['velocity_violations']} speed violations")
    s["meta"] = meta
    lines = [f"# Campaign: {s['trials']} randomized trials (prior {meta['prior']}, grasp {meta['grasp']}, seed "
             f"{meta['seed']})", "", s["headline"] + ".", "",
             "Written by `screwgraph campaign` (src/screwgraph/experiments/campaign.py); every trial's record is a "
             "line of `trials.jsonl`, its spec enough to run it again (`campaign_trials.run_campaign_trial`).", "",
             "## By kind", "", "| kind | trials | successes | rate | prior of the wrong type | vision gave no prior | "
             "failures |", "|---|---|---|---|---|---|---|"]
    for kind, k in s["by_kind"].items():
        failures = ", ".join(f"{c} {n}" for c, n in sorted(k["failures"].items())) or "-"
        lines.append(f"| {kind} | {k['trials']} | {k['successes']} | {_rate(k['successes'], k['trials'])} | "
                     f"{k['prior_wrong']} | {k['vision_failed']} | {failures} |")
    lines += ["", "## Procedural cabinets by the target's row (0 = bottom)", "", "| row | trials | successes | rate |",
              "|---|---|---|---|"]
    lines += [f"| {row} | {v['trials']} | {v['successes']} | {_rate(v['successes'], v['trials'])} |"
              for row, v in s["by_row"].items()]
    lines += ["", "## Failure taxonomy", "", "| class | what it means | trials |", "|---|---|---|"]
    lines += [f"| {cls} | {meaning} | {s['failures'].get(cls, 0)} |" for cls, meaning in FAILURE_CLASSES.items()]
    lines += ["", f"Stood again after the opening left the workspace (carried back, let go, moved, grasped again): "
              f"{s['second_stances']} trials, {s['second_stances_opened']} of them opened.", "",
              f"Let go and pushed a flap on from above after the opening left the workspace: {s['pushes']} trials, "
              f"{s['pushes_opened']} of them opened."]
    failed = [r for r in records if not r.get("success")]
    if failed:
        lines += ["", "Every failed trial (index, kind, class, the last events or the error):", ""]
        for r in failed:
            detail = r.get("error") or "; ".join(e for _, e in r.get("events", [])[-2:])
            lines.append(f"* #{r['index']} {r['kind']}: **{failure_class(r)}**: {detail}")
    lines += ["", "## Throughput", "", "| run | workers | Ray | new trials | wall time | trials per minute |",
              "|---|---|---|---|---|---|"]
    for i, run in enumerate(meta.get("runs", [])):
        per_min = run.get("trials_per_min")
        lines.append(f"| {i + 1} | {run.get('workers') or '-'} | {run.get('ray') or '-'} | {run['new_trials']} | "
                     f"{run.get('wall_s', 0.0) / 60:.1f} min | {'-' if per_min is None else f'{per_min:.2f}'} |")
    lines += ["", f"Simulated {s['sim_time_s'] / 60:.0f} min of robot time in {s['cpu_time_s'] / 60:.0f} min of CPU.",
              "", "![outcomes](outcomes.png)", "", "![where](failures.png)", ""]
    (out / "report.md").write_text("\n".join(lines), encoding="utf-8")
    (out / "summary.json").write_text(json.dumps(s, indent=1), encoding="utf-8")
    if records:
        _plot_outcomes(s, out / "outcomes.png")
        _plot_where(records, out / "failures.png")
    return s


_COLOURS = {"success": "#4c9f70", "no base pose": "#8c564b", "unreachable before the grasp": "#d62728",
            "left the workspace": "#ff7f0e", "grasp failed": "#9467bd", "slipped": "#e377c2",
            "no motion": "#7f7f7f", "stopped short": "#bcbd22", "timeout": "#17becf", "crashed": "black",
            "no grasp from the view": "#1f77b4"}


def _plot_outcomes(s: dict, path: Path) -> None:
    """One bar per kind: successes and failures by class."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = list(s["by_kind"])
    fig, ax = plt.subplots(figsize=(9.5, 0.5 * len(kinds) + 1.8))
    left = [0] * len(kinds)
    for label in ["success", *FAILURE_CLASSES]:
        counts = [s["by_kind"][k]["successes"] if label == "success" else s["by_kind"][k]["failures"].get(label, 0)
                  for k in kinds]
        if any(counts):
            ax.barh(kinds, counts, left=left, color=_COLOURS.get(label, "grey"), label=label)
            left = [a + b for a, b in zip(left, counts)]
    for y, k in enumerate(kinds):
        ax.text(left[y] + 0.3, y, _rate(s["by_kind"][k]["successes"], s["by_kind"][k]["trials"]), va="center",
                fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("trials")
    ax.set_xlim(0, max(left) * 1.25 if max(left) else 1)
    ax.set_title(s["headline"], fontsize=8)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7)  # beside the bars, never over them
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_where(records: list[dict], path: Path) -> None:
    """Each trial's handle: its height against its distance from where the robot started, coloured by outcome."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for success, colour, label in ((True, _COLOURS["success"], "opened"), (False, "#d62728", "failed")):
        points = [r["handle_position_world_m"] for r in records
                  if bool(r.get("success")) == success and r.get("handle_position_world_m")]
        if points:
            p = np.array(points)
            ax.scatter(np.hypot(p[:, 0], p[:, 1]), p[:, 2], s=14, c=colour, label=f"{label} ({len(p)})",
                       alpha=0.8, edgecolors="none")
    ax.set_xlabel("handle's distance from the robot's start (m)")
    ax.set_ylabel("handle height (m)")
    ax.set_title("where the handles were (the base chooses where to stand)", fontsize=9)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
