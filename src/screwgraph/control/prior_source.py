"""Starting guesses of the twist ``xi``: the stand-in for the paper's vision affordance (Flowbot3D) prior.

Four sources drawn here from the truth, chosen by name (:data:`PRIOR_KINDS`), and one from the camera:

* ``none``: no prior. The estimator runs without an affordance factor, and until it has an estimate the
  controller pulls straight back along the handle normal, i.e. it acts on a prismatic guess along
  ``-approach`` (:func:`pull_back_twist_world`). Because the grasp point of a hinged door first moves
  almost along its normal, that guess starts a door and a drawer alike.
* ``truth``: the true twist (an oracle, for an upper bound).
* ``wrong``: the wrong joint type, as the network sometimes predicted in the paper: a hinged front gets a
  drawer-like prismatic guess along the handle normal, a drawer or sliding door gets a vertical hinge at
  its left or right edge (drawn with ``rng``), about ``HINGE_BEHIND_HANDLE_M`` behind the handle bar.
* ``noisy``: the truth with its axis direction tilted by ``noise_angle_deg`` about a random direction
  perpendicular to it (drawn with ``rng``); a hinge keeps its point closest to the handle.
* ``network`` (:data:`CAMERA_PRIOR_KINDS`): the vision prior, from a camera frame, a click and the flow
  network (:mod:`screwgraph.perception.vision_prior`); a trial makes it
  (:mod:`screwgraph.trials.network_prior`), not :func:`make_prior`, which has no camera.
  :data:`PRIOR_SOURCES` is every source a trial (and the command line) accepts.

Every guess is oriented so that ``+theta`` moves the handle away from the panel or, for a sliding
guess in the panel's plane, in the true opening direction. The prior's covariance is isotropic with
``sigma`` (the paper uses 1e-3, which trusts the network almost blindly; the default here, 0.05, lets the
data overrule a wrong axis within a few centimetres of motion).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from screwgraph.errors import InputError
from screwgraph.estimation.factors.affordance_factor import TwistPrior
from screwgraph.screw import (
    JointType,
    closest_point_on_axis,
    point_velocity,
    screw_parameters_from_twist,
    twist_from_joint,
)

#: The sources :func:`make_prior` draws (from the truth, or none).
PRIOR_KINDS = ("none", "truth", "wrong", "noisy")
#: Sources that need a camera frame and a click; made by the trial, not by :func:`make_prior`.
CAMERA_PRIOR_KINDS = ("network",)
#: Every source a trial accepts (the choices of ``--prior``).
PRIOR_SOURCES = PRIOR_KINDS + CAMERA_PRIOR_KINDS
DEFAULT_PRIOR_SIGMA = 0.05
#: A side hinge of a cabinet door sits at the back of the panel: 4.5 cm handle standoff + 1.8 cm panel.
HINGE_BEHIND_HANDLE_M = 0.063


@dataclass(frozen=True)
class PriorGuess:
    """A starting guess: the prior handed to the estimator (or None) and a short description."""

    kind: str
    prior: TwistPrior | None
    description: str
    wrong_type: bool = False

    @property
    def joint_type(self) -> JointType | None:
        return None if self.prior is None else self.prior.joint_type

    @property
    def twist_world(self) -> np.ndarray | None:
        return None if self.prior is None else np.asarray(self.prior.twist_world, dtype=float)


def pull_back_twist_world(T_world_handle: np.ndarray) -> np.ndarray:
    """The no-prior guess: a prismatic twist along the handle's z (out of the panel, towards the robot)."""
    n = np.asarray(T_world_handle, dtype=float)[:3, 2]
    return np.concatenate([np.zeros(3), n / np.linalg.norm(n)])


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x)


def _panel_axes(T_world_handle: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(normal out of the panel, up in the panel plane, right as seen by someone facing the panel)."""
    n = _unit(T_world_handle[:3, 2])
    up = np.array([0.0, 0.0, 1.0])
    up = up - (up @ n) * n
    if np.linalg.norm(up) < 1e-6:  # a horizontal panel: take the bar's direction as "up"
        up = T_world_handle[:3, 0] - (T_world_handle[:3, 0] @ n) * n
    up = _unit(up)
    return n, up, _unit(np.cross(up, n))


def _orient(xi: np.ndarray, p_world: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Flip ``xi`` if it moves ``p_world`` against ``direction``."""
    return -xi if point_velocity(xi, p_world) @ direction < 0.0 else xi


def wrong_twist_world(joint_type: JointType, T_world_handle: np.ndarray, side: str,
                      edge_offsets_m: tuple[float, float] = (0.2, 0.2)) -> np.ndarray:
    """The wrong-type guess for a true ``joint_type`` (see the module docstring).

    ``edge_offsets_m`` are the handle's distances to the panel's (left, right) edges as seen from the
    front; ``side`` ('left' or 'right') picks the edge of the hinge guessed for a sliding front.
    """
    T = np.asarray(T_world_handle, dtype=float)
    n, up, right = _panel_axes(T)
    p = T[:3, 3]
    if JointType(joint_type) is JointType.REVOLUTE:
        return pull_back_twist_world(T)
    if side not in ("left", "right"):
        raise InputError(f"side must be 'left' or 'right', got {side!r}")
    offset = edge_offsets_m[1] if side == "right" else -edge_offsets_m[0]
    hinge_point = p - HINGE_BEHIND_HANDLE_M * n + offset * right
    return _orient(twist_from_joint(JointType.REVOLUTE, up, hinge_point), p, n)


def tilted_twist_world(twist_world: np.ndarray, p_world: np.ndarray, angle_rad: float,
                       rng: np.random.Generator) -> np.ndarray:
    """``twist_world`` with its axis direction tilted by ``angle_rad`` about a random perpendicular axis.

    A revolute twist keeps the point of its axis closest to ``p_world`` (the handle), so the guessed hinge
    still passes where the true one does, only crooked.
    """
    params = screw_parameters_from_twist(twist_world)
    d = _unit(params.axis_direction)
    k = rng.normal(size=3)
    k = k - (k @ d) * d
    while np.linalg.norm(k) < 1e-6:  # practically never: a random vector parallel to d
        k = rng.normal(size=3)
        k = k - (k @ d) * d
    k = _unit(k)
    tilted = np.cos(angle_rad) * d + np.sin(angle_rad) * np.cross(k, d)
    if params.joint_type is JointType.PRISMATIC:
        return twist_from_joint(JointType.PRISMATIC, tilted)
    q = closest_point_on_axis(params, p_world)
    xi = twist_from_joint(JointType.REVOLUTE, tilted, q)
    return _orient(xi, p_world, point_velocity(twist_world, p_world))


def make_prior(kind: str, T_world_handle: np.ndarray, truth=None, *, rng: np.random.Generator | None = None,
               noise_angle_deg: float = 15.0, edge_offsets_m: tuple[float, float] = (0.2, 0.2),
               sigma: float = DEFAULT_PRIOR_SIGMA) -> PriorGuess:
    """The starting guess of source ``kind`` for the handle at ``T_world_handle`` (4x4, z out of the panel).

    Args:
        truth: the true joint (anything with ``joint_type`` and a normalised ``twist_world`` in the world
            frame, e.g. ``synthetic.JointTruth``), needed by ``truth``, ``wrong`` and ``noisy``.
        rng: the generator for ``wrong`` (the side of a guessed hinge) and ``noisy`` (the tilt direction).
        noise_angle_deg: the tilt of a ``noisy`` guess.
        edge_offsets_m: handle to the panel's (left, right) edges, seen from the front (for ``wrong``).
        sigma: standard deviation of the prior's isotropic covariance.
    """
    if kind in CAMERA_PRIOR_KINDS:
        raise InputError(f"prior source {kind!r} needs a camera frame and a click, which make_prior does not have; "
                         "use screwgraph.perception.vision_prior.vision_prior, or run_trial(TrialConfig(prior="
                         f"{kind!r}))")
    if kind not in PRIOR_KINDS:
        raise InputError(f"unknown prior source {kind!r}; use one of {', '.join(PRIOR_KINDS)}")
    if not (np.isfinite(sigma) and sigma > 0.0):
        raise InputError(f"prior sigma must be a positive number, got {sigma!r}")
    T = np.asarray(T_world_handle, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"T_world_handle must be a finite 4x4 matrix, got shape {T.shape}")
    if kind == "none":
        return PriorGuess("none", None, "no prior (pull straight back along the handle normal until estimated)")
    if truth is None:
        raise InputError(f"prior source {kind!r} needs the true joint (truth=...)")
    true_type = JointType(truth.joint_type)
    xi_true = np.asarray(truth.twist_world, dtype=float)
    if kind == "truth":
        return PriorGuess("truth", TwistPrior.isotropic(xi_true, sigma, "truth"), f"true {true_type.value} twist")
    if rng is None:
        raise InputError(f"prior source {kind!r} needs rng, a numpy.random.Generator")
    if kind == "wrong":
        side = str(rng.choice(["left", "right"]))
        xi = wrong_twist_world(true_type, T, side, edge_offsets_m)
        what = ("prismatic pull along the handle normal" if true_type is JointType.REVOLUTE
                else f"vertical hinge at the panel's {side} edge")
        return PriorGuess("wrong", TwistPrior.isotropic(xi, sigma, "wrong"), f"wrong type: {what}", wrong_type=True)
    if not (np.isfinite(noise_angle_deg) and 0.0 <= noise_angle_deg <= 90.0):
        raise InputError(f"noise_angle_deg must be in [0, 90], got {noise_angle_deg!r}")
    xi = tilted_twist_world(xi_true, T[:3, 3], np.deg2rad(noise_angle_deg), rng)
    return PriorGuess("noisy", TwistPrior.isotropic(xi, sigma, "noisy"),
                      f"true {true_type.value} twist with its axis tilted by {noise_angle_deg:g} deg")
