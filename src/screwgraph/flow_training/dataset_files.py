"""Flow datasets on disk: samples as column arrays in ``.npz`` files, rendered in resumable chunks.

Usage:
    python -m screwgraph.flow_training.dataset_files --out /tmp/flow-data --samples 2000 --seed 0

A file holds the columns of :class:`~screwgraph.flow_training.flow_dataset.FlowSample` (one row per sample)
and, in ``meta``, the seed and the :class:`~screwgraph.flow_training.flow_dataset.FlowDatasetConfig` it was
made with, so that a resumed :func:`generate_dataset_files` refuses a chunk made with other settings instead
of mixing it in. Loading a dataset needs only numpy; rendering
(:mod:`~screwgraph.flow_training.random_front_views`) imports the simulator when it runs.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from screwgraph.errors import InputError
from screwgraph.flow_training.flow_dataset import KIND_NAMES, FlowDatasetConfig, FlowSample
from screwgraph.flow_training.random_front_views import generate_samples, prefer_single_thread_rendering

_ARRAY_FIELDS = ("points_cam", "flow_cam", "flow_scale", "kind", "joint_state", "axis_direction_cam",
                 "axis_point_cam", "T_world_cam", "is_part")


def stack_samples(samples: list[FlowSample]) -> dict[str, np.ndarray]:
    """Column arrays of ``samples`` (what :func:`save_dataset` writes)."""
    if not samples:
        raise InputError("no samples to stack")
    return {field: np.stack([np.asarray(getattr(s, field)) for s in samples]) for field in _ARRAY_FIELDS}


def save_dataset(samples: list[FlowSample], path: str | Path, config: FlowDatasetConfig, seed: int) -> Path:
    """Write ``samples`` as a compressed ``.npz`` (with the config and seed as JSON in ``meta``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = stack_samples(samples)
    arrays["points_cam"] = arrays["points_cam"].astype(np.float32)
    arrays["flow_cam"] = arrays["flow_cam"].astype(np.float32)
    meta = json.dumps({"seed": seed, "config": asdict(config), "kind_names": KIND_NAMES})
    np.savez_compressed(path, meta=np.array(meta), **arrays)
    return path


def load_dataset(path: str | Path) -> dict[str, np.ndarray]:
    """Column arrays of a dataset file or of every ``*.npz`` in a folder (concatenated in name order)."""
    path = Path(path)
    files = sorted(path.glob("*.npz")) if path.is_dir() else [path]
    if not files or not all(f.is_file() for f in files):
        raise InputError(f"no flow dataset at {path} (expected an .npz file or a folder of them)")
    parts = []
    for f in files:
        with np.load(f) as npz:
            missing = [k for k in _ARRAY_FIELDS if k not in npz]
            if missing:
                raise InputError(f"{f}: not a flow dataset, missing {missing}")
            parts.append({k: npz[k] for k in _ARRAY_FIELDS})
    return {k: np.concatenate([p[k] for p in parts]) for k in _ARRAY_FIELDS}


def _chunk_is_usable(path: Path, n: int, config: FlowDatasetConfig, seed: int) -> bool:
    """Whether an existing chunk was made with this config and seed and holds at least ``n`` samples."""
    if not path.exists():
        return False
    with np.load(path) as npz:
        meta = json.loads(str(npz["meta"])) if "meta" in npz else {}
        count = len(npz["kind"]) if "kind" in npz else 0
    if meta.get("seed") != seed or meta.get("config") != json.loads(json.dumps(asdict(config))):
        raise InputError(f"{path} was made with another seed or dataset config; use another --data-dir "
                         "or delete it")
    return count >= n


def _generate_chunk(path: Path, seed: int, n: int, config: FlowDatasetConfig, first_cabinet: int,
                    max_cabinets: int) -> float:
    t0 = time.perf_counter()
    samples = generate_samples(seed, n, config, first_cabinet=first_cabinet, max_cabinets=max_cabinets)
    save_dataset(samples, path, config, seed)
    return time.perf_counter() - t0


def generate_dataset_files(folder: str | Path, seed: int, n_samples: int,
                           config: FlowDatasetConfig = FlowDatasetConfig(), chunk: int = 1000, workers: int = 1,
                           log=print) -> list[Path]:
    """Generate ``n_samples`` into ``folder/flow_s<seed>_<k>.npz`` chunks of ``chunk`` samples.

    Chunk ``k`` draws its cabinets from ``[seed, k * C + i]`` (C: twice the cabinets a chunk needs, room
    for rejected views), so a chunk is the same whichever chunks were made before and an interrupted run
    resumes where it stopped: existing chunks with this seed and config are kept (a chunk with another
    one is an error). ``workers`` processes render chunks in parallel. Returns the chunk paths in order;
    the last may hold more samples than needed (the first ``n_samples`` are the dataset).
    """
    folder = Path(folder)
    cabinets_per_chunk = math.ceil(chunk / config.samples_per_cabinet) * 2
    jobs, paths = [], []
    for k in range(math.ceil(n_samples / chunk)):
        path = folder / f"flow_s{seed}_{k:03d}.npz"
        n = min(chunk, n_samples - k * chunk)
        paths.append(path)
        if not _chunk_is_usable(path, n, config, seed):
            jobs.append((path, seed, n, config, k * cabinets_per_chunk, cabinets_per_chunk))
    t0 = time.perf_counter()
    if workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            seconds = _generate_chunk(*job)
            log(f"  wrote {job[0]} ({job[2]} samples in {seconds:.0f} s)")
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # Spawned, not forked: each worker needs its own OpenGL context.
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [(job, pool.submit(_generate_chunk, *job)) for job in jobs]
            for job, future in futures:
                seconds = future.result()
                log(f"  wrote {job[0]} ({job[2]} samples in {seconds:.0f} s, {time.perf_counter() - t0:.0f} s so far)")
    return paths


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Render flow-network training samples into .npz chunks.")
    parser.add_argument("--out", required=True, help="output folder (datasets are not committed)")
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--chunk", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args(argv)
    prefer_single_thread_rendering()
    t0 = time.perf_counter()
    generate_dataset_files(args.out, args.seed, args.samples, chunk=args.chunk, workers=args.workers)
    print(f"{args.samples} samples in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
