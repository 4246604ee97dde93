"""The demo's pictures of the camera step: the image and the click, the mask, and the flow with the prior's axis.

:func:`write_pictures` writes, into the demo's folder, ``camera.png`` (the camera image and the click),
``mask.png`` (the mask over the image), ``flow.png`` (:data:`FLOW_ARROWS` of the predicted flow vectors as
arrows, the longest :data:`FLOW_ARROW_M` long, the context points the network saw around the mask as dots,
and the prior's hinge axis or slide direction, dashed, all projected into the image) and ``estimate.png``
(the estimate over time, as ``screwgraph open`` draws it). Without a mask, ``mask.png`` and ``flow.png``
are not written; with a mask but no fit, they show the mask and the flow without an axis.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: Flow arrows drawn in ``flow.png``, and the length in metres of the longest one.
FLOW_ARROWS, FLOW_ARROW_M = 160, 0.08


def write_pictures(observation, result, out: Path) -> dict:
    """camera.png, mask.png, flow.png (when the vision step gave them) and estimate.png; their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from screwgraph.trials.open_command import write_estimate_plot

    frame, vision = observation.camera.frame, observation.vision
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
        u, v = observation.camera.click_uv
        if np.isfinite(u) and np.isfinite(v):
            ax.plot([u], [v], marker="+", color="red", markersize=18, mew=2.5)
            ax.plot([u], [v], marker="o", markerfacecolor="none", color="red", markersize=14, mew=1.5)

    def save(fig, name: str) -> None:
        fig.tight_layout(pad=0.2)
        fig.savefig(out / f"{name}.png")
        plt.close(fig)
        files[name] = str(out / f"{name}.png")

    u, v = observation.camera.click_uv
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
