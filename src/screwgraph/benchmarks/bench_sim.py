"""``screwgraph bench sim``: how much faster than real time the closed loop runs, on one core.

Usage:
    screwgraph bench sim --out results/bench-sim.json

Runs one opening trial per front of the default scene (prior ``none``, so the estimator does all the
work) with the process pinned to one CPU core, and reports simulated time, wall time and their ratio
(the real-time factor; the target is at least 2). The wall time includes physics, the joint impedance
controller, forward kinematics, the online estimator and the QP inverse kinematics; no rendering.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

TARGET_REAL_TIME_FACTOR = 2.0


def pin_to_one_core() -> int | None:
    """Restrict this process to one CPU core (Linux); returns the core, or None where unsupported."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    core = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    return core


def bench_sim(prior: str = "none", seed: int = 0) -> list[dict]:
    from screwgraph.trials.open_trial import run_trial
    from screwgraph.trials.trial_config import TrialConfig
    from screwgraph.world.scene import DEFAULT_SCENE

    rows = []
    for front in DEFAULT_SCENE.front_names():
        kind = next(f.kind for c in DEFAULT_SCENE.cabinets for f in c.fronts if f.name == front)
        r = run_trial(TrialConfig(scene=DEFAULT_SCENE, front=front, prior=prior, seed=seed))
        rows.append({"front": front, "kind": kind, "success": bool(r.success), "sim_time_s": r.sim_time_s,
                     "wall_time_s": r.wall_time_s, "real_time_factor": r.sim_time_s / max(r.wall_time_s, 1e-9)})
    return rows


def run_from_args(args) -> int:
    core = pin_to_one_core()
    rows = bench_sim(args.prior, args.seed)
    total_sim = sum(r["sim_time_s"] for r in rows)
    total_wall = sum(r["wall_time_s"] for r in rows)
    print(f"| front | kind | success | sim time (s) | wall time (s) | real-time factor |  (core {core})")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['front']} | {r['kind']} | {r['success']} | {r['sim_time_s']:.1f} | {r['wall_time_s']:.1f} | "
              f"{r['real_time_factor']:.2f} |")
    factor = total_sim / max(total_wall, 1e-9)
    print(f"| all | | | {total_sim:.1f} | {total_wall:.1f} | {factor:.2f} |")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows, "real_time_factor": factor, "core": core, "prior": args.prior,
                               "target_real_time_factor": TARGET_REAL_TIME_FACTOR}, indent=1))
    print(f"wrote {out}")
    return 0
