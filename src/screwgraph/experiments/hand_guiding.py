"""The paper's hand-guiding experiment (Sec. V-B), on synthetic and real recorded trajectories.

Usage:
    screwgraph experiment hand-guiding --trials 50 --out results/hand-guiding

Two studies, as in the paper's Fig. 5: (1) fixed windows -- the first 0.5, 1, 2, 5, 10 degrees of a
door (drawers: the same arc length as a 0.45 m door), ``scoring.WINDOW_MEASUREMENTS`` evenly spaced poses;
(2) N = 2 .. 20 poses evenly spaced over the whole range (doors 90 degrees, drawers 0.40 m). Score:
tangent similarity over the path to 90 degrees / 0.40 m, and joint-type accuracy. Methods: this
estimator with its default type rule (curvature evidence), with BIC model selection and with the
paper's ``|omega| < 0.01`` rule, the two-pose
shortcut ``Log(T_0^-1 T_last)`` and a Sturm-style circle/line fit. Writes ``results.json``,
``results.md`` and one PNG per noise profile into ``--out``.
"""

from __future__ import annotations

import json
import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from screwgraph.errors import ScrewgraphError
from screwgraph.experiments import hand_guiding_real, hand_guiding_report
from screwgraph.experiments import hand_guiding_scoring as scoring
from screwgraph.experiments.hand_guiding_synthetic import synthetic_study


def run_from_args(args) -> int:
    if args.trials < 1:
        raise ScrewgraphError(f"--trials must be at least 1; got {args.trials}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    progress = lambda msg: print(f"[{time.perf_counter() - start:7.1f} s] {msg}", file=sys.stderr, flush=True)  # noqa: E731
    workers = args.workers
    if workers < 1:
        raise ScrewgraphError(f"--workers must be at least 1; got {workers}")
    methods = scoring.METHODS[:1] + (scoring.GIVEN_NOISE_METHOD,) * args.given_noise + scoring.METHODS[1:]
    results = {"config": {"trials": args.trials, "seed": args.seed, "windows_deg": list(scoring.WINDOWS_DEG),
                          "window_measurements": scoring.WINDOW_MEASUREMENTS, "n_study": list(scoring.N_STUDY),
                          "methods": list(methods)}}
    # The trajectories are drawn in this process, the scoring runs on the workers: the same results for any
    # number of them. ``spawn``: the workers import the estimator afresh (see campaign.py for the same rule).
    pool = None if workers == 1 else ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
    try:
        results["synthetic"] = synthetic_study(args.trials, args.seed, progress, pool, methods)
        if not args.no_real:
            results["real"] = hand_guiding_real.real_study(args.real_dir, progress, pool, methods)
    finally:
        if pool is not None:
            pool.shutdown()
    results["wall_time_s"] = time.perf_counter() - start
    (out / "results.json").write_text(json.dumps(results, indent=1))
    markdown = hand_guiding_report.markdown(results)
    (out / "results.md").write_text(markdown)
    for png in hand_guiding_report.plot(results, out):
        print(f"wrote {png}", file=sys.stderr)
    print(markdown)
    print(f"wrote {out / 'results.json'} and {out / 'results.md'}", file=sys.stderr)
    return 0
