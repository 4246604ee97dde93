"""The mobile base's second stance: an opening that left the workspace is closed, and tried again from
where the estimated path is reachable.

Usage (inside :func:`~screwgraph.trials.open_trial.run_trial`, with ``TrialConfig.base == 'mobile'`` and
``TrialConfig.stand_again``)::

    plan = plan_second_stance(world.desc, estimator.estimate(), T_world_handle, config, bar=grasp)
    if plan.moved_desc is not None:       # worth it: from there the estimated path is inside the workspace
        ... ReturnAndRelease, then world.moved_to(plan.moved_desc, keep_parts=True) ...

Why: before the approach the robot stands where the *prior's* path and the generic fronts' stay in reach
(:mod:`~screwgraph.trials.base_step`). When the prior was wrong, the true path may leave the workspace
half-way (campaign seeds 8 and 9: 51 of the 68 failures were ``unreachable`` after 30 % or more of the
opening, most of them bottom flaps whose prior was a door or a drawer). By then the estimator knows the
joint. So, once per trial:

1. :func:`plan_second_stance`: the estimate becomes the guess (:func:`estimate_guess`: its twist, with its
   covariance plus the default prior's), and the base placement is asked where to stand for it, from the
   grasp at the start of the opening (the part will be carried back there). Not done when the estimate
   says the part has already opened past the target (``target_rad`` or ``target_m``: the robot's own
   measure, with :data:`DONE_MARGIN` for its error; standing again would close it first). With the bar seen, a flap's
   grasp turned against the estimated opening is offered beside the straight one
   (:func:`~screwgraph.control.grasp_tilt.grasp_tilts`): the tilt that loses where a prior is wrong
   (``TrialConfig.tilt_flaps``, off by default) is safe with the joint measured. Not worth it (and not done)
   without a moving estimate, when no pose keeps the estimate's path inside (nor, for an unsure hinge
   estimate, that of the slide along its chord: :func:`chord_slide_guess`, which then becomes the guess),
   or when the best pose is the one the robot stands at, with the same straight grasp;
2. the trial carries the part back and lets go
   (:class:`~screwgraph.control.return_and_release.ReturnAndRelease`), the platform moves (the world is
   rebuilt with the parts as they are), and a new controller grasps the handle where the encoders say it
   is now (:func:`handle_after_release`) and opens with a fresh estimator whose prior is the estimate.
   The trial is then scored on the second stance alone (the part was closed again), with its own
   ``time_limit_s``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from screwgraph.control.prior_source import DEFAULT_PRIOR_SIGMA, PriorGuess
from screwgraph.estimation.factors.affordance_factor import TwistPrior
from screwgraph.screw import JointType, exp_twist
from screwgraph.trials.base_step import choose_stance

#: The base must move at least this far (m) or turn this much (deg) for a second stance to be worth it.
MIN_MOVE_M, MIN_TURN_DEG = 0.05, 5.0

#: The estimate must say the part opened this much past the target (a fraction of it) to skip the second
#: stance: the first stance's estimated opening overshot the true one by 0.7-7.5 deg (median 1.7) on the 19
#: revolute trials of campaign seed 10 that failed unreachable, and two of them (#123, #177, estimated 61 deg
#: at 56 and 60) were skipped with the target not reached. 10 %: 66 deg or 27.5 cm, inside the schedule's
#: 70 deg / 0.30 m turn-back.
DONE_MARGIN = 0.10

#: When no stance keeps a hinge estimate's path in reach, the slide along the chord its handle travelled is
#: planned for instead, if the estimate gives a slide at least this probability: the estimate leans
#: revolute when unsure (a door driven as a drawer costs more than the reverse; see
#: :mod:`~screwgraph.estimation.type_evidence`), so a slide seen over a few centimetres may come out as a
#: hinge about 1 m away, whose 60 deg path no stance reaches (campaign seed 15 #89 and #299: low sliders
#: 8 and 11 cm open, a slide's probability 0.69 and 0.37, and no second stance).
SLIDE_MIN_PROBABILITY = 0.2


@dataclass(frozen=True)
class SecondStance:
    """What :func:`plan_second_stance` decided.

    Attributes:
        moved_desc: the scene with the platform at the new pose; None: no second stance (``reason`` says why).
        guess: the estimate as a guess (None without a moving estimate).
        tilt: the grasp's tilt for the new stance (None: straight).
        record: for the trial's record: the new base record (``base``), the estimate's type and opening,
            and ``reason``.
    """

    moved_desc: object | None
    guess: PriorGuess | None
    tilt: object | None
    record: dict


def estimate_guess(estimate, sigma: float = DEFAULT_PRIOR_SIGMA) -> PriorGuess | None:
    """The estimate as a starting guess: its twist, with its covariance plus ``sigma**2`` on every component
    (the default prior's, so a second stance can still correct it); None for a rigid or missing estimate."""
    if estimate is None or estimate.joint_type not in (JointType.REVOLUTE, JointType.PRISMATIC):
        return None
    cov = np.eye(6) * sigma**2
    if estimate.covariance_world is not None and np.all(np.isfinite(estimate.covariance_world)):
        c = np.asarray(estimate.covariance_world, dtype=float)
        cov = cov + 0.5 * (c + c.T)
    opened = float(estimate.thetas[-1]) if estimate.thetas.size else 0.0
    unit = f"{np.degrees(opened):.0f} deg" if estimate.joint_type is JointType.REVOLUTE else f"{100 * opened:.0f} cm"
    prior = TwistPrior(np.asarray(estimate.twist_world, dtype=float), cov, "estimate")
    return PriorGuess("estimate", prior, f"the first stance's estimate ({estimate.joint_type.value}, "
                                         f"{estimate.n_measurements} poses over {unit})")


def chord_slide_guess(estimate, p_world: np.ndarray, sigma: float = DEFAULT_PRIOR_SIGMA) -> PriorGuess | None:
    """The estimate's prismatic alternative, for a hinge estimate that a slide explains nearly as well: a slide
    along the chord the point ``p_world`` (the handle at the start of the opening) travelled on the estimated
    arc, with the default prior's ``sigma`` on every component. None unless the estimate is revolute, has
    opened, and gives a prismatic joint at least :data:`SLIDE_MIN_PROBABILITY`."""
    if estimate is None or estimate.joint_type is not JointType.REVOLUTE or not estimate.thetas.size:
        return None
    p_slide = float((estimate.type_probabilities or {}).get(JointType.PRISMATIC, 0.0))
    theta = float(estimate.thetas[np.argmax(np.abs(estimate.thetas))])
    p = np.asarray(p_world, dtype=float)
    chord = exp_twist(np.asarray(estimate.twist_world, dtype=float), theta).transformFrom(p) - p
    if p_slide < SLIDE_MIN_PROBABILITY or np.linalg.norm(chord) < 1e-3:
        return None
    twist = np.concatenate([np.zeros(3), chord / np.linalg.norm(chord)])
    prior = TwistPrior(twist, np.eye(6) * sigma**2, "estimate")
    return PriorGuess("estimate", prior, f"a slide along the chord of the first stance's hinge estimate "
                                         f"({100 * np.linalg.norm(chord):.0f} cm; a slide's probability "
                                         f"{p_slide:.2f})")


def handle_after_release(T_world_handle0: np.ndarray, T_world_grasp0: np.ndarray,
                         T_world_grasp_released: np.ndarray) -> np.ndarray:
    """The handle's pose now, from the encoders alone: it moved with the grasp, from ``T_world_grasp0`` (the
    gripper closed) to ``T_world_grasp_released`` (it let go)."""
    motion = np.asarray(T_world_grasp_released, dtype=float) @ np.linalg.inv(np.asarray(T_world_grasp0, dtype=float))
    return motion @ np.asarray(T_world_handle0, dtype=float)


def plan_second_stance(desc, estimate, T_world_handle: np.ndarray, config, bar=None, seen=None) -> SecondStance:
    """Whether and where to stand again for ``estimate`` (see the module docstring); ``desc``: the scene as it
    is (the platform where it stands), ``T_world_handle``: the grasp at the start of the opening; ``bar``:
    the view's :class:`~screwgraph.perception.handle_grasp.HandleGrasp`, with which a flap's grasp may be
    turned against the estimated opening (:mod:`~screwgraph.control.grasp_tilt`); ``seen``: what the camera
    saw (:func:`~screwgraph.trials.base_step.view_obstacles`), kept clear of as before the first stance."""
    guess = estimate_guess(estimate)
    if guess is None:
        return SecondStance(None, None, None, {"reason": "no moving estimate to stand for"})
    opened = float(np.max(estimate.thetas)) if estimate.thetas.size else 0.0
    record = {"estimate_type": guess.joint_type.value, "estimate_opened": opened,
              "estimate_measurements": int(estimate.n_measurements)}
    goal = config.target_rad if guess.joint_type is JointType.REVOLUTE else config.target_m
    if opened >= (1.0 + DONE_MARGIN) * goal:
        # Done by the robot's own measure: standing again would close the part and open it again.
        return SecondStance(None, guess, None, {**record, "reason": "the estimate says the part opened past the target"})
    moved, base, tilt = choose_stance(desc, T_world_handle, guess, config, bar, seen=seen)
    record["base"] = base
    if moved is None:
        return SecondStance(None, guess, None, {**record, "reason": f"no base pose reaches the grasp: {base['failure']}"})
    if f"prior ({guess.joint_type.value})" not in base["inside"]:
        slide = chord_slide_guess(estimate, T_world_handle[:3, 3])
        if slide is None:
            return SecondStance(None, guess, None, {**record, "reason": "no base pose keeps the estimated path inside"})
        moved, base, tilt = choose_stance(desc, T_world_handle, slide, config, bar, seen=seen)
        record.update(base=base, estimate_base=record["base"], guess="slide along the chord")
        if moved is None or "prior (prismatic)" not in base["inside"]:
            return SecondStance(None, guess, None, {**record, "reason": "no base pose keeps the estimated path "
                                                    "inside, nor that of a slide along its chord"})
        guess = slide
    here = np.array(desc.robot_base_position_world_m, dtype=float)
    there = np.array(moved.robot_base_position_world_m, dtype=float)
    turn = abs((float(moved.robot_base_yaw_deg) - float(desc.robot_base_yaw_deg) + 180.0) % 360.0 - 180.0)
    if np.linalg.norm(there - here) < MIN_MOVE_M and turn < MIN_TURN_DEG and tilt is None:
        return SecondStance(None, guess, None, {**record, "reason": "the best pose for the estimate is where it stands"})
    return SecondStance(moved, guess, tilt, {**record, "reason": None})
