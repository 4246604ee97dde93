"""The ``screwgraph`` command line.

Usage:
    screwgraph demo [--front NAME] [--click u,v] [--out results/demo] [--video PATH.gif]   # the whole system once
    screwgraph estimate                       # the bundled example door trajectory
    screwgraph estimate FILE [--json]         # CSV (t,x,y,z,qx,qy,qz,qw) or 'x y z [qx qy qz qw]' rows
    screwgraph open [--scene FILE | --object FILE.xml (--handle-point x,y,z | --handle-site NAME [--site-frame])
                    [--joint NAME] [--object-pose x,y,z,yaw]] [--door N] [--prior none|truth|wrong|noisy|network]
                    [--click u,v] [--grasp site|view] [--base fixed|mobile] [--seed S] [--json] [--video PATH.gif]
    screwgraph campaign [--trials 500] [--prior network] [--workers 2 | --ray ADDRESS] [--out results/campaign]
    screwgraph experiment hand-guiding [--trials 50] [--given-noise] [--out results/hand-guiding]
    screwgraph experiment full-system [--trials 20] [--prior wrong] [--placement side|facing] [--out DIR]
    screwgraph bench estimator [--out results/bench-estimator.json]
    screwgraph bench sim [--out results/bench-sim.json]
    screwgraph bench reach [--base-heights 0,0.3,0.5] [--out results/bench-reach.json]
    screwgraph experiment vision [--views 50] [--seed 20000] [--mask geometric|oracle] [--out results/vision]
    screwgraph bench vision [--repeats 20] [--subsets N] [--out results/bench-vision.json]

Errors in the input (a bad file, a bad option) print one line on stderr and exit with code 2.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from screwgraph.errors import ScrewgraphError


def _add_noise_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sigma-position-mm", type=float, default=None,
                        help="measurement noise per position axis, mm (default: read from the data, starting "
                             "from 1.0; giving either sigma fixes both, the other at its default)")
    parser.add_argument("--sigma-rotation-deg", type=float, default=None,
                        help="measurement noise per rotation axis, degrees (default: read from the data, "
                             "starting from 0.5)")


def _estimate_parser(sub) -> None:
    p = sub.add_parser("estimate", help="estimate the joint of a recorded grasp trajectory",
                       description="Estimate the joint (revolute, prismatic or rigid) from a pose trajectory.")
    p.add_argument("file", nargs="?", default=None, help="trajectory file; default: the bundled example door")
    p.add_argument("--json", action="store_true", help="print one JSON object (stable keys, see docs/cli.md)")
    p.add_argument("--type-rule", choices=("evidence", "bic", "paper"), default="evidence",
                   help="joint-type rule: curvature evidence with a hinge-radius prior (default), "
                        "BIC model selection, or the paper's |omega| < 0.01")
    p.add_argument("--select", action="store_true",
                   help="fit only the poses 2 mm / 0.5 deg apart (the paper's selection, as the online estimator "
                        "does); default: every pose")
    p.add_argument("--no-selection", action="store_true", help=argparse.SUPPRESS)  # the default since issue 12
    p.add_argument("--no-robust", action="store_true", help="plain Gaussian kinematic factors (no Huber kernel)")
    _add_noise_options(p)


def _experiment_parser(sub) -> None:
    p = sub.add_parser("experiment", help="run one of the paper's experiments")
    which = p.add_subparsers(dest="experiment", required=True)
    hg = which.add_parser("hand-guiding", help="estimator accuracy on hand-guided trajectories (paper Sec. V-B)")
    hg.add_argument("--trials", type=int, default=50, help="trajectories per object type and noise profile")
    hg.add_argument("--seed", type=int, default=0)
    hg.add_argument("--out", default="results/hand-guiding", help="folder for JSON, Markdown and PNG")
    hg.add_argument("--no-real", action="store_true", help="skip the study on ../shared/data/real")
    hg.add_argument("--real-dir", default=None, help="folder of the real recordings (default ../shared/data/real)")
    hg.add_argument("--given-noise", action="store_true",
                    help="also score the default rule with each profile's noise given, not read from the data "
                         "(the default until issue 12; a third more time)")
    hg.add_argument("--workers", type=int, default=2,
                    help="processes that score the trajectories (default 2; the results do not depend on it)")
    fs = which.add_parser("full-system", help="the robot opens look-alike fronts from a starting guess (paper Sec. V-C)")
    fs.add_argument("--trials", type=int, default=20, help="number of trials (default 20)")
    from screwgraph.control.prior_source import PRIOR_SOURCES

    fs.add_argument("--prior", choices=PRIOR_SOURCES, default="wrong",
                    help="starting guess of the joint (default wrong; network: the vision prior from the camera)")
    fs.add_argument("--kinds", default="left,right,drawer,top,bottom,slider",
                    help="front kinds the trials cycle through (comma-separated)")
    fs.add_argument("--base", choices=("fixed", "mobile"), default="fixed",
                    help="fixed: the arm where the scene puts it (default); mobile: on a wheeled platform that "
                         "chooses where to stand before the approach")
    fs.add_argument("--placement", choices=("side", "facing"), default="side",
                    help="side (default): the cabinet stays near the default position, so targets may sit "
                         "0.2-0.27 m to the side; facing: the robot stands in front of the target front")
    fs.add_argument("--seed", type=int, default=0)
    fs.add_argument("--out", default="results/full-system", help="folder for JSON and Markdown")
    vi = which.add_parser("vision", help="the vision prior (mask, flow network, fit) on unseen procedural cabinets")
    vi.add_argument("--views", type=int, default=50, help="views per front kind (default 50)")
    vi.add_argument("--seed", type=int, default=20000,
                    help="cabinet stream (default 20000, the flow network's unseen-cabinet stream)")
    vi.add_argument("--mask", choices=("geometric", "oracle"), default="geometric",
                    help="segmentation of the clicked front (default geometric; oracle: the simulator's)")
    vi.add_argument("--visible-deg", type=float, default=10.0,
                    help="a hinged front open at least this much shows its joint (default 10)")
    vi.add_argument("--visible-cm", type=float, default=5.0,
                    help="a sliding front open at least this much shows its joint (default 5)")
    vi.add_argument("--out", default="results/vision", help="folder for JSON, Markdown and PNG")


def _bench_parser(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks (print a table, write JSON)")
    which = p.add_subparsers(dest="bench", required=True)
    be = which.add_parser("estimator", help="online update latency and batch solve time")
    be.add_argument("--sizes", default="100,1000,10000", help="graph sizes (selected measurements, each at least 50)")
    be.add_argument("--batch-sizes", default="", help="also time batch estimates of this many poses, per graph form "
                    "(e.g. 3,10,20,100,1000); alone unless --online is given too")
    be.add_argument("--online", action="store_true", help="with --batch-sizes: run the online latency table too")
    be.add_argument("--repeats", type=int, default=5, help="batch calls per size and form (median; 1 above 100 poses)")
    be.add_argument("--ripl-python", default=None,
                    help="with --batch-sizes: an interpreter with ripl-articulation, run on the same poses "
                         "(default: $SCREWGRAPH_RIPL_PYTHON if set; see screwgraph.benchmarks.ripl_peer)")
    be.add_argument("--out", default="results/bench-estimator.json")
    be.add_argument("--seed", type=int, default=0)
    bs = which.add_parser("sim", help="closed-loop simulation speed (real-time factor) on one core")
    bs.add_argument("--prior", choices=("none", "wrong", "truth", "noisy"), default="none")
    bs.add_argument("--seed", type=int, default=0)
    bs.add_argument("--out", default="results/bench-sim.json")
    bc = which.add_parser("cycle", help="the 1 kHz control cycle (FK, estimate, IK), estimator in the loop or beside it")
    bc.add_argument("--seconds", type=float, default=5.0, help="seconds of cycles per estimator placement")
    bc.add_argument("--rate-hz", type=float, default=1000.0, help="control rate (the iiwa's FRI: 1000)")
    bc.add_argument("--out", default="results/bench-cycle.json")
    br = which.add_parser("reach", help="which front-facing handles the arm grasps, by height and distance")
    br.add_argument("--base-heights", default="0,0.3,0.5", help="heights of the arm's base above the floor (m)")
    br.add_argument("--out", default="results/bench-reach.json")
    bv = which.add_parser("vision", help="time per click of mask, flow network and fit on one core")
    bv.add_argument("--repeats", type=int, default=20, help="timed runs per front (default 20)")
    bv.add_argument("--subsets", type=int, default=None,
                    help="point subsets the network runs on (default: the vision prior's default)")
    bv.add_argument("--out", default="results/bench-vision.json")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="screwgraph", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    _estimate_parser(sub)
    from screwgraph.demo import demo_command
    from screwgraph.trials import open_command

    demo_command.add_parser(sub)
    open_command.add_parser(sub)
    from screwgraph.experiments import campaign

    campaign.add_parser(sub)
    _experiment_parser(sub)
    _bench_parser(sub)
    return parser


def run_estimate(args) -> int:
    from screwgraph.estimation.batch_estimator import estimate_articulation
    from screwgraph.estimation.estimator_config import EstimatorConfig
    from screwgraph.estimation.initial_guess import project_thetas
    from screwgraph.estimation.measurement_selection import MeasurementSelector
    from screwgraph.example_data import example_path
    from screwgraph.noise_profile import MeasurementNoise
    from screwgraph.screw import JointType, transform_twist
    from screwgraph.trajectory_io import read_trajectory

    path = args.file or example_path()
    trajectory = read_trajectory(path)
    given = args.sigma_position_mm is not None or args.sigma_rotation_deg is not None
    default = MeasurementNoise()
    noise = MeasurementNoise(default.sigma_position_m if args.sigma_position_mm is None else args.sigma_position_mm * 1e-3,
                             default.sigma_rotation_rad if args.sigma_rotation_deg is None
                             else float(np.deg2rad(args.sigma_rotation_deg)))
    config = EstimatorConfig(noise=noise, robust=not args.no_robust, type_rule=args.type_rule,
                             noise_scale="given" if given else "estimated")
    selected = _select(trajectory, MeasurementSelector()) if args.select else np.arange(len(trajectory))
    estimate = estimate_articulation(trajectory.subset(selected), config)
    thetas = estimate.thetas
    if selected.size < len(trajectory):  # the angles of the poses left out, on the fitted motion
        thetas = np.zeros(len(trajectory))
        if estimate.joint_type is not JointType.RIGID:
            xi_ref = transform_twist(estimate.T_world_ref.inverse(), estimate.twist_world)
            thetas = project_thetas(trajectory, np.arange(len(trajectory)), estimate.T_world_ref, xi_ref)
    out = estimate.to_json_dict(thetas)
    used = estimate.diagnostics["noise"]
    out["noise"] = {"sigma_position_mm": used["sigma_position_m"] * 1e3,
                    "sigma_rotation_deg": [float(np.rad2deg(r)) for r in used["sigma_rotation_rad"]]
                    if trajectory.has_orientation else None,
                    "source": "given" if given else "estimated"}
    out["n_selected"] = int(selected.size)
    out["file"] = str(path)
    if args.json:
        print(json.dumps(out))
    else:
        print(_summary(out))
    return 0


def _select(trajectory, selector) -> np.ndarray:
    keep = []
    for k in range(len(trajectory)):
        R = trajectory.pose(k).rotation() if trajectory.has_orientation else None
        if selector.accept(trajectory.positions_world[k], R):
            keep.append(k)
    if len(keep) < 3:  # a short, slow track: use everything rather than refuse
        keep = list(range(len(trajectory)))
    return np.asarray(keep)


def _summary(out: dict) -> str:
    lines = [f"file: {out['file']}", f"joint type: {out['joint_type']}"]
    if out["type_probabilities"]:
        probs = ", ".join(f"{k} {v:.3f}" for k, v in out["type_probabilities"].items())
        lines.append(f"type probabilities: {probs}")
    fmt = lambda v: "[" + ", ".join(f"{x:+.4f}" for x in v) + "]"  # noqa: E731
    lines.append(f"axis direction: {fmt(out['axis_direction'])}")
    if out["axis_point"] is not None:
        lines.append(f"axis point (m): {fmt(out['axis_point'])}")
    lines.append(f"twist [omega, v]: {fmt(out['twist'])}")
    theta = np.asarray(out["theta"])
    unit = out["theta_unit"]
    span = np.rad2deg(theta.max() - theta.min()) if unit == "rad" else theta.max() - theta.min()
    lines.append(f"range of motion: {span:.2f} {'deg' if unit == 'rad' else 'm'} over {out['n_measurements']} poses "
                 f"({out['n_selected']} selected)")
    noise = out["noise"]
    rotation = "" if noise["sigma_rotation_deg"] is None else f", {max(noise['sigma_rotation_deg']):.3g} deg"
    lines.append(f"measurement noise: {noise['sigma_position_mm']:.3g} mm{rotation} "
                 f"({'read from the residuals; drift from row to row counts as more' if noise['source'] == 'estimated' else 'given'})")
    if out["covariance"] is not None:
        sd = np.sqrt(np.maximum(np.diag(out["covariance"]), 0.0))
        lines.append(f"twist std dev: {fmt(sd)}")
    return "\n".join(lines)


#: Flags whose value is a comma-separated list of numbers, which may start with a minus sign.
_NUMBER_LIST_FLAGS = ("--handle-point", "--object-pose", "--click")


def _join_number_lists(argv: list[str]) -> list[str]:
    """``--handle-point -0.1,0.2,0.3`` as ``--handle-point=-0.1,0.2,0.3``: argparse would take the value for a flag."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] in _NUMBER_LIST_FLAGS and i + 1 < len(argv) and argv[i + 1].startswith("-") \
                and "," in argv[i + 1]:
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(_join_number_lists(sys.argv[1:] if argv is None else list(argv)))
    try:
        if args.command == "estimate":
            return run_estimate(args)
        if args.command == "demo":
            from screwgraph.demo.demo_command import run_from_args
            return run_from_args(args)
        if args.command == "open":
            from screwgraph.trials.open_command import run_from_args
            return run_from_args(args)
        if args.command == "campaign":
            from screwgraph.experiments.campaign import run_from_args
            return run_from_args(args)
        if args.command == "experiment":
            if args.experiment == "full-system":
                from screwgraph.experiments.full_system import run_from_args
            elif args.experiment == "vision":
                from screwgraph.experiments.vision_experiment import run_from_args
            else:
                from screwgraph.experiments.hand_guiding import run_from_args
            return run_from_args(args)
        if args.command == "bench":
            if args.bench == "sim":
                from screwgraph.benchmarks.bench_sim import run_from_args as bench
            elif args.bench == "vision":
                from screwgraph.benchmarks.bench_vision import run_from_args as bench
            elif args.bench == "reach":
                from screwgraph.benchmarks.bench_reach import run_from_args as bench
            elif args.bench == "cycle":
                from screwgraph.benchmarks.bench_cycle import run_from_args as bench
            else:
                from screwgraph.benchmarks.bench_estimator import run_from_args as bench
            return bench(args)
    except ScrewgraphError as err:
        print(f"screwgraph: error: {err}", file=sys.stderr)
        return 2
    parser.error(f"unknown command {args.command!r}")
    return 2


if __name__ == "__main__":
    sys.exit(main())
