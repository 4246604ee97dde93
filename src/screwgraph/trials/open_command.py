"""``screwgraph open``: one closed-loop opening trial in the simulated world.

Usage:
    screwgraph open                                  # first front of the built-in scene, no prior
    screwgraph open --door 2 --prior wrong --json    # third front, from a wrong starting guess
    screwgraph open --door 3 --prior network         # the vision prior: camera, click on the handle, flow network
    screwgraph open --prior network --click 300,310  # ... clicking that pixel (u = column, v = row)
    screwgraph open --scene examples/scene_default.toml --door front_d --video results/open.gif
    screwgraph open --object examples/objects/door.xml --handle-site handle --joint hinge
    screwgraph open --object microwave.xml --handle-point 0.13,-0.28,0.19   # only a point: part and joint found
    screwgraph open --door 3 --prior network --record results/trial.rrd    # then: rerun results/trial.rrd
    screwgraph open --object examples/objects/drawer.xml --handle-site pull --object-pose 0.815,0,0.1,180

Prints a summary (or one JSON object with ``--json``, keys in docs/cli.md). ``--video`` writes an
animated GIF of the scene camera and, next to it, a PNG of the estimate over time.

Bad input (a missing or malformed file, an unknown front, site or joint, a bad flag) and a handle the
arm cannot reach raise InputError: the CLI prints one line and exits with code 2.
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
    src.add_argument("--object", default=None,
                     help="your own MJCF or URDF articulated object (a single object or a whole scene; assets beside it)")
    handle = p.add_mutually_exclusive_group()
    handle.add_argument("--handle-site", default=None,
                        help="with --object: a site at the handle; only its position is used unless --site-frame")
    handle.add_argument("--handle-point", default=None, metavar="X,Y,Z",
                        help="with --object: a point on the handle in the file's frame (metres, closed pose)")
    p.add_argument("--site-frame", action="store_true",
                   help="with --handle-site: trust the site's frame (z out of the part, x along the bar) and grasp "
                        "there unless --grasp view")
    p.add_argument("--joint", default=None, help="with --object: the joint, used only to score the result")
    p.add_argument("--object-pose", default=None, help="with --object: x,y,z,yaw_deg of the object in the world")
    p.add_argument("--door", default="0", help="which front: index (0-based) or name (default 0)")
    from screwgraph.control.prior_source import PRIOR_SOURCES

    p.add_argument("--prior", choices=PRIOR_SOURCES, default="none",
                   help="starting guess of the joint (default none; network: the vision prior from the camera)")
    p.add_argument("--click", default=None, metavar="U,V",
                   help="with --prior network or a grasp from the view: the pixel clicked on the camera image "
                        "(default: where the handle projects)")
    p.add_argument("--grasp", choices=("site", "view"), default=None,
                   help="grasp at the handle site's frame or where the camera's view at the click says (the handle "
                        "found standing off the clicked part; the site then only scores the grasp); default: view "
                        "for --object without --site-frame, site otherwise")
    p.add_argument("--base", choices=("fixed", "mobile"), default="fixed",
                   help="fixed: the arm's base where the scene puts it (default); mobile: the arm on a wheeled "
                        "platform that chooses where to stand before the approach (docs/simulation.md)")
    p.add_argument("--tilt-flaps", action="store_true",
                   help="with --base mobile: offer a grasp turned from above against a flap's opening "
                        "(docs/simulation.md; off by default: measured, it loses where the prior is wrong)")
    p.add_argument("--no-stand-again", action="store_true",
                   help="with --base mobile: fail 'unreachable' where the opening leaves the workspace instead "
                        "of carrying the part back and standing where the estimated path is reachable")
    p.add_argument("--no-push-flaps", action="store_true",
                   help="with --base mobile: fail 'unreachable' where a bottom flap's opening leaves the "
                        "workspace instead of letting go and pressing it on from above (docs/simulation.md)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print one JSON object (stable keys, see docs/cli.md)")
    p.add_argument("--video", default=None, help="write an animated GIF of the trial (and a PNG of the estimate)")
    p.add_argument("--plot", default=None, help="write the estimate-over-time PNG here (default: beside --video)")
    p.add_argument("--record", default=None, metavar="PATH.rrd",
                   help="record the trial for the rerun viewer (cloud, mask, flow, prior, estimate over time, TCP "
                        "path; needs rerun-sdk: pip install 'screwgraph[record]'); view it with: rerun PATH.rrd")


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


def _numbers(text: str, count: int, message: str) -> list[float]:
    """``count`` finite comma-separated numbers, or InputError ``message`` (with the text given)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != count or not np.all(np.isfinite(values)):
        raise InputError(f"{message}; got {text!r}")
    return values


def parse_object_pose(text: str) -> tuple[tuple[float, float, float], float]:
    x, y, z, yaw = _numbers(text, 4, "--object-pose must be four numbers x,y,z,yaw_deg")
    return (x, y, z), yaw


def parse_handle_point(text: str) -> tuple[float, float, float]:
    """``--handle-point x,y,z``: a point in the object file's frame, metres."""
    x, y, z = _numbers(text, 3, "--handle-point must be three numbers x,y,z (metres, in the object file's frame)")
    return x, y, z


def parse_click(text: str | None) -> tuple[float, float] | None:
    """``--click u,v``: a pixel (column, row) of the camera image, or None without the flag."""
    if text is None:
        return None
    u, v = _numbers(text, 2, "--click must be two numbers u,v (the pixel's column and row)")
    return u, v


def trial_config_from_args(args):
    from screwgraph.trials.trial_config import TrialConfig
    from screwgraph.world.scene import DEFAULT_SCENE
    from screwgraph.world.scene_io import load_scene

    # What the trial starts from and grasps, the same for a scene's front and an object of one's own.
    if args.tilt_flaps and args.base != "mobile":
        raise InputError("--tilt-flaps needs --base mobile: the base placement chooses the grasp's tilt")
    if args.no_stand_again and args.base != "mobile":
        raise InputError("--no-stand-again needs --base mobile: only the mobile base stands again")
    if args.no_push_flaps and args.base != "mobile":
        raise InputError("--no-push-flaps needs --base mobile: only the mobile base sees the part's points it "
                         "pushes on")
    common = dict(prior=args.prior, click_uv=parse_click(args.click), grasp=args.grasp, base=args.base,
                  tilt_flaps=args.tilt_flaps, stand_again=not args.no_stand_again,
                  push_flaps=not args.no_push_flaps, seed=args.seed)
    if args.object is None:
        for flag in ("handle_site", "handle_point", "joint", "object_pose", "site_frame"):
            if getattr(args, flag) not in (None, False):
                raise InputError(f"--{flag.replace('_', '-')} needs --object FILE")
        scene = DEFAULT_SCENE if args.scene is None else load_scene(args.scene)
        return TrialConfig(scene=scene, front=_front_name(scene, args.door), **common)
    if args.handle_site is None and args.handle_point is None:
        raise InputError("--object needs the handle: --handle-point X,Y,Z (a point on it, in the file's frame) or "
                         "--handle-site NAME (a site there)")
    if args.site_frame and args.handle_site is None:
        raise InputError("--site-frame trusts a handle site's frame; it needs --handle-site NAME")
    pose = None if args.object_pose is None else parse_object_pose(args.object_pose)
    point = None if args.handle_point is None else parse_handle_point(args.handle_point)
    return TrialConfig(object_file=args.object, handle_site=args.handle_site, handle_point=point,
                       site_frame=args.site_frame, object_joint=args.joint, object_pose=pose, **common)


def unreachable_message(result) -> str:
    """What to say when the arm could not reach the handle: where it is, and what to change."""
    from screwgraph.world.object_placement import (
        PLACEMENT_HEIGHT_RANGE_M,
        PLACEMENT_REACH_M,
    )

    x, y, z = result.handle_position_world_m
    where = (f"the arm cannot reach the handle of {result.front!r} at ({x:.2f}, {y:.2f}, {z:.2f}) m "
             f"(no IK solution for the grasp and pre-grasp, or the approach did not get there)")
    if result.object_placement == "given":
        return (f"{where}; move the object with --object-pose (the handle about {PLACEMENT_REACH_M:g} m in front of "
                f"the robot base, {PLACEMENT_HEIGHT_RANGE_M[0]:g}-{PLACEMENT_HEIGHT_RANGE_M[1]:g} m high, its z axis "
                "facing the robot), or leave --object-pose out to place it automatically")
    if result.object_placement == "automatic":
        check = ("check that the point is on the handle (with --site-frame: that the site's z axis points out of "
                 "the part and its x along the bar)")
        return (f"{where} after placing the object at --object-pose {result.object_pose_text()}; {check}, or place "
                "it with --object-pose")
    return f"{where}; move the cabinet closer in the scene file (docs/scenes.md)"


def write_estimate_plot(result, path) -> Path:
    """The estimate-over-time PNG of a trial (type probabilities, axis error, opening)."""
    from screwgraph.trials.trial_pictures import plot_estimate_history

    history = result.history
    key = "opened" if result.opening_source == "truth" else "theta"  # estimated: along the estimate
    # An estimated opening is in the final estimate's unit: leave out what was logged under another type.
    opening = [(h["t"], h[key]) for h in history
               if key in h and (key == "opened" or h.get("joint_type") == result.joint_type_est)]
    # Without a true joint there is no axis error to plot (a zero twist makes it nan).
    truth = result.truth_twist_world if result.truth_twist_world is not None else [0.0] * 6
    return plot_estimate_history(history, truth, result.joint_type_true, path, opening, result.unit)


def run_from_args(args) -> int:
    from screwgraph.trials.open_trial import run_trial
    from screwgraph.trials.trial_pictures import write_gif

    config = trial_config_from_args(args)
    if args.video is not None and Path(args.video).suffix.lower() != ".gif":
        raise InputError(f"--video writes an animated GIF; give a path ending in .gif, not {args.video!r}")
    frames = []
    recording = None
    if args.record is not None:
        from screwgraph.trials.trial_recording import TrialRecording

        recording = TrialRecording(args.record)

    def on_frame(world, t: float) -> None:
        if args.video is not None:
            frames.append(world.camera.capture_rgb())
        if recording is not None:
            recording.on_frame(world, t)

    result = run_trial(config, on_frame=on_frame, on_vision=None if recording is None else recording.on_vision)
    if recording is not None:
        recording.finish(result)
    if result.unreachable_before_grasp:
        raise InputError(unreachable_message(result))
    plot_path = args.plot or (None if args.video is None else str(Path(args.video).with_name(
        Path(args.video).stem + "_estimate.png")))
    written = [] if recording is None else [str(recording.path)]
    if args.video is not None:
        written.append(str(write_gif(frames, args.video, VIDEO_FPS)))
    if plot_path is not None:
        written.append(str(write_estimate_plot(result, plot_path)))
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
