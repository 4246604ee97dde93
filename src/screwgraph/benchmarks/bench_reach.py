"""``screwgraph bench reach``: which front-facing handles the iiwa grasps with its pre-grasp, by height and distance.

Usage:
    screwgraph bench reach --base-heights 0,0.3,0.5 --out results/bench-reach.json

For each height of the arm's base above the floor, a vertical bar handle facing the robot straight on is
put at heights 0.2-1.5 m and 0.5-0.9 m in front of the base, and
:func:`~screwgraph.control.grasp_motions.plan_grasp` (IK for the grasp, then walked back along the
approach) says whether the arm reaches it: ``o`` with the full pre-grasp standoff, ``s`` with a shorter
one (still enough), ``.`` not at all. It is the measurement behind the mobile base's mounting height
(:mod:`screwgraph.robots.mobile_base`). Opening paths are not part of it: the mobile base checks those
per part (:mod:`screwgraph.control.base_placement`).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

HANDLE_HEIGHTS_M = (0.2, 0.35, 0.5, 0.65, 0.8, 0.95, 1.1, 1.25, 1.4, 1.5)
DISTANCES_M = (0.5, 0.6, 0.7, 0.8, 0.9)


def reach_map(base_height_m: float) -> list[list[str]]:
    """Rows (handle heights) of marks (distances): ``o`` full pre-grasp, ``s`` a shorter one, ``.`` none."""
    from screwgraph.control.differential_ik import DifferentialIK
    from screwgraph.control.grasp_motions import plan_grasp
    from screwgraph.control.opening_config import OpeningConfig
    from screwgraph.control.robot_kinematics import RobotKinematics, base_pose_world
    from screwgraph.robots.iiwa14 import HOME_Q_RAD

    config = OpeningConfig()
    kinematics = RobotKinematics(base_pose_world((0.0, 0.0, base_height_m)))
    ik = DifferentialIK(kinematics, config.ik)
    T_tcp = kinematics.T_world_grasp(HOME_Q_RAD)
    rows = []
    for height in HANDLE_HEIGHTS_M:
        row = []
        for distance in DISTANCES_M:
            T = np.eye(4)  # a vertical bar (x up) on a part facing the robot (z towards -x)
            T[:3, :3] = np.column_stack([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
            T[:3, 3] = [distance, 0.0, height]
            planned = plan_grasp(ik, T_tcp, HOME_Q_RAD, T, config)
            row.append("." if planned is None else "o" if planned[2] >= config.pregrasp_distance_m - 1e-9 else "s")
        rows.append(row)
    return rows


def run_from_args(args) -> int:
    from screwgraph.errors import InputError

    try:
        heights = [float(v) for v in args.base_heights.split(",")]
    except ValueError:
        raise InputError(f"--base-heights must be comma-separated numbers (m), got {args.base_heights!r}") from None
    results = {"handle_heights_m": list(HANDLE_HEIGHTS_M), "distances_m": list(DISTANCES_M), "maps": {}}
    for base in heights:
        start = time.process_time()
        rows = reach_map(base)
        results["maps"][f"{base:g}"] = rows
        print(f"arm base {base:g} m above the floor ({time.process_time() - start:.0f} s CPU): "
              f"o full pre-grasp, s shorter, . none")
        print("| handle height (m) | " + " | ".join(f"{d:g} m" for d in DISTANCES_M) + " |")
        print("|---|" + "---|" * len(DISTANCES_M))
        for height, row in zip(HANDLE_HEIGHTS_M, rows):
            print(f"| {height:g} | " + " | ".join(row) + " |")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    print(f"wrote {out}")
    return 0
