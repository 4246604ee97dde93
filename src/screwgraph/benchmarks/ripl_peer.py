"""ripl-articulation, the paper's authors' estimator, run on the same trajectories as screwgraph.

ripl pins numpy <= 1.26.4, which screwgraph's environment does not have, so it runs in another interpreter
(``--ripl-python``, or the ``SCREWGRAPH_RIPL_PYTHON`` environment variable): the trajectories go to it in a
temporary file, :mod:`ripl_driver` times each call inside that process (its start-up paid once, as for
screwgraph), and the twists come back as JSON. Setting one up::

    python3 -m venv ripl-venv
    ripl-venv/bin/pip install numpy==1.26.4 gtsam==4.2 ripl-articulation==2025.10.20

ripl's twist is the paper's unconstrained screw; its type is read with the paper's rule (``|omega| < 0.01``
after normalising: prismatic).
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from screwgraph.errors import InputError
from screwgraph.trajectory import Trajectory

ENVIRONMENT_VARIABLE = "SCREWGRAPH_RIPL_PYTHON"


def ripl_python(flag: str | None) -> str | None:
    """The interpreter with ripl: the flag, else the environment variable, else None (no peer)."""
    python = flag or os.environ.get(ENVIRONMENT_VARIABLE)
    if not python:
        return None
    if not Path(python).is_file():
        raise InputError(f"the ripl interpreter {python!r} does not exist (see screwgraph.benchmarks.ripl_peer)")
    return python


def run_ripl(python: str, trajectories: list[Trajectory], repeats: int = 1, timeout_s: float = 3600.0) -> list[dict]:
    """Per trajectory: ``twist_world`` (6,), ``theta_span`` and ``cpu_ms`` (median of ``repeats`` calls)."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "poses.npz"
        np.savez(path, **{f"poses_{k}": _matrices(t) for k, t in enumerate(trajectories)})
        driver = Path(__file__).with_name("ripl_driver.py")
        done = subprocess.run([python, str(driver), str(path), str(repeats)], capture_output=True, text=True,
                              timeout=timeout_s)
    if done.returncode != 0:
        raise InputError(f"ripl failed ({python}): {done.stderr.strip().splitlines()[-1] if done.stderr.strip() else done.returncode}")
    rows = json.loads(done.stdout.strip().splitlines()[-1])
    for row in rows:
        row["twist_world"] = np.asarray(row["twist_world"], dtype=float)
    return rows


def _matrices(trajectory: Trajectory) -> np.ndarray:
    if not trajectory.has_orientation:
        raise InputError("ripl fits poses; this trajectory has positions only")
    return np.stack([trajectory.pose(k).matrix() for k in range(len(trajectory))])
