"""Compliant exploration: find a direction the grasped part can move in when the current guess moves nothing.

Paper (Discussion): "certain incorrect predictions can lead to no motion of the robot in compliant mode,
such as predicted articulations with an orthogonal direction of motion to the true articulation" -- a
sliding door guessed as a drawer or a hinge is pulled along the handle normal, which its rails block,
so the arm never moves and the estimator never gets data; the paper proposes an exploration module
that "could randomly apply forces in different directions until the arm is able to move".

Principle: in joint impedance mode the arm is a spring between its set point and the grasp. A set point
displaced by ``d`` along a unit direction ``u`` pushes the grasp with about ``K d`` along ``u`` (Cartesian
stiffness ``K``, a few hundred N/m here); the part's constraint absorbs the components of that force it
does not allow, so the grasp moves only along the part's free direction, by an amount that shows how
free ``u`` is (the admittance). Probing is therefore safe and informative without knowing the joint:
a blocked direction costs a bounded force (``K x distance``, about 8-16 N for 2.5 cm, less than the
opening's 3 cm lead) and a few millimetres of arm deflection; a free direction moves the part. The
measured grasp poses (encoders through forward kinematics, as always) go to the estimator like any
others, so it learns the joint from whatever moved.

The probes are out-and-back strokes of the set point from the grasp's position when the stall was
detected, in the directions of :func:`probe_directions` (the front plane first; one that the stalled
pull already pushed along hard, likely the closing direction, last), each with a short dwell at the
far end so that a part held by static friction catches up. The first stroke during which the measured
grasp moves ``success_m`` from the start wins, and the direction it found is the one the grasp moved in,
not the one the set point pushed along (:class:`CompliantProbe`): the part's constraint picks its free
direction, and a stroke at an angle to it moves the grasp along it, not along the stroke. Why: on
campaign seed 12, #29 (a slider, the arm low near the floor), the stroke across the bar moved the slider
3.4 cm along its rails, and the stroke along the rails, the IK held by the floor, only 1.1 cm; scored
along each stroke's own direction, no probe reached 12 mm, and the trial ended ``no_motion``.
"""

from __future__ import annotations

import gtsam
import numpy as np

from screwgraph.control.grasp_motions import smooth_fraction
from screwgraph.errors import InputError

#: Directions closer than this (cosine) to the stalled guess were already tried; closer than this to an
#: earlier candidate, they are duplicates.
TRIED_COSINE = 0.9
#: From this alignment (cosine) with the stalled guess on, a front-plane direction counts as tried (it is
#: probed last, its opposite first).
ALIGNMENT_EVIDENCE = 0.5
#: The guess reversed is probed only if it does not push into the panel more steeply than this (cosine).
MAX_INTO_PANEL_COSINE = 0.5
#: A grasp that has moved this far in the front plane since the opening started has shown which way the
#: part opens: that way is probed first, and back towards the start last.
MOVED_EVIDENCE_M = 0.004


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x)


def probe_directions(guess_velocity_world: np.ndarray, bar_world: np.ndarray, across_world: np.ndarray,
                     normal_world: np.ndarray, moved_world: np.ndarray | None = None) -> list[np.ndarray]:
    """Unit directions (world) to probe when the guess, moving the grasp along ``guess_velocity_world``, stalls.

    ``bar_world``, ``across_world`` and ``normal_world`` are the handle's axes (along the bar, across it
    in the front plane, out of the panel). First the four directions in the front plane: across the bar
    (the fingers hold the bar in this direction by form, not friction) and along it (held by the pads'
    friction), both signs, in this order unless the stalled pull had a strong component (cosine of at
    least ``ALIGNMENT_EVIDENCE``) along one of them: a closed front sits at its closing stop, so a
    direction that such a pull pushed along without effect is likely the closing one: its opposite goes
    first, and it goes last of all. Then the pull out of the panel, then the guess reversed unless it
    pushes into the panel (a closed front cannot go there). Directions within about 25 deg of the guess
    (tried in full) or of an earlier direction are left out. For the usual stalled guess, a pull along
    the handle normal, these are the four front-plane directions in the order above.

    ``moved_world``, the grasp's displacement since the opening started, overrides that order when it
    reaches :data:`MOVED_EVIDENCE_M` in the front plane: the part has shown which way it opens (a guess
    at an angle to the true motion drags it a few millimetres before it stalls), so the front-plane
    direction along that motion goes first and the one back towards the start last. Without this, a
    slightly ajar front is probed shut first, and that motion, followed, passes for the opening.
    """
    axes = [np.asarray(a, dtype=float) for a in (guess_velocity_world, bar_world, across_world, normal_world)]
    if any(a.shape != (3,) or not np.all(np.isfinite(a)) for a in axes) or \
            any(np.linalg.norm(a) < 1e-9 for a in axes[1:]):
        raise InputError("probe_directions needs finite 3-vectors (non-zero handle axes)")
    v = axes[0]
    along, across, normal = (_unit(a) for a in axes[1:])
    d = _unit(v) if np.linalg.norm(v) > 1e-9 else normal
    in_plane = (across, -across, along, -along)
    moved = np.zeros(3) if moved_world is None else np.asarray(moved_world, dtype=float)
    if moved.shape != (3,) or not np.all(np.isfinite(moved)):
        raise InputError("probe_directions needs a finite 3-vector for the grasp's displacement")
    moved = moved - (moved @ normal) * normal
    # Which way the evidence says the closing stop is: along the stalled pull, or back along the motion.
    shut = -_unit(moved) if np.linalg.norm(moved) >= MOVED_EVIDENCE_M else d
    tried = [u for u in in_plane if u @ shut >= ALIGNMENT_EVIDENCE]
    first = [u for u in in_plane if u @ shut <= -ALIGNMENT_EVIDENCE]
    rest = [u for u in in_plane if abs(u @ shut) < ALIGNMENT_EVIDENCE]
    candidates = first + rest + [normal] + ([-d] if -d @ normal >= -MAX_INTO_PANEL_COSINE else []) + tried
    directions: list[np.ndarray] = []
    for u in candidates:
        if u @ d < TRIED_COSINE and all(u @ e < TRIED_COSINE for e in directions):
            directions.append(u)
    return directions


class CompliantProbe:
    """Release the stalled pull, then out-and-back set-point strokes from ``p_start_world`` along each of
    ``directions`` in turn.

    Args:
        p_start_world: the grasp position the strokes start from (the measured one at the stall, so that
            the spring starts relaxed).
        directions: unit directions (world), probed in this order.
        distance_m: length of each stroke (the most the set point leaves ``p_start_world``).
        speed_m_s: peak set-point speed of a stroke (smooth law: the mean is 2/3 of it).
        success_m: a stroke wins when the measured grasp has moved this far from the start (in any direction:
            the part's free direction is the one the grasp moved in).
        dwell_s: time the set point rests at the far end of a stroke.
        t0: the time the probing starts.
        p_setpoint_world: where the set point is at ``t0`` (ahead of the stalled grasp, pulling along the
            guess); it first returns to ``p_start_world`` at ``speed_m_s``, releasing that pull, so that
            each stroke pushes only along its own direction. Default: ``p_start_world``.
        release_s: the release's duration (default: from its length at ``speed_m_s``; a caller that also
            releases a rotation may need longer).

    :meth:`offset` is the set point's displacement from the start at time ``t``; :meth:`update` reports
    ``"probing"``, ``"moved"`` (:attr:`found` is the winning direction) or ``"exhausted"`` (every stroke
    is over and none moved the part). :attr:`found` is the unit direction the grasp moved in during the
    winning stroke (:attr:`found_index`), :attr:`best_progress_m` the farthest the grasp got from the start
    during each stroke so far.
    """

    def __init__(self, p_start_world: np.ndarray, directions: list[np.ndarray], distance_m: float,
                 speed_m_s: float, success_m: float, dwell_s: float, t0: float,
                 p_setpoint_world: np.ndarray | None = None, release_s: float | None = None):
        for name, value in (("distance_m", distance_m), ("speed_m_s", speed_m_s), ("success_m", success_m)):
            if not (np.isfinite(value) and value > 0.0):
                raise InputError(f"CompliantProbe {name} must be a positive number, got {value!r}")
        if not (np.isfinite(dwell_s) and dwell_s >= 0.0):
            raise InputError(f"CompliantProbe dwell_s must be a non-negative number, got {dwell_s!r}")
        if not directions:
            raise InputError("CompliantProbe needs at least one direction")
        self.p_start = np.asarray(p_start_world, dtype=float).copy()
        self.directions = [_unit(np.asarray(u, dtype=float)) for u in directions]
        self.distance_m, self.success_m, self.dwell_s, self.t0 = float(distance_m), float(success_m), float(dwell_s), t0
        self.stroke_s = max(1.5 * self.distance_m / speed_m_s, 0.1)
        p_set = self.p_start if p_setpoint_world is None else np.asarray(p_setpoint_world, dtype=float)
        self._release = p_set - self.p_start
        self.release_s = max(1.5 * float(np.linalg.norm(self._release)) / speed_m_s,
                             0.0 if release_s is None else float(release_s))
        self.period_s = 2.0 * self.stroke_s + self.dwell_s
        self.best_progress_m = [0.0] * len(self.directions)
        self.found: np.ndarray | None = None
        self.found_index: int | None = None

    @property
    def duration_s(self) -> float:
        """Time for the release and all strokes, if none succeeds."""
        return self.release_s + self.period_s * len(self.directions)

    def index(self, t: float) -> int:
        """The direction being probed at ``t`` (-1 during the release, ``len(directions)`` once all are over)."""
        if t < self.t0 + self.release_s:
            return -1
        return min(int((t - self.t0 - self.release_s) // self.period_s), len(self.directions))

    def release_fraction(self, t: float) -> float:
        """How much of the release is done at ``t``, from 0 to 1 (the smooth law)."""
        return 1.0 if self.release_s <= 0.0 else smooth_fraction(t, self.t0, self.release_s)

    def offset(self, t: float) -> np.ndarray:
        """Displacement of the set point from the start at time ``t``."""
        k = self.index(t)
        if k < 0:
            return (1.0 - self.release_fraction(t)) * self._release
        if self.found is not None or k >= len(self.directions):
            return np.zeros(3)
        t_in = t - self.t0 - self.release_s - k * self.period_s
        if t_in <= self.stroke_s:
            s = smooth_fraction(t_in, 0.0, self.stroke_s)
        elif t_in <= self.stroke_s + self.dwell_s:
            s = 1.0
        else:
            s = 1.0 - smooth_fraction(t_in - self.stroke_s - self.dwell_s, 0.0, self.stroke_s)
        return s * self.distance_m * self.directions[k]

    def update(self, t: float, p_measured_world: np.ndarray) -> str:
        """Take the measured grasp position at ``t``; returns ``probing``, ``moved`` or ``exhausted``."""
        if self.found is not None:
            return "moved"
        k = self.index(t)
        if k < 0:
            return "probing"
        if k >= len(self.directions):
            return "exhausted"
        moved = np.asarray(p_measured_world, dtype=float) - self.p_start
        distance = float(np.linalg.norm(moved))
        self.best_progress_m[k] = max(self.best_progress_m[k], distance)
        if distance >= self.success_m:
            self.found, self.found_index = moved / distance, k
            return "moved"
        return "probing"


class Exploration:
    """One exploration from a stall, as TCP set-point poses for the controller's IK.

    Args:
        T_world_grasp: the measured grasp pose at the stall; the probes start from it and keep its
            orientation.
        T_world_setpoint: the set point's pose at the stall (leading along the guess); released onto
            ``T_world_grasp`` first, its rotation no faster than ``config.approach_speed_rad_s``.
        guess_velocity_world: the grasp's velocity under the stalled guess (the directions to probe are
            orthogonal to it, see :func:`probe_directions`).
        config: an ``OpeningConfig`` (its ``probe_*`` settings).
        t0: the time the exploration starts.
        R_world_part_tcp: the TCP's orientation that gives the handle's axes (x along the bar, y across
            it, z into the panel): the part's, not the stalled arm's, which the pull has deflected by a
            few degrees. Default: ``T_world_grasp``'s.
        moved_world: the grasp's displacement since the opening started (orders the probes, see
            :func:`probe_directions`). Default: none.
    """

    def __init__(self, T_world_grasp: np.ndarray, T_world_setpoint: np.ndarray, guess_velocity_world: np.ndarray,
                 config, t0: float, R_world_part_tcp: np.ndarray | None = None,
                 moved_world: np.ndarray | None = None):
        self.T_start = np.array(T_world_grasp, dtype=float)
        R = self.T_start[:3, :3]
        A = R if R_world_part_tcp is None else np.asarray(R_world_part_tcp, dtype=float)
        self.directions = probe_directions(guess_velocity_world, A[:, 0], A[:, 1], -A[:, 2], moved_world)
        R_set = np.asarray(T_world_setpoint, dtype=float)[:3, :3]
        self._release_rotvec = np.asarray(gtsam.Rot3.Logmap(gtsam.Rot3(R.T @ R_set)))
        release_s = 1.5 * float(np.linalg.norm(self._release_rotvec)) / config.approach_speed_rad_s
        self.probe = CompliantProbe(self.T_start[:3, 3], self.directions, config.probe_distance_m,
                                    config.probe_speed_m_s, config.probe_success_m, config.probe_dwell_s, t0,
                                    p_setpoint_world=np.asarray(T_world_setpoint, dtype=float)[:3, 3],
                                    release_s=release_s)
        self.t0 = t0

    def target(self, t: float) -> np.ndarray:
        """The set point's pose at ``t``."""
        T = np.array(self.T_start)
        remaining = 1.0 - self.probe.release_fraction(t)
        if remaining > 0.0:
            T[:3, :3] = T[:3, :3] @ gtsam.Rot3.Expmap(remaining * self._release_rotvec).matrix()
        T[:3, 3] += self.probe.offset(t)
        return T

    def update(self, t: float, p_measured_world: np.ndarray) -> str:
        """``probing``, ``moved`` or ``exhausted`` (see :meth:`CompliantProbe.update`)."""
        return self.probe.update(t, p_measured_world)
