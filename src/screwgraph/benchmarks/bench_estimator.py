"""``screwgraph bench estimator``: online update latency and batch solve time.

Usage:
    screwgraph bench estimator --sizes 50,200,1000 --out results/bench-estimator.json

A 90-degree door is streamed (``noisy`` profile, which makes nearly every control-loop pose a
selected measurement) into the online estimator. For each size N the table reports the median and
95th percentile wall time of the graph updates for measurements N-20 .. N (so "with N measurements in
the graph"), and the time of one batch re-solve of all N measurements. Numbers depend on the machine;
docs/benchmarks.md quotes them with the machine they came from.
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

WINDOW = 20


def bench_online(sizes: list[int], seed: int = 0) -> list[dict]:
    noise = NOISE_PROFILES["noisy"]
    rng = np.random.default_rng(seed)
    truth = sample_door(rng)
    n_max = max(sizes)
    est = OnlineArticulationEstimator(OnlineConfig(estimator=EstimatorConfig(noise=noise)))
    for theta in np.linspace(0.0, np.pi / 2, int(n_max * 1.2)):
        est.add_pose(noisy_pose(truth.grasp_pose(theta), noise, rng))
        if est.n_measurements >= n_max:
            break
    times = np.array(est.update_times_s)
    rows = []
    for n in sizes:
        window = times[max(0, n - WINDOW):n] * 1e3
        rows.append({"n_measurements": n, "update_median_ms": float(np.median(window)),
                     "update_p95_ms": float(np.percentile(window, 95))})
    start = time.perf_counter()
    est.solve_batch()
    rows[-1]["batch_solve_s"] = time.perf_counter() - start
    for row in rows[:-1]:
        row["batch_solve_s"] = _batch_time(est, row["n_measurements"])
    return rows


def _batch_time(est: OnlineArticulationEstimator, n: int) -> float:
    from screwgraph.estimation.batch_estimator import estimate_articulation

    start = time.perf_counter()
    estimate_articulation(est.trajectory().subset(np.arange(n)), est.config.estimator)
    return time.perf_counter() - start


def run_from_args(args) -> int:
    try:
        sizes = sorted(int(s) for s in args.sizes.split(","))
    except ValueError:
        raise InputError(f"--sizes must be comma-separated integers; got {args.sizes!r}") from None
    if sizes[0] < 25:
        raise InputError(f"--sizes must all be at least 25 (the latency window is {WINDOW}); got {sizes[0]}")
    rows = bench_online(sizes, args.seed)
    print("| measurements in graph | update median (ms) | update p95 (ms) | batch solve (s) |")
    print("|---|---|---|---|")
    for r in rows:
        print(f"| {r['n_measurements']} | {r['update_median_ms']:.2f} | {r['update_p95_ms']:.2f} | {r['batch_solve_s']:.2f} |")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows, "target_update_median_ms_at_200": 1.0}, indent=1))
    print(f"wrote {out}")
    return 0
