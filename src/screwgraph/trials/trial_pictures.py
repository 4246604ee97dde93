"""Pictures of one opening trial: an animated GIF of the camera view and a plot of the estimate over time.

Usage:
    screwgraph open --video results/open.gif        # writes the GIF and results/open_estimate.png

The GIF is written with Pillow (a matplotlib dependency), so no video codec is needed. The plot shows
what the estimator believed at each moment: the type probabilities and the chosen type, the angle
between the estimated and the true axis (or slide direction), and how far the part was opened.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from screwgraph.errors import InputError
from screwgraph.metrics import axis_angle_error
from screwgraph.screw import JointType


def write_gif(frames: list[np.ndarray], path: str | Path, fps: float = 15.0) -> Path:
    """Write RGB frames (h, w, 3) uint8 as an animated GIF that loops."""
    from PIL import Image

    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise InputError(f"--video writes an animated GIF; give a path ending in .gif, not {path.name!r}")
    if not frames:
        raise InputError("no frames were recorded, so there is no video to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(round(1000.0 / fps)), loop=0,
                   optimize=False)
    return path


def axis_error_deg(twist_world, truth_twist_world) -> float:
    """Angle between estimated and true joint directions (axis for hinges, slide for drawers), sign-free."""
    est, true = np.asarray(twist_world, dtype=float), np.asarray(truth_twist_world, dtype=float)
    a = est[:3] if np.linalg.norm(est[:3]) > 1e-9 else est[3:]
    b = true[:3] if np.linalg.norm(true[:3]) > 1e-9 else true[3:]
    if np.linalg.norm(a) < 1e-12 or np.linalg.norm(b) < 1e-12:
        return float("nan")
    if (np.linalg.norm(est[:3]) > 1e-9) != (np.linalg.norm(true[:3]) > 1e-9):
        return float("nan")  # different types: the directions are not comparable
    return float(np.degrees(axis_angle_error(a, b)))


def plot_estimate_history(history: list[dict], truth_twist_world, joint_type_true: str, path: str | Path,
                          opening: list[tuple[float, float]] | None = None, unit: str = "rad",
                          title: str = "") -> Path:
    """Type probabilities, axis error and opening over time, as a three-panel PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    t = np.array([h["t"] for h in history]) if history else np.zeros(0)
    ax = axes[0]
    # The history is the trial's JSON record, so its joint types are the JointType values (strings).
    colours = {JointType.REVOLUTE.value: "tab:blue", JointType.PRISMATIC.value: "tab:orange",
               JointType.RIGID.value: "tab:gray"}
    for name, colour in colours.items():
        p = [(h.get("type_probabilities") or {}).get(name, np.nan) for h in history]
        ax.plot(t, p, color=colour, label=f"P({name})")
    chosen = [h["joint_type"] for h in history]
    ax.scatter(t, [1.05] * len(t), c=[colours.get(c, "tab:gray") for c in chosen], s=6, marker="s",
               label="chosen type")
    ax.set_ylim(-0.05, 1.12)
    ax.set_ylabel("probability")
    ax.legend(loc="lower right", fontsize=8, ncol=2)
    ax.set_title(title or f"estimate over time (true joint: {joint_type_true})")
    ax = axes[1]
    errors = [axis_error_deg(h["twist"], truth_twist_world) for h in history]
    ax.plot(t, errors, color="tab:green")
    ax.set_ylabel("axis error (deg)")
    if np.nanmax(np.r_[errors, 1.0]) > 20:
        ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax = axes[2]
    if opening:
        ot, ov = zip(*opening)
        scale = np.degrees(1.0) if unit == "rad" else 100.0
        ax.plot(ot, np.asarray(ov) * scale, color="black")
        ax.set_ylabel("opened (deg)" if unit == "rad" else "opened (cm)")
    ax.set_xlabel("time (s)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
