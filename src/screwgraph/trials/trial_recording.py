"""A trial recorded for 3D viewing in the rerun viewer: ``screwgraph open --record trial.rrd``, then ``rerun trial.rrd``.

Usage::

    recording = TrialRecording("results/trial.rrd")
    result = run_trial(config, on_frame=recording.on_frame, on_vision=recording.on_vision)
    recording.finish(result)

What it logs, all in the world frame (z up) on the timeline ``sim_time`` (simulated seconds):

* ``camera``: the camera's pose and intrinsics, its colour and depth images and the clicked part's mask
  (when the trial has the network prior's camera step);
* ``world/cloud``: the clicked part's points (coloured from the image); ``world/flow``: the flow the
  network predicted for them; ``world/prior_axis``: the vision prior's axis (a hinge's axis as a line
  through the handle's foot on it, a slide as an arrow from the handle);
* ``world/estimate/axis`` over time, and ``estimate/p_<type>``: the estimator's type probabilities, its
  uncertainty over time; ``world/true_axis`` where the truth is known;
* ``world/grasp``: where the robot grasped (the handle's centre and its outward normal),
  ``world/base``: where the robot's base stood; ``world/tcp`` and ``world/tcp_path``: the TCP (from the
  simulator, for viewing only) and its path.

Needs the ``rerun-sdk`` package (``pip install 'screwgraph[record]'``); nothing is downloaded or shown
while recording: the file is written as the trial runs and opened later with ``rerun FILE.rrd``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from screwgraph.errors import InputError

#: How much of a hinge's axis is drawn, either side of the handle's foot on it (m); a slide's arrow length.
AXIS_HALF_LENGTH_M, SLIDE_ARROW_M = 0.4, 0.25
#: At most this many flow vectors are drawn (evenly subsampled).
MAX_FLOW_ARROWS = 400


def _rerun():
    try:
        import rerun as rr
    except ImportError:
        raise InputError("--record needs the rerun-sdk package: pip install 'screwgraph[record]'") from None
    return rr


def axis_segment(twist, near_point, half_length_m: float = AXIS_HALF_LENGTH_M) -> tuple[np.ndarray, np.ndarray]:
    """(start, end) of what to draw for a normalised twist: a hinge's axis centred at ``near_point``'s foot on
    it, or a slide's arrow from ``near_point`` (start) along the motion (end)."""
    xi = np.asarray(twist, dtype=float)
    omega, v = xi[:3], xi[3:]
    p = np.asarray(near_point, dtype=float)
    n = float(np.linalg.norm(omega))
    if n < 1e-9:
        direction = v / max(float(np.linalg.norm(v)), 1e-12)
        return p, p + SLIDE_ARROW_M * direction
    w = omega / n
    q = np.cross(w, v / n)  # the axis' point nearest the origin (the moment part removed)
    foot = q + float((p - q) @ w) * w
    return foot - half_length_m * w, foot + half_length_m * w


class TrialRecording:
    """Streams one trial to ``path`` (.rrd); call :meth:`finish` with the trial's result at the end."""

    def __init__(self, path: str | Path):
        path = Path(path)
        if path.suffix != ".rrd":
            raise InputError(f"--record writes a rerun recording; give a path ending in .rrd, not {str(path)!r}")
        rr = _rerun()
        path.parent.mkdir(parents=True, exist_ok=True)
        self.rr, self.path = rr, path
        self.stream = rr.RecordingStream("screwgraph")
        self.stream.save(str(path))
        self.stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._tcp: list[np.ndarray] = []
        self._base = None

    def _at(self, t: float) -> None:
        self.stream.set_time("sim_time", duration=float(t))

    def on_frame(self, world, t: float) -> None:
        """The TCP and the base at simulated time ``t`` (the ``on_frame`` of :func:`run_trial`)."""
        rr = self.rr
        self._at(t)
        p = np.asarray(world.tcp_pose_world()[:3, 3], dtype=float)
        self._tcp.append(p)
        self.stream.log("world/tcp", rr.Points3D([p], radii=0.012, colors=[[255, 140, 0]]))
        T = np.asarray(world.T_world_base, dtype=float)
        if self._base is None or not np.allclose(T, self._base):
            self._base = T
            self.stream.log("world/base", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
            self.stream.log("world/base", rr.TransformAxes3D(0.3))

    def on_vision(self, observation) -> None:
        """The camera step and the vision prior (the ``on_vision`` of :func:`run_trial`)."""
        rr = self.rr
        frame, vision = observation.camera.frame, observation.vision
        capture = [t for t, event in observation.camera.events if event == "vision: capture"]
        self._at(capture[0] if capture else 0.0)
        T = np.asarray(frame.T_world_cam, dtype=float)
        h, w = frame.depth_m.shape
        self.stream.log("camera", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        self.stream.log("camera", rr.Pinhole(image_from_camera=frame.K, resolution=[w, h],
                                            camera_xyz=rr.ViewCoordinates.RDF))
        self.stream.log("camera/image", rr.Image(frame.rgb))
        self.stream.log("camera/depth", rr.DepthImage(frame.depth_m, meter=1.0))
        if vision.mask is not None:
            self.stream.log("camera/mask", rr.SegmentationImage(vision.mask.astype(np.uint8)))
        u, v = observation.camera.click_uv
        self.stream.log("camera/click", rr.Points2D([[u, v]], radii=6.0, colors=[[255, 0, 0]]))
        if vision.points_cam is None or len(vision.points_cam) == 0:
            return
        points = vision.points_cam @ T[:3, :3].T + T[:3, 3]
        pixels = np.round(vision.points_cam[:, :2] / vision.points_cam[:, 2:3] * [frame.K[0, 0], frame.K[1, 1]]
                          + [frame.K[0, 2], frame.K[1, 2]]).astype(int)
        pixels = np.clip(pixels, 0, [w - 1, h - 1])
        self.stream.log("world/cloud", rr.Points3D(points, colors=frame.rgb[pixels[:, 1], pixels[:, 0]], radii=0.003))
        if vision.flow_cam is not None:
            step = max(1, len(points) // MAX_FLOW_ARROWS)
            flow = vision.flow_cam[::step] @ T[:3, :3].T
            self.stream.log("world/flow", rr.Arrows3D(origins=points[::step], vectors=0.05 * flow,
                                                      colors=[[60, 120, 255]]))
        if vision.prior is not None:
            grasp = vision.grasp_point_cam @ T[:3, :3].T + T[:3, 3]
            start, end = axis_segment(vision.prior.twist_world, grasp)
            self.stream.log("world/prior_axis", rr.Arrows3D(origins=[start], vectors=[end - start],
                                                            colors=[[255, 60, 200]], labels=["prior"]))

    def finish(self, result) -> Path:
        """The estimate over time, the truth, the grasp; closes the file and returns its path."""
        rr = self.rr
        if len(self._tcp) > 1:
            self.stream.log("world/tcp_path", rr.LineStrips3D([np.array(self._tcp)], colors=[[255, 140, 0]]),
                            static=True)
        handle = np.asarray(result.handle_position_world_m if result.handle_position_world_m is not None
                            else [0.0, 0.0, 0.0], dtype=float)
        self.stream.log("world/grasp", rr.Points3D([handle], radii=0.015, colors=[[255, 0, 0]]), static=True)
        if result.truth_twist_world is not None:
            start, end = axis_segment(result.truth_twist_world, handle)
            self.stream.log("world/true_axis", rr.Arrows3D(origins=[start], vectors=[end - start],
                                                           colors=[[0, 200, 0]], labels=["truth"]), static=True)
        for entry in result.history:
            self._at(entry["t"])
            if entry.get("twist") is not None and np.linalg.norm(entry["twist"]) > 0:
                start, end = axis_segment(entry["twist"], handle)
                self.stream.log("world/estimate/axis", rr.Arrows3D(origins=[start], vectors=[end - start],
                                                                   colors=[[255, 200, 0]],
                                                                   labels=[entry.get("joint_type") or "guess"]))
            for joint_type, p in (entry.get("type_probabilities") or {}).items():
                self.stream.log(f"estimate/p_{joint_type}", rr.Scalars(float(p)))
            if "opened" in entry:
                self.stream.log("estimate/opened", rr.Scalars(float(entry["opened"])))
        self.stream.flush()
        self.stream.disconnect()
        return self.path
