"""``screwgraph bench estimator``: online update latency, and the time of one batch estimate per form of the graph.

Usage:
    screwgraph bench estimator --sizes 50,200,1000 --out results/bench-estimator.json
    screwgraph bench estimator --batch-sizes 3,10,20,100,1000 --out results/bench-estimator.json

Batch per call (``--batch-sizes``; ``--ripl-python`` adds the authors' ripl-articulation on the same poses,
see ``ripl_peer``): ``estimate_articulation`` on N noisy poses (``noisy`` profile) of one
door over 20 degrees, in-process (start-up paid once), for each form of the graph (``EstimatorConfig.angles``:
the paper's graph with part poses and angles as variables, and the eliminated one of issue 12). CPU time
(``time.process_time``) and wall time, median over ``--repeats`` calls; each form's type and tangent
similarity to the true door over the measured arc, so that a speed-up is shown with the answers it gave.

Online (``--sizes``): a 90-degree door is streamed (``noisy`` profile, which makes nearly every control-loop
pose a selected measurement) into the online estimator. For each size N the table reports the CPU time of
the updates of measurements N-49 .. N that were not batch re-solves (median, 99th percentile, max), how many
of those 50 were re-solves, the mean over all N updates (re-solves included: the amortised cost), and the
time of one batch estimate of all N measurements. Numbers depend on the machine; docs/benchmarks.md quotes
them with the machine they came from.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from screwgraph.errors import InputError
from screwgraph.estimation.estimator_config import EstimatorConfig
from screwgraph.estimation.online_estimator import (
    OnlineArticulationEstimator,
    OnlineConfig,
)
from screwgraph.noise_profile import NOISE_PROFILES
from screwgraph.synthetic import noisy_pose, sample_door

WINDOW = 50


def bench_online(sizes: list[int], seed: int = 0) -> list[dict]:
    """Per size N: the online updates of measurements N-WINDOW+1 .. N (median, p99, max; CPU time), how many
    of them were batch re-solves, the mean over every update so far (the amortised cost) and one batch re-solve."""
    noise = NOISE_PROFILES["noisy"]
    rng = np.random.default_rng(seed)
    truth = sample_door(rng)
    n_max = max(sizes)
    est = OnlineArticulationEstimator(OnlineConfig(estimator=EstimatorConfig(noise=noise)))
    cpu, resolved = [], []
    for theta in np.linspace(0.0, np.pi / 2, int(n_max * 1.2)):
        resolves, start = est.batch_resolves, time.process_time()
        if est.add_pose(noisy_pose(truth.grasp_pose(theta), noise, rng)):
            cpu.append(time.process_time() - start)
            resolved.append(est.batch_resolves > resolves)
        if est.n_measurements >= n_max:
            break
    cpu, resolved = np.array(cpu) * 1e3, np.array(resolved)
    rows = []
    for n in sizes:
        window, was = cpu[max(0, n - WINDOW):n], resolved[max(0, n - WINDOW):n]
        updates = window[~was]
        rows.append({"n_measurements": n, "update_median_ms": float(np.median(updates)),
                     "update_p99_ms": float(np.percentile(updates, 99)), "update_max_ms": float(updates.max()),
                     "resolves_in_window": int(was.sum()), "amortised_mean_ms": float(cpu[:n].mean())})
    for row in rows:
        row["batch_solve_s"] = _batch_time(est, row["n_measurements"])
    return rows


def _batch_time(est: OnlineArticulationEstimator, n: int) -> float:
    from screwgraph.estimation.batch_estimator import estimate_articulation

    start = time.perf_counter()
    estimate_articulation(est.trajectory().subset(np.arange(n)), est.config.estimator)
    return time.perf_counter() - start


def bench_batch(sizes: list[int], repeats: int = 5, seed: int = 0, forms=("variables", "eliminated"),
                ripl_python: str | None = None) -> list[dict]:
    """One row per size: per form the median CPU and wall ms of a batch estimate, its type and similarity;
    with ``ripl_python``, also ripl's on the same poses (``ripl_peer``; CPU only, wall time is not comparable
    across the two processes)."""
    from screwgraph.estimation.batch_estimator import estimate_articulation
    from screwgraph.metrics import tangent_similarity
    from screwgraph.synthetic import measure

    noise = NOISE_PROFILES["noisy"]
    rows, problems = [], []
    for n in sizes:
        rng = np.random.default_rng([seed, n])
        truth = sample_door(rng)
        span = np.deg2rad(20.0)
        trajectory = measure(truth, np.linspace(0.0, span, n), noise, rng)
        problems.append((trajectory, truth, span))
        row = {"poses": n}
        for form in forms:
            config = EstimatorConfig(noise=noise, angles=form)
            cpu, wall = [], []
            for _ in range(max(1, repeats if n <= 100 else 1)):
                c0, w0 = time.process_time(), time.perf_counter()
                estimate = estimate_articulation(trajectory, config)
                cpu.append(time.process_time() - c0)
                wall.append(time.perf_counter() - w0)
            row[form] = {"cpu_ms": 1e3 * float(np.median(cpu)), "wall_ms": 1e3 * float(np.median(wall)),
                         "joint_type": estimate.joint_type.value,
                         "similarity_to_truth": tangent_similarity(estimate.twist_world, truth.grasp_position,
                                                                   truth.grasp_velocity, span)}
        rows.append(row)
    if ripl_python is not None:
        from screwgraph.benchmarks.ripl_peer import run_ripl
        from screwgraph.screw import paper_joint_type

        answers = run_ripl(ripl_python, [t for t, _, _ in problems], max(1, repeats))
        for row, answer, (_, truth, span) in zip(rows, answers, problems):
            row["ripl"] = {"cpu_ms": answer["cpu_ms"], "wall_ms": None,
                           "joint_type": paper_joint_type(answer["twist_world"]).value,
                           "similarity_to_truth": tangent_similarity(answer["twist_world"], truth.grasp_position,
                                                                     truth.grasp_velocity, span)}
    return rows


def _print_batch(rows: list[dict], forms) -> None:
    head = " | ".join(f"{f} CPU ms | {f} wall ms | {f} type, similarity" for f in forms)
    print(f"| poses | {head} | CPU ratio |")
    print("|---" * (2 + 3 * len(forms)) + "|")
    for r in rows:
        cells = " | ".join(f"{r[f]['cpu_ms']:.1f} | {_ms(r[f]['wall_ms'])} | {r[f]['joint_type']}, {r[f]['similarity_to_truth']:.3f}"
                           for f in forms)
        ratio = r[forms[0]]["cpu_ms"] / r[forms[-1]]["cpu_ms"]
        print(f"| {r['poses']} | {cells} | {ratio:.1f} |")
    print("(CPU ratio: the first form's over the last's)")


def _ms(value) -> str:
    return "n/a" if value is None else f"{value:.1f}"


def _sizes(flag: str, text: str, minimum: int, why: str) -> list[int]:
    """The sorted sizes of a comma-separated flag; InputError if one is not an integer or below ``minimum``."""
    try:
        sizes = sorted(int(s) for s in text.split(","))
    except ValueError:
        raise InputError(f"{flag} must be comma-separated integers; got {text!r}") from None
    if sizes[0] < minimum:
        raise InputError(f"{flag} must all be at least {minimum} ({why}); got {sizes[0]}")
    return sizes


def run_from_args(args) -> int:
    sizes = _sizes("--sizes", args.sizes, WINDOW, f"the latency window is {WINDOW}")
    report = {}
    if args.batch_sizes:
        batch_sizes = _sizes("--batch-sizes", args.batch_sizes, 3, "poses of one door")
        from screwgraph.benchmarks.ripl_peer import ripl_python

        python = ripl_python(args.ripl_python)
        report["batch"] = bench_batch(batch_sizes, args.repeats, args.seed, ("variables", "eliminated"), python)
        forms = ("ripl", "variables", "eliminated") if python else ("variables", "eliminated")
        _print_batch(report["batch"], forms)
    if args.batch_sizes and not args.online:
        return _write(args.out, report)
    rows = bench_online(sizes, args.seed)
    print(f"| measurements | update median (ms) | p99 (ms) | max (ms) | re-solves in the last {WINDOW} | "
          "amortised mean (ms) | batch estimate (s) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['n_measurements']} | {r['update_median_ms']:.2f} | {r['update_p99_ms']:.2f} | {r['update_max_ms']:.2f} | "
              f"{r['resolves_in_window']} | {r['amortised_mean_ms']:.2f} | {r['batch_solve_s']:.2f} |")
    return _write(args.out, {**report, "rows": rows, "targets_ms": {"update_median": 0.1, "update_p99": 1.0}})


def _write(path: str, report: dict) -> int:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1))
    print(f"wrote {out}")
    return 0
