"""One run of the demo: the full-system trial on the built-in scene, then its pictures and summaries.

The paper's full-system protocol in simulation (:func:`~screwgraph.trials.open_trial.run_trial` with
``prior='network'``): the built-in scene (:data:`~screwgraph.world.scene.DEFAULT_SCENE`: one cabinet of
four fronts that look alike but open four ways), the arm turns out of the camera's view, the camera
captures, a simulated user clicks the handle of the chosen front (or ``click_uv``), the clicked part is
masked, the flow network predicts its articulation flow, the affordance fit turns the flow into the
starting guess of the joint, and the iiwa grasps the handle and opens the front with the online
estimator in the loop.

**The default front is ``front_d``, the top-hinged flap**, because it shows what the vision prior is
for: the network is at its best on flaps and drawers, and unlike a drawer's a hinge's flow grows from the
axis, which the arrows in ``flow.png`` show. On the side-hinged doors the network hedges between a door
and a sliding door (docs/perception.md and docs/cli.md have the measurements).

Writes into ``out``: the pictures of :func:`~screwgraph.demo.demo_pictures.write_pictures`, ``summary.json``
and ``summary.md`` (:mod:`screwgraph.demo.demo_summary`) and, with ``video``, an animated GIF of the camera
at :data:`VIDEO_FPS`. A click that gives no prior (the background, no depth, an empty mask) prints one line
to stderr and the demo goes on without a prior. Bad arguments raise InputError before any work.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from screwgraph.demo.demo_pictures import write_pictures
from screwgraph.demo.demo_summary import demo_summary, write_summaries
from screwgraph.errors import InputError

DEFAULT_FRONT = "front_d"
DEFAULT_OUT = "results/demo"
#: Camera frames per simulated second recorded for ``--video`` (and the GIF's frame rate: real time).
VIDEO_FPS = 10.0


def front_under_click(scene, click_uv) -> str | None:
    """The front of ``scene`` seen at pixel ``click_uv`` of its camera (rendered without the robot), or None."""
    import mujoco

    from screwgraph.trials.network_prior import clicked_part
    from screwgraph.world.camera import SimCamera
    from screwgraph.world.scene import build_scene

    model = build_scene(scene)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with SimCamera.for_scene(model, data, scene.camera) as camera:
        frame = camera.capture()
    name = clicked_part(model, frame, click_uv)
    return name if name in scene.front_names() else None


def run_demo(front: str | None = None, click_uv=None, out: str | Path = DEFAULT_OUT, video: str | None = None,
             seed: int = 0, time_limit_s: float = 30.0, progress=None):
    """Run the demo and write its files; returns the summary (as written to ``summary.json``) and the
    :class:`~screwgraph.trials.trial_result.TrialResult`.

    ``front``: the front to open (default :data:`DEFAULT_FRONT`, or with ``click_uv`` the front under the
    click; a click on none of them opens the default front, without a prior if the click gives none).
    """
    from screwgraph.trials.open_trial import run_trial
    from screwgraph.trials.trial_config import TrialConfig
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
    files = write_pictures(seen["observation"], result, out)
    if video is not None:
        from screwgraph.trials.trial_pictures import write_gif

        files["video"] = str(write_gif(frames, video, VIDEO_FPS))
    summary = demo_summary(result, trial_wall_s, files, out)
    summary["wall_time_s"] = time.perf_counter() - wall_start  # of run_demo, less writing the summaries
    write_summaries(summary, result, out)
    return summary, result


def _vision_line(record: dict) -> str:
    from screwgraph.trials.network_prior import vision_summary

    t = record["timings_s"]
    stages = ", ".join(f"{k} {1000 * t[k]:.0f} ms" for k in ("segment", "network", "fit") if k in t)
    return vision_summary(record) + (f" [{stages}]" if stages else "")
