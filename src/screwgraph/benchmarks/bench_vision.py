"""``screwgraph bench vision``: time per click of the vision prior (mask, flow network, fit) on one core.

Usage:
    screwgraph bench vision --repeats 20 --out results/bench-vision.json

The default scene (:data:`~screwgraph.world.scene.DEFAULT_SCENE`) seen by its default camera
(``SimWorld(DEFAULT_SCENE).camera``: 640 x 480), with the arm turned out of the view as a trial turns it
before it captures (:data:`~screwgraph.trials.network_prior.LOOK_AWAY_Q_RAD`), one click per front
on the pixel of its handle site. The process is pinned to one CPU core, and torch and the BLAS of numpy
and scipy run on one thread (:func:`~screwgraph.perception.blas_threads.set_blas_threads`; ``vision_prior``
also does so during each call). Each front gets one warm-up call of
:func:`~screwgraph.perception.vision_prior.vision_prior` (the closed loop's pipeline with its defaults:
geometric mask, the network on its subsets of the masked points, the default fit; ``--subsets N`` sets
the number of subsets), then ``repeats`` timed calls. The table gives the median and 95th percentile of
the wall time of each stage (``mask``: segmentation; ``cloud``: back-projection and subsampling;
``network``; ``fit``) and of the whole call, the CPU time of the whole call, the fit time of every
method on the same flow, and the mask's IoU with the simulator's segmentation. The target is a total of
at most 100 ms per click (:data:`TARGET_TOTAL_MS`). Other processes on the same core slow every stage
(the CPU time grows too, on this virtual machine): the JSON records the load average before and after.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from screwgraph.errors import InputError
from screwgraph.perception.blas_threads import set_blas_threads

TARGET_TOTAL_MS = 100.0
STAGES = ("segment", "cloud", "network", "fit", "total")


def _stats_ms(seconds) -> dict:
    ms = 1e3 * np.asarray(seconds, dtype=float)
    return {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95))}


def bench_vision(repeats: int = 20, n_subsets: int | None = None) -> dict:
    """Per-front timings (see the module docstring); call after :func:`~screwgraph.benchmarks.bench_sim.pin_to_one_core`."""
    import torch

    from screwgraph.flow_training.ground_truth_flow import front_mask
    from screwgraph.flow_training.random_front_views import prefer_single_thread_rendering
    from screwgraph.perception.affordance_prior import METHODS, prior_from_flow
    from screwgraph.perception.flow_network import load_flow_network
    from screwgraph.perception.point_cloud import project_points_world
    from screwgraph.perception.vision_prior import vision_prior
    from screwgraph.trials.network_prior import LOOK_AWAY_Q_RAD
    from screwgraph.world.scene import DEFAULT_SCENE
    from screwgraph.world.sim_world import SimWorld

    if repeats < 1:
        raise InputError(f"--repeats must be at least 1; got {repeats}")
    if n_subsets is not None and n_subsets < 1:
        raise InputError(f"--subsets must be at least 1; got {n_subsets}")
    options = {} if n_subsets is None else {"n_subsets": n_subsets}
    torch.set_num_threads(1)
    blas = set_blas_threads(1)  # after the imports above, which load scipy's BLAS too
    prefer_single_thread_rendering()
    network = load_flow_network()
    with SimWorld(DEFAULT_SCENE, q0_rad=LOOK_AWAY_Q_RAD) as world:
        frame = world.camera.capture()
        fronts = {}
        for name in world.front_names:
            uv, _ = project_points_world(frame, world.data.site(f"{name}_handle").xpos[None])
            fronts[name] = (world.front_kind(name), (float(uv[0, 0]), float(uv[0, 1])),
                            front_mask(world.model, frame, name))
    rows, pooled = [], {stage: [] for stage in STAGES + ("cpu",)}
    for name, (kind, click, oracle) in fronts.items():
        vision_prior(frame, click, network=network, **options)  # warm-up
        times = {stage: [] for stage in STAGES + ("cpu",)}
        fit_times = {method: [] for method in METHODS}
        result = None
        for _ in range(repeats):
            cpu = time.process_time()
            result = vision_prior(frame, click, network=network, **options)
            times["cpu"].append(time.process_time() - cpu)
            if result.failure is not None:
                raise InputError(f"the vision prior failed on {name} of the default scene: {result.failure}")
            for stage in STAGES:
                times[stage].append(result.timings_s[stage])
            for method in METHODS:
                t = time.perf_counter()
                prior_from_flow(result.points_cam, result.flow_cam, frame.T_world_cam, result.grasp_point_cam,
                                method=method)
                fit_times[method].append(time.perf_counter() - t)
        iou = float((result.mask & oracle).sum() / max((result.mask | oracle).sum(), 1))
        row = {"front": name, "kind": kind, "joint_type": result.fit.joint_type.value, "fit_method": result.fit.method,
               "mask_iou": iou, "mask_pixels": result.n_mask_pixels, "network_points": len(result.points_cam),
               **{stage: _stats_ms(times[stage]) for stage in STAGES}, "cpu_total": _stats_ms(times["cpu"]),
               "fit_by_method": {m: _stats_ms(v) for m, v in fit_times.items()}}
        rows.append(row)
        for stage, values in times.items():
            pooled[stage].extend(values)
    overall = {stage: _stats_ms(pooled[stage]) for stage in STAGES}
    overall["cpu_total"] = _stats_ms(pooled["cpu"])
    return {"rows": rows, "all": overall, "repeats": repeats, "n_subsets": n_subsets or "default",
            "torch_threads": torch.get_num_threads(), "single_threaded_blas": blas,
            "target_total_ms": TARGET_TOTAL_MS}


def _cell(stats: dict) -> str:
    return f"{stats['median_ms']:.1f} / {stats['p95_ms']:.1f}"


def run_from_args(args) -> int:
    from screwgraph.benchmarks.bench_sim import pin_to_one_core

    if args.repeats < 1:
        raise InputError(f"--repeats must be at least 1; got {args.repeats}")
    if args.subsets is not None and args.subsets < 1:
        raise InputError(f"--subsets must be at least 1; got {args.subsets}")
    core = pin_to_one_core()
    load_before = os.getloadavg() if hasattr(os, "getloadavg") else None
    result = bench_vision(args.repeats, args.subsets)
    result.update(core=core, load_average_before=load_before,
                  load_average_after=os.getloadavg() if hasattr(os, "getloadavg") else None)
    print(f"| front | kind | mask IoU | network points | mask | cloud | network | fit | total | CPU total |  "
          f"(ms, median / p95 of {args.repeats}; core {core})")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in result["rows"]:
        print(f"| {r['front']} | {r['kind']} | {r['mask_iou']:.3f} | {r['network_points']} | {_cell(r['segment'])} | "
              f"{_cell(r['cloud'])} | "
              f"{_cell(r['network'])} | {_cell(r['fit'])} | {_cell(r['total'])} | {_cell(r['cpu_total'])} |")
    a = result["all"]
    print(f"| all | | | | {_cell(a['segment'])} | {_cell(a['cloud'])} | {_cell(a['network'])} | {_cell(a['fit'])} | "
          f"**{_cell(a['total'])}** | {_cell(a['cpu_total'])} |")
    methods = ", ".join(f"{m} {np.median([r['fit_by_method'][m]['median_ms'] for r in result['rows']]):.1f} ms"
                        for m in result["rows"][0]["fit_by_method"])
    met = a["total"]["median_ms"] <= TARGET_TOTAL_MS
    print(f"fit of the same flow, median over fronts: {methods}; target total <= {TARGET_TOTAL_MS:.0f} ms: "
          f"{'met' if met else 'NOT met'} (median {a['total']['median_ms']:.1f} ms, "
          f"p95 {a['total']['p95_ms']:.1f} ms); "
          f"load average before {load_before}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print(f"wrote {out}")
    return 0
