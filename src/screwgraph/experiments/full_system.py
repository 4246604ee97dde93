"""The paper's full-system experiment (Sec. V-C): the robot opens look-alike fronts from a starting guess.

Usage:
    screwgraph experiment full-system --trials 20 --prior wrong --out results/full-system

Each trial builds a seeded cabinet of four look-alike fronts (random sizes, placement within a few
centimetres and degrees of the default) and opens one of them; the target kind cycles through
``--kinds`` so that every kind gets the same number of trials. The starting guess comes from
``--prior`` (``none``, ``wrong``, ``truth``, ``noisy``, or ``network``: the vision prior from the camera
and a simulated click on the target's handle). The table counts successes per kind, failures by cause,
how often the starting guess was of the wrong type, and how often the robot succeeded although it was.
``wrong`` is wrong by construction; a ``network`` prior's type is compared with the truth (measured),
and when the vision step fails the trial runs without a prior (counted as ``vision failed``, not as
wrong). Writes ``results.json``, ``results.md`` and ``results.png`` (successes and failures per kind) into ``--out``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from screwgraph.errors import InputError
from screwgraph.world.cabinet import FRONT_KINDS, CabinetSpec, FrontSpec
from screwgraph.world.scene import DEFAULT_SCENE, SceneDescription

DEFAULT_KINDS = ("left", "right", "drawer", "top", "bottom", "slider")

#: Placement of the trial cabinets relative to the default scene's (0.8 m in front of the base).
#: Measured over 2 x 24 trials per prior (wrong, none): 39/40 doors and drawers open; the failure is a
#: top flap 0.27 m to the side whose rising handle leaves the workspace at 57 deg; see docs/simulation.md.
X_SHIFT_M, X_JITTER_M, Y_JITTER_M, YAW_JITTER_DEG = 0.0, 0.04, 0.05, 8.0


#: ``side`` is the default: measured with the wrong prior over 24 trials (seed 0), hinged doors and drawers
#: open 19/20 with it and 16/20 with ``facing``, where bottom flaps pulled down towards the base straight
#: behind them leave the arm's elbow range (docs/simulation.md).
PLACEMENTS = ("side", "facing")


def trial_scene(rng: np.random.Generator, kind: str, placement: str = "side") -> tuple[SceneDescription, str]:
    """A 2 x 2 cabinet of identical-looking fronts, one of which (the target, upper row) is of ``kind``.

    ``placement``: ``side`` jitters the cabinet around the default scene's position, so the target's
    handle may sit 0.2-0.27 m to the side of the robot; ``facing`` then slides the cabinet sideways so
    that the robot stands in front of the target (handle within ``Y_JITTER_M`` of the base), as a
    mobile base or the paper's set-up would place it.
    """
    others = [k for k in ("left", "right", "drawer", "top") if k != kind]
    kinds = [kind] + list(rng.choice(others, size=3, replace=False))
    # The target sits in the upper row, at the default scene's reachable heights (0.7-0.9 m): a low
    # drawer pulled 25 cm towards the robot leaves the iiwa's workspace (measured: 'unreachable').
    slot = int(rng.integers(2, 4))
    kinds[0], kinds[slot] = kinds[slot], kinds[0]
    width, height = float(rng.uniform(0.34, 0.46)), float(rng.uniform(0.3, 0.4))
    names = ("front_a", "front_b", "front_c", "front_d")
    fronts = [FrontSpec(n, k, width, height, mass_kg=float(rng.uniform(1.0, 3.0)),
                        slide_to="right" if i % 2 == 0 else "left") for i, (n, k) in enumerate(zip(names, kinds))]
    base = DEFAULT_SCENE.cabinets[0]
    x, y, _ = base.position_world_m
    cabinet = CabinetSpec(
        name="cabinet", rows=((fronts[0], fronts[1]), (fronts[2], fronts[3])),
        position_world_m=(x + float(rng.uniform(-X_JITTER_M, X_JITTER_M)) + X_SHIFT_M,
                          y + float(rng.uniform(-Y_JITTER_M, Y_JITTER_M)), 0.0),
        yaw_deg=base.yaw_deg + float(rng.uniform(-YAW_JITTER_DEG, YAW_JITTER_DEG)), depth_m=base.depth_m,
        plinth_height_m=base.plinth_height_m)
    scene = SceneDescription(cabinets=(cabinet,), camera=DEFAULT_SCENE.camera)
    if placement == "facing":
        handle_y = _handle_position_world(scene, names[slot])[1]
        px, py, pz = cabinet.position_world_m
        offset = float(rng.uniform(-Y_JITTER_M, Y_JITTER_M))
        cabinet = dataclasses.replace(cabinet, position_world_m=(px, py - handle_y + offset, pz))
        scene = SceneDescription(cabinets=(cabinet,), camera=DEFAULT_SCENE.camera)
    elif placement != "side":
        raise InputError(f"unknown placement {placement!r}; use one of {', '.join(PLACEMENTS)}")
    return scene, names[slot]


def _handle_position_world(scene: SceneDescription, front: str) -> np.ndarray:
    import mujoco

    from screwgraph.world.scene import build_scene

    model = build_scene(scene)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    return np.array(data.site(f"{front}_handle").xpos)


def run_full_system(trials: int, prior: str, seed: int = 0, kinds=DEFAULT_KINDS, progress=None,
                    placement: str = "side", base: str = "fixed") -> dict:
    """Run the trials; returns the JSON-ready results (per-trial records and the summary)."""
    from screwgraph.trials.open_trial import run_trial
    from screwgraph.trials.trial_config import TrialConfig

    records = []
    for i in range(trials):
        kind = kinds[i % len(kinds)]
        scene, front = trial_scene(np.random.default_rng([seed, i]), kind, placement)
        result = run_trial(TrialConfig(scene=scene, front=front, prior=prior, base=base, seed=seed * 1000 + i))
        record = result.to_json_dict()
        record.pop("history", None)
        record.update(trial=i, kind=kind, front=front)
        records.append(record)
        if progress is not None:
            progress(f"trial {i + 1}/{trials} {kind:7s} {'ok ' if record['success'] else 'FAIL'} "
                     f"({record.get('failure') or 'opened'}), est {record['joint_type_est']}")
    return {"prior": prior, "trials": trials, "seed": seed, "kinds": list(kinds), "placement": placement,
            "base": base, "records": records,
            "summary": summarise(records)}


def summarise(records: list[dict]) -> dict:
    by_kind = {}
    for kind in dict.fromkeys(r["kind"] for r in records):
        rs = [r for r in records if r["kind"] == kind]
        by_kind[kind] = {
            "trials": len(rs),
            "successes": sum(r["success"] for r in rs),
            "prior_wrong": sum(bool(r.get("prior_wrong")) for r in rs),
            "success_despite_wrong_prior": sum(r["success"] and bool(r.get("prior_wrong")) for r in rs),
            "vision_failed": sum(bool(r.get("vision") and r["vision"].get("failure")) for r in rs),
            "failures": dict(Counter(r.get("failure") or "unknown" for r in rs if not r["success"])),
            "type_correct": sum(r["joint_type_est"] == r["joint_type_true"] for r in rs),
            "mean_tangent_similarity": _mean([r["tangent_similarity"] for r in rs]),
            "limit_violations": sum(r["limit_violations"] for r in rs),
            "velocity_violations": sum(r.get("velocity_violations", 0) for r in rs),
        }
    hinged_or_drawer = [r for r in records if r["kind"] != "slider"]
    return {
        "by_kind": by_kind,
        "successes": sum(r["success"] for r in records),
        "prior_wrong": sum(bool(r.get("prior_wrong")) for r in records),
        "success_despite_wrong_prior": sum(r["success"] and bool(r.get("prior_wrong")) for r in records),
        "success_rate_doors_and_drawers": (sum(r["success"] for r in hinged_or_drawer) / len(hinged_or_drawer)
                                           if hinged_or_drawer else None),
        "sim_time_s": float(sum(r["sim_time_s"] for r in records)),
        "wall_time_s": float(sum(r["wall_time_s"] for r in records)),
    }


def _mean(values) -> float | None:
    finite = [float(v) for v in values if v is not None and np.isfinite(v)]
    return float(np.mean(finite)) if finite else None


def markdown_table(results: dict) -> str:
    s = results["summary"]
    network = results["prior"] == "network"
    lines = [f"# Full-system experiment (prior: {results['prior']}, {results['trials']} trials, seed {results['seed']}, "
             f"placement: {results.get('placement', 'side')}, base: {results.get('base', 'fixed')})",
             "",
             "| kind | successes | prior wrong | success with wrong prior | type right | mean TS | failures |"
             + (" vision failed |" if network else ""),
             "|---|---|---|---|---|---|---|" + ("---|" if network else "")]
    for kind, k in s["by_kind"].items():
        failures = ", ".join(f"{c} {n}" for c, n in k["failures"].items()) or "-"
        ts = k["mean_tangent_similarity"]
        lines.append(f"| {kind} | {k['successes']}/{k['trials']} | {k['prior_wrong']} | "
                     f"{k['success_despite_wrong_prior']} | {k['type_correct']}/{k['trials']} | "
                     f"{'-' if ts is None or not np.isfinite(ts) else f'{ts:.3f}'} | {failures} |"
                     + (f" {k['vision_failed']} |" if network else ""))
    rate = s["success_rate_doors_and_drawers"]
    n = sum(k["trials"] for k in s["by_kind"].values())
    failed = sum(k["vision_failed"] for k in s["by_kind"].values())
    lines += ["", f"{s['successes']}/{n} successes; in {s['success_despite_wrong_prior']} of them the starting "
              f"guess was of the wrong type (wrong in {s['prior_wrong']} of the {n} trials"
              + (f"; measured against the truth; the vision step failed, so no prior, in {failed})." if network
                 else ")."),
              "", f"Hinged doors and drawers: {'-' if rate is None else f'{100 * rate:.0f} %'} success. "
              f"Limit violations: {sum(k['limit_violations'] for k in s['by_kind'].values())}, velocity violations: "
              f"{sum(k['velocity_violations'] for k in s['by_kind'].values())}. "
              f"Simulated {s['sim_time_s']:.0f} s in {s['wall_time_s']:.0f} s of wall time."]
    return "\n".join(lines) + "\n"


def run_from_args(args) -> int:
    if args.trials < 1:
        raise InputError(f"--trials must be at least 1; got {args.trials}")
    kinds = tuple(k.strip() for k in args.kinds.split(",") if k.strip())
    bad = [k for k in kinds if k not in FRONT_KINDS]
    if bad or not kinds:
        raise InputError(f"--kinds: unknown front kind(s) {bad}; use a comma-separated subset of {', '.join(FRONT_KINDS)}")
    start = time.perf_counter()

    def progress(message: str) -> None:
        print(f"[{time.perf_counter() - start:7.1f} s] {message}", file=sys.stderr, flush=True)

    results = run_full_system(args.trials, args.prior, args.seed, kinds, progress, args.placement, args.base)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    table = markdown_table(results)
    (out / "results.md").write_text(table)
    from screwgraph.experiments.full_system_report import plot_outcomes

    plot_outcomes(results, out / "results.png")
    print(table)
    print(f"wrote {out / 'results.json'}, {out / 'results.md'} and {out / 'results.png'}")
    return 0
