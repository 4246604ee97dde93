"""``screwgraph demo``: the whole system once, on the built-in scene: click, mask, flow, prior, grasp, open.

Usage:
    screwgraph demo                               # the top flap of the built-in cabinet; files in results/demo
    screwgraph demo --front front_a               # another front (front_a..front_d)
    screwgraph demo --click 300,310               # the simulated user clicks this pixel (u = column, v = row)
    screwgraph demo --video results/demo/demo.gif # also an animated GIF of the camera

The paper's full-system protocol in simulation (:func:`~screwgraph.trials.open_trial.run_trial` with
``prior='network'``): the built-in scene (:data:`~screwgraph.world.scene.DEFAULT_SCENE`: one cabinet of
four fronts that look alike but open four ways), the arm turns out of the camera's view, the camera
captures, a simulated user clicks the handle of the chosen front (or ``--click``), the clicked part is
masked, the flow network predicts its articulation flow, the affordance fit turns the flow into the
starting guess of the joint, and the iiwa grasps the handle and opens the front with the online
estimator in the loop.

**The default front is ``front_d``, the top-hinged flap**, because it shows what the vision prior is
for: the network is at its best on flaps and drawers (flow cosine 0.99 and 1.00 on unseen cabinets,
docs/perception.md; on the default flap the prior's axis is 1-4 deg and its hinge 2-3 cm from the true
one), and unlike a drawer's a hinge's flow grows from the axis, which the arrows in ``flow.png`` show.
On the side-hinged doors the network hedges between a door and a sliding door (flow cosine 0.75),
though the prior there came out right too (docs/perception.md).

Writes into ``--out`` (default ``results/demo``): ``camera.png`` (the camera image and the click),
``mask.png`` (the mask over the image), ``flow.png`` (the predicted flow as arrows, the context points the
network saw around the mask as dots, and the prior's axis, projected into the image), ``estimate.png`` (the estimate over time), ``summary.json`` and
``summary.md``; with ``--video PATH.gif`` also the GIF. A click that gives no prior (the background, no
depth, an empty mask) prints one line and the demo goes on without a prior (without a mask,
``mask.png`` and ``flow.png`` are not written; with a mask but no fit, they show the mask and the flow
without an axis). Progress goes to stderr.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from screwgraph.errors import InputError

DEFAULT_FRONT = "front_d"
DEFAULT_OUT = "results/demo"
#: Camera frames per simulated second recorded for ``--video`` (and the GIF's frame rate: real time).
VIDEO_FPS = 10.0
#: Flow arrows drawn in ``flow.png``, and the length in metres of the longest one.
FLOW_ARROWS, FLOW_ARROW_M = 160, 0.08


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="the full system once: click a handle, vision prior, grasp and open",
                       description="Click, mask, flow network, prior, grasp and open with online estimation, "
                                   "on the built-in scene; writes pictures and a summary.")
    p.add_argument("--front", default=None,
                   help=f"the front to open, whose handle the simulated user clicks (default {DEFAULT_FRONT}, the "
                        "top flap; with --click, the front under the click)")
    p.add_argument("--click", default=None, metavar="U,V",
                   help="click this pixel of the camera image instead (u = column, v = row)")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"folder for pictures and summaries (default {DEFAULT_OUT})")
    p.add_argument("--video", default=None, help="also write an animated GIF of the camera here")
    p.add_argument("--seed", type=int, default=0, help="seeds the point subsets given to the network")
    p.add_argument("--time-limit", type=float, default=30.0,
                   help="simulated seconds the opening may take (default 30)")


class _Progress:
    def __init__(self):
        self.start = time.perf_counter()

    def __call__(self, message: str) -> None:
        print(f"[{time.perf_counter() - self.start:5.1f} s] {message}", file=sys.stderr, flush=True)


def front_under_click(scene, click_uv) -> str | None:
    """The front of ``scene`` seen at pixel ``click_uv`` of its camera (rendered without the robot), or None."""
    import mujoco

    from screwgraph.perception.point_cloud import pixel_of
    from screwgraph.world.camera import SimCamera
    from screwgraph.world.scene import build_scene

    model = build_scene(scene)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with SimCamera.for_scene(model, data, scene.camera) as camera:
        frame = camera.capture()
    pixel = pixel_of(frame, *click_uv)
    body = -1 if pixel is None else int(frame.segmentation[pixel[1], pixel[0]])
    name = None if body < 0 else model.body(body).name
    return name if name in scene.front_names() else None


def run_demo(front: str | None = None, click_uv=None, out: str | Path = DEFAULT_OUT, video: str | None = None,
             seed: int = 0, time_limit_s: float = 30.0, progress=None):
    """Run the demo and write its files; returns the summary (as written to ``summary.json``) and the
    :class:`~screwgraph.trials.open_trial.TrialResult`.

    ``front``: the front to open (default :data:`DEFAULT_FRONT`, or with ``click_uv`` the front under the
    click; a click on none of them opens the default front, without a prior if the click gives none).
    """
    from screwgraph.trials.open_trial import TrialConfig, run_trial
    from screwgraph.world.scene import DEFAULT_SCENE

    wall_start = time.perf_counter()
    progress = progress or (lambda message: None)
    names = DEFAULT_SCENE.front_names()
    if front is not None and front not in names:
        raise InputError(f"--front {front!r} is not a front of the built-in scene; fronts: {', '.join(names)}")
    if video is not None and Path(video).suffix.lower() != ".gif":
        raise InputError(f"--video writes an animated GIF; give a path ending in .gif, not {video!r}")
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise InputError(f"--out {str(out)!r} cannot be made a folder: {error.strerror or error}") from None
    if front is None and click_uv is not None:
        front = front_under_click(DEFAULT_SCENE, click_uv)
        if front is None:
            front = DEFAULT_FRONT
            progress(f"the click ({click_uv[0]:g}, {click_uv[1]:g}) is on none of the fronts; the robot opens "
                     f"{front}")
    front = front or DEFAULT_FRONT
    config = TrialConfig(scene=DEFAULT_SCENE, front=front, prior="network", click_uv=click_uv, seed=seed,
                         time_limit_s=time_limit_s, frame_rate_hz=VIDEO_FPS)
    frames, seen = [], {}

    def on_frame(world, t: float) -> None:
        # The scene camera at half size and without shadows, for speed: a 640x480 GIF of the demo is 9 MB,
        # and a frame with shadows takes 0.2-0.4 s to render on a CPU against 0.07 s (measured under load).
        if "video_camera" not in seen:
            from screwgraph.world.camera import CAMERA_NAME, SimCamera

            width, height = DEFAULT_SCENE.camera.width_px // 2, DEFAULT_SCENE.camera.height_px // 2
            seen["video_camera"] = SimCamera(world.model, world.data, CAMERA_NAME, width, height, shadows=False)
        frames.append(seen["video_camera"].capture_rgb())

    def on_vision(observation) -> None:
        seen["observation"] = observation
        record = observation.record
        if record["failure"] is not None:
            print(f"screwgraph demo: the click gave no prior: {record['failure']}; going on without a prior",
                  file=sys.stderr, flush=True)
        else:
            progress(_vision_line(record))
        progress(f"grasping the handle of {front} and opening it with online estimation ...")

    who = f"({click_uv[0]:g}, {click_uv[1]:g})" if click_uv is not None else f"the handle of {front}"
    progress(f"built-in scene, {len(names)} look-alike fronts; the arm turns out of the camera's view, the camera "
             f"captures, the simulated user clicks {who}")
    try:
        result = run_trial(config, on_frame=on_frame if video is not None else None, on_vision=on_vision)
    finally:
        if "video_camera" in seen:
            seen["video_camera"].close()
    trial_wall_s = time.perf_counter() - wall_start
    progress(f"{'opened' if result.success else 'FAILED: ' + str(result.failure)}; writing pictures")
    observation = seen["observation"]
    files = _pictures(observation, result, out)
    if video is not None:
        from screwgraph.trials.trial_pictures import write_gif

        files["video"] = str(write_gif(frames, video, VIDEO_FPS))
    record = result.to_json_dict()
    record.pop("history", None)
    summary = {
        "front": result.front, "front_kind": result.front_kind, "success": result.success,
        "failure": result.failure, "opened": result.opened, "target": result.target, "unit": result.unit,
        "joint_type_true": result.joint_type_true, "joint_type_est": result.joint_type_est,
        "tangent_similarity": record["tangent_similarity"], "vision": result.vision,
        "sim_time_s": result.sim_time_s, "trial_wall_time_s": trial_wall_s, "files": files, "trial": record,
    }
    files["summary_json"] = str(out / "summary.json")
    files["summary_md"] = str(out / "summary.md")
    summary["wall_time_s"] = time.perf_counter() - wall_start  # of run_demo, less writing the summaries
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    (out / "summary.md").write_text(summary_markdown(summary, result))
    return summary, result


def _vision_line(record: dict) -> str:
    from screwgraph.trials.network_prior import vision_summary

    t = record["timings_s"]
    stages = ", ".join(f"{k} {1000 * t[k]:.0f} ms" for k in ("segment", "network", "fit") if k in t)
    return vision_summary(record) + (f" [{stages}]" if stages else "")


def _pictures(observation, result, out: Path) -> dict:
    """camera.png, mask.png, flow.png (when the vision step gave them) and estimate.png; their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from screwgraph.trials.open_command import write_estimate_plot

    frame, vision = observation.frame, observation.vision
    files = {}

    def figure(title: str):
        h, w = frame.rgb.shape[:2]
        fig, ax = plt.subplots(figsize=(w / 100, h / 100 + 0.35), dpi=100)
        ax.imshow(frame.rgb)
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
        ax.set_axis_off()
        ax.set_title(title, fontsize=9)
        return fig, ax

    def click_marker(ax) -> None:
        u, v = observation.click_uv
        if np.isfinite(u) and np.isfinite(v):
            ax.plot([u], [v], marker="+", color="red", markersize=18, mew=2.5)
            ax.plot([u], [v], marker="o", markerfacecolor="none", color="red", markersize=14, mew=1.5)

    def save(fig, name: str) -> None:
        fig.tight_layout(pad=0.2)
        fig.savefig(out / f"{name}.png")
        plt.close(fig)
        files[name] = str(out / f"{name}.png")

    u, v = observation.click_uv
    fig, ax = figure(f"camera image; the simulated user clicks ({u:.0f}, {v:.0f})")
    click_marker(ax)
    save(fig, "camera")
    if vision.mask is not None:
        fig, ax = figure(f"mask ({vision.backend}): {vision.n_mask_pixels} pixels with depth")
        overlay = np.zeros((*vision.mask.shape, 4))
        overlay[vision.mask] = (0.1, 0.8, 0.2, 0.45)
        ax.imshow(overlay)
        click_marker(ax)
        save(fig, "mask")
    if vision.flow_cam is not None:
        fig, ax = figure(_flow_title(observation.record))
        _draw_flow(ax, frame, vision)
        if vision.fit is not None:
            _draw_axis(ax, frame, vision)
        click_marker(ax)
        save(fig, "flow")
    files["estimate"] = str(write_estimate_plot(result, out / "estimate.png"))
    return files


def _flow_title(record: dict) -> str:
    if record["prior_type"] is None:
        return "predicted flow"
    error = record["axis_error_deg"]
    truth = "" if record["type_right"] is None else (", wrong type" if not record["type_right"] else
                                                      f", {error:.1f} deg from the true axis" if error is not None
                                                      else "")
    return f"predicted flow (arrows) and the {record['prior_type']} prior (dashed){truth}"


def _draw_flow(ax, frame, vision) -> None:
    from screwgraph.perception.point_cloud import project_points_world

    if vision.context_points_cam is not None and len(vision.context_points_cam):
        from screwgraph.perception.point_cloud import pixels_from_points_cam

        uv = pixels_from_points_cam(frame.K, vision.context_points_cam)
        ax.plot(uv[:, 0], uv[:, 1], ".", color="deepskyblue", markersize=1.5, alpha=0.7,
                label="context points (around the mask)")
        ax.legend(loc="lower right", fontsize=7, markerscale=5)
    points, flow = vision.points_world, vision.flow_world
    pick = np.random.default_rng(0).permutation(len(points))[:FLOW_ARROWS]
    tail, _ = project_points_world(frame, points[pick])
    head, _ = project_points_world(frame, points[pick] + FLOW_ARROW_M * flow[pick])
    ok = np.all(np.isfinite(tail), 1) & np.all(np.isfinite(head), 1)
    d = head[ok] - tail[ok]
    ax.quiver(tail[ok, 0], tail[ok, 1], d[:, 0], d[:, 1], angles="xy", scale_units="xy", scale=1.0,
              color="gold", width=0.003, headwidth=4, edgecolor="black", linewidth=0.3)


def _draw_axis(ax, frame, vision) -> None:
    """The prior's hinge line across the part (dashed), or its slide direction from the click (an arrow)."""
    from screwgraph.perception.point_cloud import project_points_world
    from screwgraph.screw import (
        JointType,
        closest_point_on_axis,
        screw_parameters_from_twist,
    )

    params = screw_parameters_from_twist(vision.fit.twist_world)
    points = vision.points_world
    centre = points.mean(0)
    size = float(np.max(np.linalg.norm(points - centre, axis=1)))
    d = params.axis_direction / np.linalg.norm(params.axis_direction)
    if params.joint_type is JointType.REVOLUTE:
        q = closest_point_on_axis(params, centre)
        ends = np.stack([q - 1.2 * size * d, q + 1.2 * size * d])
        uv, _ = project_points_world(frame, ends)
        ax.plot(uv[:, 0], uv[:, 1], "--", color="magenta", lw=2.5, label="prior hinge axis")
    else:
        p = vision.grasp_point_world
        uv, _ = project_points_world(frame, np.stack([p, p + 0.5 * size * d]))
        ax.annotate("", xy=uv[1], xytext=uv[0], arrowprops=dict(arrowstyle="->", color="magenta", lw=2.5,
                                                               linestyle="--"))
        ax.plot([], [], "--", color="magenta", lw=2.5, label="prior slide direction")
    ax.legend(loc="lower left", fontsize=8)


def summary_text(summary: dict, result) -> str:
    """The few lines printed for people."""
    lines = [result.summary(),
             f"demo took {summary['wall_time_s']:.1f} s of wall time; files in "
             f"{Path(summary['files']['summary_md']).parent}:"]
    lines.extend(f"  {path}" for path in summary["files"].values())
    return "\n".join(lines)


def summary_markdown(summary: dict, result) -> str:
    v = summary["vision"]
    scale, unit = (180.0 / np.pi, "deg") if result.unit == "rad" else (100.0, "cm")
    similarity = summary["tangent_similarity"]
    lines = [f"# screwgraph demo: {result.front} ({result.front_kind})", "",
             f"* outcome: {'opened' if result.success else f'FAILED ({result.failure})'}, "
             f"{scale * result.opened:.1f} of {scale * result.target:.1f} {unit}",
             f"* click: ({v['click_uv'][0]:.1f}, {v['click_uv'][1]:.1f}) px ({v['click_source']})",
             ]
    if v["failure"] is not None:
        lines.append(f"* vision: no prior: {v['failure']}")
    else:
        truth = ("" if v["type_right"] is None else " (WRONG type)" if not v["type_right"] else
                 f", axis {v['axis_error_deg']:.1f} deg from the truth" if v["axis_error_deg"] is not None else "")
        if v.get("axis_offset_m") is not None:
            truth += f", hinge {100 * v['axis_offset_m']:.1f} cm from the true one at the handle"
        lines.append(f"* vision prior: {v['prior_type']} (true {result.joint_type_true}){truth}; mask "
                     f"{v['mask_pixels']} px, {v['n_points']} mask points and "
                     f"{v['n_context_points']} context points to the network ({v['method']} fit)")
    t = v["timings_s"]
    lines.append("* vision timings: " + ", ".join(f"{k} {1000 * s:.0f} ms" for k, s in t.items()))
    lines += [f"* final estimate: {result.joint_type_est}, tangent similarity "
              f"{'n/a' if similarity is None else f'{similarity:.3f}'}",
              f"* {result.sim_time_s:.1f} s simulated (of which {v['observe_sim_s']:.1f} s turning out of the "
              f"camera's view and back); {summary['wall_time_s']:.1f} s of wall time", "",
              "| what | file |", "|---|---|"]
    names = {"camera": "camera image and click", "mask": "mask", "flow": "flow and prior",
             "estimate": "estimate over time", "video": "video"}
    for key, path in summary["files"].items():
        if key in names:
            lines.append(f"| {names[key]} | [{Path(path).name}]({Path(path).name}) |")
    lines.append("")
    lines += [f"![{names[k]}]({Path(summary['files'][k]).name})" for k in ("camera", "mask", "flow", "estimate")
              if k in summary["files"]]
    return "\n".join(lines) + "\n"


def run_from_args(args) -> int:
    from screwgraph.trials.open_command import parse_click

    click = parse_click(args.click)
    if not (np.isfinite(args.time_limit) and args.time_limit > 0):
        raise InputError(f"--time-limit must be a positive number of seconds, got {args.time_limit!r}")
    summary, result = run_demo(args.front, click, args.out, args.video, args.seed, args.time_limit, _Progress())
    print(summary_text(summary, result))
    return 0
