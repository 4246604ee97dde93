"""The bundled example trajectory (``screwgraph estimate`` with no file) and how it was made.

Regenerate with ``python -m screwgraph.example_data``: a 0.45 m door hinged on the left, opened by
60 degrees over 3 s and sampled at 50 Hz, with the ``noisy`` profile (1 mm, 0.5 degrees per axis),
seed 7. Columns ``t,x,y,z,qx,qy,qz,qw``.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

EXAMPLE_NAME = "door_noisy.csv"


def example_path() -> Path:
    return Path(str(resources.files("screwgraph") / "data" / EXAMPLE_NAME))


def write_example(path: Path) -> None:
    from screwgraph.noise_profile import NOISE_PROFILES
    from screwgraph.synthetic import measure, sample_door

    rng = np.random.default_rng(7)
    truth = sample_door(rng, radius_range_m=(0.45, 0.45), hinge="left")
    times = np.arange(0.0, 3.0, 0.02)
    thetas = np.deg2rad(60.0) * (1 - np.cos(np.pi * times / 3.0)) / 2  # smooth start and stop
    traj = measure(truth, thetas, NOISE_PROFILES["noisy"], rng)
    rows = np.column_stack([times, traj.positions_world, traj.quaternions_xyzw])
    header = "t,x,y,z,qx,qy,qz,qw"
    np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt="%.9f")


if __name__ == "__main__":
    write_example(example_path())
    print(f"wrote {example_path()}")
