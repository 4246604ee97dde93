"""Training and evaluation of the articulation-flow network on rendered procedural cabinets.

Usage:
    python -m screwgraph.flow_training.train_flow --out src/screwgraph/data/flow_network.pt
    python -m screwgraph.flow_training.train_flow --out /tmp/flow.pt --samples 400 --epochs 2 --unseen-samples 0

The training data (:mod:`~screwgraph.flow_training.flow_dataset`) is rendered into ``--data-dir`` (default
``results/flow-data``, not committed) the first time and read from there afterwards. Three disjoint
streams of random cabinets are used: training ``[seed, i]``, validation ``[seed + 10000, i]`` and, after
training, a test on cabinets never seen ``[seed + 20000, i]`` (:data:`VAL_SEED_OFFSET`,
:data:`UNSEEN_SEED_OFFSET`). Every epoch prints and logs the training loss, the validation loss and the
validation flow metrics (:func:`evaluate_flow_network`); ``--log-dir`` (default ``results/flow-training``)
gets ``log.json`` and ``curve.png``. The weights of the epoch with the lowest validation loss are written
to ``--out``.

Augmentation: each sample is mirrored left-right (camera x -> -x, points and flow alike) with
probability 1/2; a mirrored left-hinged door is a right-hinged door, so this is still a valid sample.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from screwgraph.errors import InputError
from screwgraph.flow_training.dataset_files import generate_dataset_files, load_dataset, stack_samples
from screwgraph.flow_training.flow_dataset import KIND_NAMES, FlowDatasetConfig
from screwgraph.flow_training.flow_loss import flow_loss
from screwgraph.flow_training.random_front_views import generate_samples, prefer_single_thread_rendering
from screwgraph.perception.articulation_flow import MOVING_FLOW_MIN, normalise_points
from screwgraph.perception.flow_network import (
    FlowNetwork,
    parameter_count,
    save_flow_network,
)
from screwgraph.perception.pointnet_layers import point_geometry

VAL_SEED_OFFSET = 10_000
UNSEEN_SEED_OFFSET = 20_000


@dataclass(frozen=True)
class FlowEvaluation:
    """Flow metrics on the moving points (true normalised flow at least ``MOVING_FLOW_MIN`` long).

    ``cosine_mean`` is the mean over samples of each sample's mean cosine similarity between predicted and
    true flow; ``rmse`` the root mean squared flow-vector error over all moving points (flow is normalised,
    so 1 is the length of the fastest point's flow); ``per_kind`` the same two per front kind, with counts.
    """

    n_samples: int
    cosine_mean: float
    cosine_median: float
    rmse: float
    per_kind: dict[str, dict[str, float]] = field(default_factory=dict)

    def line(self) -> str:
        kinds = ", ".join(f"{k} {v['cosine_mean']:.2f}" for k, v in self.per_kind.items())
        return f"cos {self.cosine_mean:.3f} (median {self.cosine_median:.3f}), rmse {self.rmse:.3f}; per kind: {kinds}"


class PreparedData:
    """Normalised points, target flow, kinds and the precomputed :class:`PointGeometry` of a dataset."""

    def __init__(self, arrays: dict[str, np.ndarray], batch_size: int = 256):
        points = arrays["points_cam"].astype(float)
        if len(points) == 0:
            raise InputError("empty flow dataset")
        self.points = torch.as_tensor(np.stack([normalise_points(p)[0] for p in points]), dtype=torch.float32)
        self.flow = torch.as_tensor(arrays["flow_cam"], dtype=torch.float32)
        self.kind = np.asarray(arrays["kind"], dtype=int)
        self.is_part = torch.as_tensor(np.asarray(arrays["is_part"], dtype=bool))
        #: context points per sample (the part's points come first; see flow_dataset)
        self.context_points = int((~self.is_part).sum(axis=1).max()) if len(self.is_part) else 0
        parts = [point_geometry(self.points[i:i + batch_size]) for i in range(0, len(self.points), batch_size)]
        self.geometry = type(parts[0])(*(torch.cat(ts) for ts in zip(*parts)))

    def __len__(self) -> int:
        return len(self.points)


def predict_prepared(network: FlowNetwork, data: PreparedData, batch_size: int = 128) -> torch.Tensor:
    network.eval()
    with torch.no_grad():
        out = [network(data.points[i:i + batch_size], data.geometry.select(slice(i, i + batch_size)),
                       data.is_part[i:i + batch_size]) for i in range(0, len(data), batch_size)]
    return torch.cat(out)


def flow_metrics(predicted: np.ndarray, target: np.ndarray, kind: np.ndarray) -> FlowEvaluation:
    """:class:`FlowEvaluation` of predicted flow (S, N, 3) against the normalised truth (S, N, 3)."""
    predicted, target = np.asarray(predicted, dtype=float), np.asarray(target, dtype=float)
    moving = np.linalg.norm(target, axis=-1) >= MOVING_FLOW_MIN
    norms = np.linalg.norm(predicted, axis=-1) * np.linalg.norm(target, axis=-1)
    cos = np.sum(predicted * target, axis=-1) / (norms + 1e-9)
    sq = np.sum((predicted - target) ** 2, axis=-1)

    def summary(rows: np.ndarray) -> dict[str, float]:
        per_sample = [cos[i][moving[i]].mean() for i in rows if moving[i].any()]
        return {"n": int(len(rows)), "cosine_mean": float(np.mean(per_sample)) if per_sample else math.nan,
                "cosine_median": float(np.median(per_sample)) if per_sample else math.nan,
                "rmse": float(np.sqrt(sq[rows][moving[rows]].mean())) if moving[rows].any() else math.nan}

    overall = summary(np.arange(len(target)))
    per_kind = {name: summary(np.flatnonzero(kind == i)) for i, name in enumerate(KIND_NAMES) if np.any(kind == i)}
    return FlowEvaluation(overall["n"], overall["cosine_mean"], overall["cosine_median"], overall["rmse"], per_kind)


def evaluate_flow_network(network: FlowNetwork, arrays: dict[str, np.ndarray]) -> FlowEvaluation:
    """Flow metrics of ``network`` on a dataset (``load_dataset``/``stack_samples`` column arrays)."""
    data = PreparedData(arrays)
    return flow_metrics(predict_prepared(network, data).numpy(), data.flow.numpy(), data.kind)


def evaluate_on_unseen_cabinets(network: FlowNetwork, seed: int, n_samples: int,
                                config: FlowDatasetConfig = FlowDatasetConfig()) -> FlowEvaluation:
    """Flow metrics on ``n_samples`` freshly rendered views of the cabinets of stream ``seed`` (pick a seed
    the network was not trained on: training used ``[train_seed, i]``, see the module docstring)."""
    return evaluate_flow_network(network, stack_samples(generate_samples(seed, n_samples, config)))


@dataclass(frozen=True)
class TrainConfig:
    """Training hyper-parameters."""

    epochs: int = 12
    batch_size: int = 32
    learning_rate: float = 2e-3
    cosine_weight: float = 0.1
    mirror_probability: float = 0.5
    seed: int = 0


def new_network(context_points: int) -> FlowNetwork:
    """An untrained network for samples with ``context_points`` context points each."""
    return FlowNetwork(part_indicator=context_points > 0, context_points=context_points)


def _mirror(points: torch.Tensor, flow: torch.Tensor, generator: torch.Generator, p: float):
    flip = torch.rand(points.shape[0], generator=generator) < p
    sign = torch.ones(points.shape[0], 1, 3)
    sign[flip, 0, 0] = -1.0
    return points * sign, flow * sign


def train_flow_network(train: PreparedData, val: PreparedData, config: TrainConfig, log=print):
    """Train a fresh :class:`FlowNetwork` (with the part indicator when the data has context points);
    returns ``(best network, per-epoch history)``."""
    torch.manual_seed(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    network = new_network(train.context_points)
    optimiser = torch.optim.Adam(network.parameters(), lr=config.learning_rate)
    steps_per_epoch = math.ceil(len(train) / config.batch_size)
    scheduler = torch.optim.lr_scheduler.OneCycleLR(optimiser, max_lr=config.learning_rate,
                                                    total_steps=config.epochs * steps_per_epoch, pct_start=0.1)
    history, best, best_state, t0 = [], math.inf, None, time.perf_counter()
    for epoch in range(1, config.epochs + 1):
        network.train()
        order = torch.randperm(len(train), generator=generator)
        total = 0.0
        for step in range(steps_per_epoch):
            rows = order[step * config.batch_size:(step + 1) * config.batch_size]
            if len(rows) < 2:  # batch norm needs two samples
                continue
            points, flow = _mirror(train.points[rows], train.flow[rows], generator, config.mirror_probability)
            predicted = network(points, train.geometry.select(rows), train.is_part[rows])
            loss = flow_loss(predicted, flow, config.cosine_weight)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            scheduler.step()
            total += loss.item() * len(rows)
        predicted = predict_prepared(network, val)
        val_loss = float(flow_loss(predicted, val.flow, config.cosine_weight))
        metrics = flow_metrics(predicted.numpy(), val.flow.numpy(), val.kind)
        row = {"epoch": epoch, "train_loss": total / len(train), "val_loss": val_loss,
               "val_cosine": metrics.cosine_mean, "val_rmse": metrics.rmse, "elapsed_s": time.perf_counter() - t0,
               "val_per_kind": metrics.per_kind}
        history.append(row)
        log(f"epoch {epoch:3d}/{config.epochs}  train {row['train_loss']:.4f}  val {val_loss:.4f}  "
            f"val cos {metrics.cosine_mean:.3f}  val rmse {metrics.rmse:.3f}  {row['elapsed_s']:.0f} s")
        if val_loss < best:
            best, best_state = val_loss, {k: v.clone() for k, v in network.state_dict().items()}
    network.load_state_dict(best_state)
    return network.eval(), history


def plot_history(history: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = [r["epoch"] for r in history]
    fig, (ax_loss, ax_metric) = plt.subplots(1, 2, figsize=(10, 4))
    ax_loss.plot(epochs, [r["train_loss"] for r in history], label="train")
    ax_loss.plot(epochs, [r["val_loss"] for r in history], label="validation")
    ax_loss.set(xlabel="epoch", ylabel="loss (MSE + cosine term)", yscale="log", title="flow-network loss")
    ax_loss.legend()
    ax_metric.plot(epochs, [r["val_cosine"] for r in history], label="cosine similarity")
    ax_metric.plot(epochs, [r["val_rmse"] for r in history], label="RMSE")
    ax_metric.set(xlabel="epoch", title="validation, moving points")
    ax_metric.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _load_or_generate(data_dir: Path, seed: int, n: int, config: FlowDatasetConfig, workers: int, log):
    t0 = time.perf_counter()
    paths = generate_dataset_files(data_dir, seed, n, config, workers=workers, log=log)
    arrays = {k: v[:n] for k, v in load_dataset_files(paths).items()}
    return arrays, time.perf_counter() - t0


def load_dataset_files(paths) -> dict[str, np.ndarray]:
    parts = [load_dataset(p) for p in paths]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Train the articulation-flow network on rendered cabinets.")
    parser.add_argument("--out", required=True, help="weights file to write (.pt)")
    parser.add_argument("--samples", type=int, default=12000, help="training samples")
    parser.add_argument("--val-samples", type=int, default=1000, help="validation samples (other cabinets)")
    parser.add_argument("--unseen-samples", type=int, default=1000,
                        help="samples of never-seen cabinets evaluated after training (0: skip)")
    parser.add_argument("--epochs", type=int, default=TrainConfig.epochs)
    parser.add_argument("--batch-size", type=int, default=TrainConfig.batch_size)
    parser.add_argument("--lr", type=float, default=TrainConfig.learning_rate)
    parser.add_argument("--cosine-weight", type=float, default=TrainConfig.cosine_weight)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--context-fraction", type=float, default=FlowDatasetConfig.context_fraction,
                        help="fraction of each sample's points taken from a ring around the part (0: none)")
    parser.add_argument("--data-dir", default="results/flow-data", help="dataset cache (generated when missing)")
    parser.add_argument("--log-dir", default="results/flow-training")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch CPU threads (more than one is much slower on a busy machine)")
    parser.add_argument("--workers", type=int, default=2, help="processes rendering the dataset")
    args = parser.parse_args(argv)
    if args.samples < 2 or args.val_samples < 1 or args.epochs < 1:
        raise SystemExit("--samples must be at least 2, --val-samples and --epochs at least 1")
    torch.set_num_threads(args.threads)
    prefer_single_thread_rendering()
    try:
        data_config = FlowDatasetConfig(context_fraction=args.context_fraction)
    except InputError as error:
        raise SystemExit(f"--context-fraction: {error}") from None
    log_dir, t_start = Path(args.log_dir), time.perf_counter()
    log_dir.mkdir(parents=True, exist_ok=True)
    print(f"dataset: {args.samples} training + {args.val_samples} validation samples in {args.data_dir}", flush=True)
    train_arrays, t_train = _load_or_generate(Path(args.data_dir), args.seed, args.samples, data_config,
                                              args.workers, print)
    val_arrays, t_val = _load_or_generate(Path(args.data_dir), args.seed + VAL_SEED_OFFSET, args.val_samples,
                                          data_config, args.workers, print)
    print(f"dataset ready in {t_train + t_val:.0f} s; preparing geometry", flush=True)
    train, val = PreparedData(train_arrays), PreparedData(val_arrays)
    config = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, learning_rate=args.lr,
                         cosine_weight=args.cosine_weight, seed=args.seed)
    print(f"training FlowNetwork ({parameter_count(new_network(train.context_points))} parameters, "
          f"{train.context_points} context points per sample), {asdict(config)}", flush=True)
    t0 = time.perf_counter()
    network, history = train_flow_network(train, val, config, log=lambda s: print(s, flush=True))
    t_fit = time.perf_counter() - t0
    result = {"command": "python -m screwgraph.flow_training.train_flow " + " ".join(argv if argv is not None else []),
              "train_config": asdict(config), "dataset_config": asdict(data_config), "train_samples": len(train),
              "val_samples": len(val), "parameters": parameter_count(network), "dataset_seconds": t_train + t_val,
              "train_seconds": t_fit, "history": history}
    best = min(history, key=lambda r: r["val_loss"])
    result["best_epoch"] = best["epoch"]
    if args.unseen_samples > 0:
        unseen_seed = args.seed + UNSEEN_SEED_OFFSET
        evaluation = evaluate_on_unseen_cabinets(network, unseen_seed, args.unseen_samples, data_config)
        result["unseen"] = {"seed": unseen_seed, **asdict(evaluation)}
        print(f"unseen cabinets (seed {unseen_seed}, {args.unseen_samples} views): {evaluation.line()}", flush=True)
    metadata = {"val_cosine": best["val_cosine"], "val_rmse": best["val_rmse"], "epoch": best["epoch"],
                "train_samples": len(train), "seed": args.seed, "n_points": data_config.n_points,
                "context_fraction": data_config.context_fraction, "context_ring_m": data_config.context_ring_m}
    path = save_flow_network(network, args.out, metadata)
    result["weights"] = {"path": str(path), "bytes": path.stat().st_size}
    result["total_seconds"] = time.perf_counter() - t_start
    # Wall time depends on what else the machine runs; CPU time of this process (not of the rendering
    # workers) is what the run costs on an idle machine with one torch thread.
    result["process_cpu_seconds"] = time.process_time()
    (log_dir / "log.json").write_text(json.dumps(result, indent=2))
    plot_history(history, log_dir / "curve.png")
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB), {log_dir / 'log.json'}, {log_dir / 'curve.png'}; "
          f"best epoch {best['epoch']}: val cos {best['val_cosine']:.3f}, rmse {best['val_rmse']:.3f}; "
          f"total {result['total_seconds']:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    import sys

    raise SystemExit(main(sys.argv[1:]))
