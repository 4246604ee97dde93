"""screwgraph: online estimation of articulated objects with factor graphs.

The common case needs no deep import::

    from screwgraph import OnlineArticulationEstimator, read_trajectory, estimate_articulation

    estimate = estimate_articulation(read_trajectory("door.csv"))
    print(estimate.joint_type, estimate.to_json_dict())

The names below are loaded on first use, so that ``import screwgraph`` stays cheap (it imports neither GTSAM
nor numpy). The packages, from the bottom layer up: the core modules at this level (``screw``, ``trajectory``,
``trajectory_io``, ``errors``, ...), ``estimation``, ``robots``, ``control`` and ``perception``, ``world``,
``trials`` and ``flow_training``, ``experiments``, ``benchmarks``, ``demo``, and ``cli`` (the README's table).
"""

from __future__ import annotations

import importlib
import os as _os
from typing import TYPE_CHECKING

# MuJoCo picks its OpenGL backend when it is first imported. Offscreen EGL works on headless machines
# (CI, servers) and on desktops; a user's own MUJOCO_GL setting wins.
_os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

#: Public name -> the module that defines it.
_PUBLIC = {
    "OnlineArticulationEstimator": "screwgraph.estimation.online_estimator",
    "OnlineConfig": "screwgraph.estimation.online_estimator",
    "BackgroundEstimator": "screwgraph.estimation.background_estimator",
    "estimate_articulation": "screwgraph.estimation.batch_estimator",
    "EstimatorConfig": "screwgraph.estimation.estimator_config",
    "ArticulationEstimate": "screwgraph.estimation.articulation_estimate",
    "TwistPrior": "screwgraph.estimation.factors.affordance_factor",
    "read_trajectory": "screwgraph.trajectory_io",
    "Trajectory": "screwgraph.trajectory",
    "JointType": "screwgraph.screw",
    "MeasurementNoise": "screwgraph.noise_profile",
    "ScrewgraphError": "screwgraph.errors",
    "InputError": "screwgraph.errors",
}

__all__ = [
    "ArticulationEstimate",
    "EstimatorConfig",
    "InputError",
    "JointType",
    "MeasurementNoise",
    "OnlineArticulationEstimator",
    "OnlineConfig",
    "BackgroundEstimator",
    "ScrewgraphError",
    "Trajectory",
    "TwistPrior",
    "__version__",
    "estimate_articulation",
    "read_trajectory",
]

if TYPE_CHECKING:
    from screwgraph.errors import InputError, ScrewgraphError
    from screwgraph.estimation.articulation_estimate import ArticulationEstimate
    from screwgraph.estimation.batch_estimator import estimate_articulation
    from screwgraph.estimation.estimator_config import EstimatorConfig
    from screwgraph.estimation.factors.affordance_factor import TwistPrior
    from screwgraph.estimation.online_estimator import OnlineArticulationEstimator, OnlineConfig
    from screwgraph.noise_profile import MeasurementNoise
    from screwgraph.screw import JointType
    from screwgraph.trajectory import Trajectory
    from screwgraph.trajectory_io import read_trajectory


def __getattr__(name: str):
    """Import a public name's module on first use (PEP 562) and cache the name here."""
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'screwgraph' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))
