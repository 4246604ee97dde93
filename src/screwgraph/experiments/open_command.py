"""``screwgraph open``: one closed-loop opening trial in the simulated world.

Usage:
    screwgraph open                                  # first front of the built-in scene, no prior
    screwgraph open --door 2 --prior wrong --json    # third front, from a wrong starting guess
    screwgraph open --scene examples/scene_default.toml --door front_d --video results/open.gif
    screwgraph open --object my_cabinet.xml --handle-site handle --joint hinge --object-pose 0.8,0,0,180

Prints a summary (or one JSON object with ``--json``, keys in docs/cli.md). ``--video`` writes an
animated GIF of the scene camera and, next to it, a PNG of the estimate over time.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from screwgraph.errors import InputError

VIDEO_FPS = 15.0


def add_parser(sub) -> None:
    p = sub.add_parser("open", help="open a cabinet front in simulation with the estimator in the loop",
                       description="One closed-loop trial: grasp a handle and open the front with online estimation.")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--scene", default=None, help="scene file (.toml or .json, see docs/scenes.md); default: built in")
    src.add_argument("--object", default=None, help="your own MJCF articulated object (worldbody, assets beside it)")
    p.add_argument("--handle-site", default=None, help="with --object: the site to grasp")
    p.add_argument("--joint", default=None, help="with --object: the joint, used only to score the result")
    p.add_argument("--object-pose", default=None, help="with --object: x,y,z,yaw_deg of the object in the world")
    p.add_argument("--door", default="0", help="which front: index (0-based) or name (default 0)")
    p.add_argument("--prior", choices=("none", "truth", "wrong", "noisy"), default="none",
                   help="starting guess of the joint (default none)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print one JSON object (stable keys, see docs/cli.md)")
    p.add_argument("--video", default=None, help="write an animated GIF of the trial (and a PNG of the estimate)")
    p.add_argument("--plot", default=None, help="write the estimate-over-time PNG here (default: beside --video)")


def _front_name(scene, door: str) -> str:
    names = scene.front_names()
    if door in names:
        return door
    try:
        index = int(door)
    except ValueError:
        raise InputError(f"--door {door!r} is neither an index nor a front name; fronts: {', '.join(names)}") from None
    if not 0 <= index < len(names):
        raise InputError(f"--door {index} is out of range; the scene has {len(names)} fronts: {', '.join(names)}")
    return names[index]


def parse_object_pose(text: str) -> tuple[tuple[float, float, float], float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 4 or not np.all(np.isfinite(values)):
        raise InputError(f"--object-pose must be four numbers x,y,z,yaw_deg; got {text!r}")
    return (values[0], values[1], values[2]), values[3]


def trial_config_from_args(args):
    from screwgraph.experiments.open_trial import TrialConfig
    from screwgraph.world.scene import DEFAULT_SCENE
    from screwgraph.world.scene_io import load_scene

    if args.object is None:
        for flag in ("handle_site", "joint", "object_pose"):
            if getattr(args, flag) is not None:
                raise InputError(f"--{flag.replace('_', '-')} needs --object FILE")
        scene = DEFAULT_SCENE if args.scene is None else load_scene(args.scene)
        return TrialConfig(scene=scene, front=_front_name(scene, args.door), prior=args.prior, seed=args.seed)
    if args.handle_site is None:
        raise InputError("--object needs --handle-site NAME (the site of the handle to grasp)")
    pose = None if args.object_pose is None else parse_object_pose(args.object_pose)
    return TrialConfig(object_file=args.object, handle_site=args.handle_site, object_joint=args.joint,
                       object_pose=pose, prior=args.prior, seed=args.seed)


def run_from_args(args) -> int:
    from screwgraph.experiments.open_trial import run_trial
    from screwgraph.experiments.trial_pictures import plot_estimate_history, write_gif

    config = trial_config_from_args(args)
    if args.video is not None and Path(args.video).suffix.lower() != ".gif":
        raise InputError(f"--video writes an animated GIF; give a path ending in .gif, not {args.video!r}")
    frames, opening = [], []

    def on_frame(world, t: float) -> None:
        if args.video is not None:
            frames.append(world.camera.capture().rgb)

    result = run_trial(config, on_frame=on_frame)
    plot_path = args.plot or (None if args.video is None else str(Path(args.video).with_name(
        Path(args.video).stem + "_estimate.png")))
    written = []
    if args.video is not None:
        written.append(str(write_gif(frames, args.video, VIDEO_FPS)))
    if plot_path is not None:
        history = result.history
        opening = [(h["t"], h["opened"]) for h in history if "opened" in h]
        written.append(str(plot_estimate_history(history, result.truth_twist_world, result.joint_type_true,
                                                 plot_path, opening, result.unit)))
    if args.json:
        out = result.to_json_dict()
        out.pop("history", None)
        out["files"] = written
        print(json.dumps(out))
    else:
        print(result.summary())
        for path in written:
            print(f"wrote {path}")
    return 0
