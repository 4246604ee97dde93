"""Runs ripl-articulation (the paper's authors' estimator) on poses from a file; a script for ``ripl_peer``.

Run by an interpreter that has ``ripl_articulation`` (it pins numpy <= 1.26.4, so it lives in a separate
environment): ``python ripl_driver.py IN.npz REPEATS``. It imports numpy and ripl only, never screwgraph.
``IN.npz`` holds ``poses_0 .. poses_{K-1}``, each (N, 4, 4) world poses of one grasp. Each trajectory is
given to ``solve_articulation_from_poses`` with frame A the first pose (repeated) and frame B the poses,
the way the paper's graph fixes its static frame; the twist comes back in A's frame. Prints one JSON line:
per trajectory the twist in the world frame and the median CPU milliseconds of ``REPEATS`` calls.
"""

import json
import sys
import time

import numpy as np
from ripl_articulation import solve_articulation_from_poses


def _adjoint(T):
    R, p = T[:3, :3], T[:3, 3]
    skew = np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])
    ad = np.zeros((6, 6))
    ad[:3, :3] = R
    ad[3:, 3:] = R
    ad[3:, :3] = skew @ R
    return ad


def main(path, repeats):
    data = np.load(path)
    out = []
    for k in range(len(data.files)):
        poses = data[f"poses_{k}"]
        first = np.repeat(poses[:1], len(poses), axis=0)
        cpu = []
        for _ in range(repeats):
            start = time.process_time()
            xi, thetas = solve_articulation_from_poses(first, poses)
            cpu.append(time.process_time() - start)
        out.append({"twist_world": (_adjoint(poses[0]) @ np.asarray(xi)).tolist(),
                    "theta_span": float(np.ptp(thetas)), "cpu_ms": 1e3 * float(np.median(cpu))})
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
