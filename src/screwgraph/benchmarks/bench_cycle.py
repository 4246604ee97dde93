"""``screwgraph bench cycle``: the control cycle at 1 kHz (FK, the estimate, IK), estimator in the loop or beside it.

Usage:
    screwgraph bench cycle --seconds 5 --out results/bench-cycle.json

The iiwa's kinematics model opens a virtual door from its home posture: every cycle the TCP pose comes from
forward kinematics of the joint set point (``RobotKinematics``), is offered to the estimator, the latest
twist is read (the door's true hinge until the estimator has one), the next TCP target turns about it by
0.3 rad/s times the period, and one differential-IK step (``DifferentialIK``, mink and daqp) gives the next
set point. There is no physics: the arm follows whatever twist it reads, and the estimator sees the motion it
commanded, which is what the loop's timing needs. Cycles are paced to ``--rate-hz`` by waiting for the next
tick. Per estimator placement (``inline``: ``OnlineArticulationEstimator`` in the loop, as the simulated
trials run it; ``background``: ``BackgroundEstimator``, its worker process beside the loop) the table gives
(``none``: no estimator, the true hinge every cycle: FK and IK alone)
the work per cycle (FK + offering the pose + reading the estimate + IK; the wait excluded): median, 99th
percentile, max, and the cycles whose work overran the period. The iiwa's FRI interface runs at 1 kHz.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import gtsam
import numpy as np

from screwgraph.errors import InputError

PLACEMENTS = ("none", "inline", "background")
#: The door's opening speed about its hinge (rad/s) and the hinge's offset from the TCP at home (m, base frame).
OPENING_SPEED_RAD_S = 0.3
HINGE_OFFSET_M = (0.0, -0.45, 0.0)


def run_cycles(placement: str, seconds: float, rate_hz: float) -> dict:
    from screwgraph.control.differential_ik import DifferentialIK
    from screwgraph.control.robot_kinematics import RobotKinematics
    from screwgraph.estimation.background_estimator import BackgroundEstimator
    from screwgraph.estimation.online_estimator import OnlineArticulationEstimator
    from screwgraph.robots.iiwa14 import HOME_Q_RAD
    from screwgraph.screw import exp_twist

    kinematics = RobotKinematics()
    ik = DifferentialIK(kinematics)
    q = HOME_Q_RAD.copy()
    T0 = kinematics.T_world_grasp(q)
    hinge = T0[:3, 3] + np.asarray(HINGE_OFFSET_M)
    axis = np.array([0.0, 0.0, 1.0])
    truth = np.r_[axis, -np.cross(axis, hinge)]
    estimator = BackgroundEstimator() if placement == "background" else OnlineArticulationEstimator() \
        if placement == "inline" else None
    period = 1.0 / rate_hz
    work = []
    try:
        next_tick = time.perf_counter()
        for _ in range(int(seconds * rate_hz)):
            start = time.perf_counter()
            T = kinematics.T_world_grasp(q)
            xi = None
            if estimator is not None:
                estimator.add_pose(gtsam.Pose3(T))
                xi = estimator.twist_world()
            if xi is None or not np.any(xi):
                xi = truth
            q = ik.step(q, exp_twist(xi, OPENING_SPEED_RAD_S * period).matrix() @ T, period)
            work.append(time.perf_counter() - start)
            next_tick += period
            while time.perf_counter() < next_tick:
                pass
        n = 0 if estimator is None else estimator.n_measurements
    finally:
        if placement == "background":
            estimator.close()
    ms = np.array(work) * 1e3
    return {"placement": placement, "cycles": len(work), "measurements": n,
            "work_median_ms": float(np.median(ms)), "work_p99_ms": float(np.percentile(ms, 99)),
            "work_max_ms": float(ms.max()), "overruns": int(np.sum(ms > 1e3 * period))}


def run_from_args(args) -> int:
    if not (np.isfinite(args.seconds) and args.seconds > 0.0):
        raise InputError(f"--seconds must be a positive number; got {args.seconds}")
    if not (np.isfinite(args.rate_hz) and args.rate_hz > 0.0):
        raise InputError(f"--rate-hz must be a positive number; got {args.rate_hz}")
    rows = [run_cycles(placement, args.seconds, args.rate_hz) for placement in PLACEMENTS]
    print(f"| estimator | cycles | measurements | work median (ms) | p99 (ms) | max (ms) | overran {1e3 / args.rate_hz:.2f} ms |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['placement']} | {r['cycles']} | {r['measurements']} | {r['work_median_ms']:.3f} | "
              f"{r['work_p99_ms']:.3f} | {r['work_max_ms']:.3f} | {r['overruns']} |")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rate_hz": args.rate_hz, "seconds": args.seconds, "rows": rows}, indent=1))
    print(f"wrote {out}")
    return 0
