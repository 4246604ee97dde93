"""The configuration of one closed-loop opening trial (:func:`~screwgraph.trials.open_trial.run_trial`).

:class:`TrialConfig` holds the world, the front or object to open, the starting guess, the targets, the
estimator's and the controller's settings and the thresholds that score the trial; it checks them on
construction (raising InputError).

Bring your own object (``object_file``): the file's worldbody replaces the scene's cabinets and objects,
at ``object_pose`` or, without one, where :func:`~screwgraph.world.object_placement.place_object_in_reach` puts
its handle in comfortable reach (see :func:`~screwgraph.trials.trial_scene.trial_scene`).
``object_joint`` is used only to score: without it the true joint is unknown, the prior must be ``none`` or
``network``, and the opening is the estimated one: how far the measured grasp moved along the final
estimate (the largest value reached), the target then being set by the estimated type (``target_rad`` or
``target_m``; see :mod:`~screwgraph.trials.trial_scoring`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from screwgraph.control.opening_config import OpeningConfig
from screwgraph.control.prior_source import DEFAULT_PRIOR_SIGMA, PRIOR_SOURCES
from screwgraph.errors import InputError
from screwgraph.noise_profile import MeasurementNoise
from screwgraph.robots.mobile_base import MOBILE_BASE
from screwgraph.world.scene import DEFAULT_SCENE, SceneDescription
from screwgraph.world.validation import check_finite

#: Where a trial grasps: the object's handle site, or the geometry of the captured view at the click.
GRASP_SOURCES = ("site", "view")
#: How the robot stands: ``fixed`` where the scene puts its base, or ``mobile`` on the wheeled platform,
#: which chooses where to stand before the approach (:mod:`screwgraph.control.base_placement`).
BASES = ("fixed", "mobile")

@dataclass(frozen=True)
class TrialConfig:
    """One closed-loop opening trial.

    Attributes:
        scene: the world (with ``object_file``: its camera, robot base and timestep; the object replaces
            its cabinets and objects).
        front: the front to open (None: the scene's first front; must be None with ``object_file``).
        object_file: an MJCF file whose articulated object is opened instead (see the module docstring).
        handle_site: with ``object_file``: the site at the handle, named as in the file. Only its position
            is used (the part, the joint and the grasp are found from the point, see
            :mod:`screwgraph.world.handle_point`), unless ``site_frame``.
        handle_point: with ``object_file``, instead of ``handle_site``: the handle's point ``(x, y, z)`` in
            the file's frame (metres, the object at its closed pose).
        site_frame: with ``handle_site``: trust the site's frame (z out of the part, x along the bar, see
            docs/cli.md) and grasp there by default, as before points were enough.
        object_joint: with ``object_file``: the joint that moves the handle, for scoring only (or None).
        object_pose: with ``object_file``: ``((x, y, z), yaw_deg)`` of the file's origin in the world, or
            None to place the handle in comfortable reach.
        prior: the starting guess, one of ``none``, ``truth``, ``wrong``, ``noisy`` (drawn from the truth by
            :func:`~screwgraph.control.prior_source.make_prior`) or ``network`` (the vision prior: the camera
            captures, the simulated user clicks the handle, the flow network and the affordance fit give the
            guess; see :mod:`screwgraph.trials.network_prior`; on a vision failure the trial runs
            without a prior and ``TrialResult.vision`` says why).
        click_uv: with ``prior='network'`` or ``grasp='view'``: the clicked pixel ``(u, v)``; None: where the
            handle projects.
        grasp: where the gripper grasps: ``site`` (the handle site's frame, as given) or ``view`` (from the
            captured view's geometry at the click, :func:`~screwgraph.perception.handle_grasp.handle_grasp`;
            with any prior: a trial without the network prior then takes the camera step for it alone).
            None (the default): ``view`` for an object given by a point (no ``site_frame``), else ``site``;
            see :attr:`grasp_source`.
        base: ``fixed`` (the arm's base where the scene puts it) or ``mobile``: the arm on the wheeled platform
            (:mod:`screwgraph.robots.mobile_base`), starting at the scene's base (x, y, yaw); once the grasp
            and the guess are known, the base pose is chosen so that the grasp and the predicted opening
            paths stay inside the workspace (:func:`~screwgraph.control.base_placement.choose_base_pose`),
            and the platform is put there (its drive is not simulated); it stays still while opening.
        tilt_flaps: with ``base='mobile'`` and a grasp from the view: offer the base placement a grasp turned
            from above against a flap's opening (:mod:`~screwgraph.control.grasp_tilt`) when the prior is a
            horizontal hinge along the bar or across it. Off by default: on campaign seed 9 it opened 16 of
            the 26 trials where it was offered, the straight grasp 20 (it gains low bottom flaps whose prior
            is right, and loses top flaps and drawers whose prior is a bottom flap; docs/campaign.md).
        stand_again: with ``base='mobile'``: when the opening leaves the workspace half-way, carry the part
            back, let go, stand where the estimated path is reachable and open again, once
            (:mod:`~screwgraph.trials.restand_step`); False: the trial fails ``unreachable`` there.
        push_flaps: with a grasp from the view: when the opening of a flap that falls towards the robot
            leaves the workspace and no second stance is taken, let go and press the flap on from above
            along the estimated arc (:mod:`~screwgraph.trials.push_step`); False: the trial fails there.
        clear_of_view: with ``base='mobile'`` and a grasp from the view: the base placement keeps the arm
            clear of what the camera saw (the scene's points, and the part's face as each predicted path
            moves it: :func:`~screwgraph.trials.base_step.view_obstacles`); False: only of the part's face
            plane and the platform's footprint, as before.
        clear_view: with ``prior='network'``: turn the arm out of the camera's view before capturing (the arm
            at home hides half of the default right door); False captures at home.
        seed: seeds every random choice of the trial (prior side/tilt, encoder noise).
        time_limit_s: simulated time of the opening (from the approach on) before the trial is called a
            ``timeout``; a second stance (``stand_again``) gets it afresh.
        target_rad: opening a hinged front must reach.
        target_m, target_travel_fraction: a sliding front must reach ``min(target_m, fraction x travel)``.
        noise_angle_deg: tilt of a ``noisy`` prior.
        prior_sigma: standard deviation of the prior's isotropic covariance.
        measurement_noise: the estimator's noise model of one measured grasp pose. Encoders through
            forward kinematics are exact to 0.1 mm, but the grasp of a round bar is not rigid about the
            bar's axis: with a hinge parallel to the bar and a wrong estimate, the bar turns between the
            pads and the measured orientation lags the front by up to about 10 deg; about the closing
            axis (a flap's hinge, with a vertical bar) the pads' torsional friction gives way too (measured
            on a campaign flap: the gripper turned 5 deg while the flap turned 31 deg). Only the rotation
            about the approach axis is held by the pads' geometry. Hence 1 mm, and 30, 30 and 5 deg about
            the grasp's x (bar), y (closing) and z (approach): with 5 deg about every axis the lagging
            orientation looked like a translation and the estimator typed flaps prismatic (30 of the 65
            flaps with a vertical bar in the first campaign; with the estimator's default 0.5 deg, the
            trials need several costly re-solves: 30-45 s of CPU instead of 4-8 s).
        max_resolve_measurements: the online estimator's last scheduled batch re-solve (its
            ``OnlineConfig.max_resolve_measurements``), or None (the default) for re-solves whenever the
            measurements have grown by half, throughout. The re-solves refresh the linearisation of the
            measurements the marginalised models absorbed while their estimates still moved; with the
            eliminated graph one costs tens of milliseconds in a trial (it was seconds with the paper's
            graph, when this limit was 20).
        encoder_noise_rad: Gaussian noise added to the simulated encoders.
        controller: the opening controller's settings (stiffness, speeds, limits).
        frame_rate_hz: how often ``on_frame`` is called.
        slip_distance_m: a TCP-to-handle distance that grows by more than this during the opening
            means the grasp slipped.
        grasp_lost_time_s: both pads off the bar for this long during the opening means the grasp is lost.
    """

    scene: SceneDescription = DEFAULT_SCENE
    front: str | None = None
    object_file: str | None = None
    handle_site: str | None = None
    handle_point: tuple[float, float, float] | None = None
    site_frame: bool = False
    object_joint: str | None = None
    object_pose: tuple[tuple[float, float, float], float] | None = None
    prior: str = "none"
    click_uv: tuple[float, float] | None = None
    grasp: str | None = None
    base: str = "fixed"
    tilt_flaps: bool = False
    stand_again: bool = True
    push_flaps: bool = True
    clear_of_view: bool = True
    clear_view: bool = True
    seed: int = 0
    time_limit_s: float = 30.0
    target_rad: float = float(np.deg2rad(60.0))
    target_m: float = 0.25
    target_travel_fraction: float = 0.8
    noise_angle_deg: float = 15.0
    prior_sigma: float = DEFAULT_PRIOR_SIGMA
    measurement_noise: MeasurementNoise = field(
        default_factory=lambda: MeasurementNoise(1e-3, np.deg2rad([30.0, 30.0, 5.0])))
    max_resolve_measurements: int | None = None
    encoder_noise_rad: float = 0.0
    controller: OpeningConfig = field(default_factory=OpeningConfig)
    frame_rate_hz: float = 25.0
    slip_distance_m: float = 0.01
    grasp_lost_time_s: float = 0.2

    def __post_init__(self):
        if not isinstance(self.scene, SceneDescription):
            raise InputError(f"TrialConfig.scene must be a SceneDescription, got {type(self.scene).__name__}")
        if self.object_file is not None:
            self._check_object()
        else:
            for name in ("handle_site", "handle_point", "object_joint", "object_pose"):
                if getattr(self, name) is not None:
                    raise InputError(f"TrialConfig.{name} needs object_file")
            names = self.scene.front_names()
            if not names:
                raise InputError("TrialConfig.scene has no fronts to open")
            if self.front is not None and self.front not in names:
                raise InputError(f"unknown front {self.front!r}; fronts in the scene: {', '.join(names)}")
        if self.prior not in PRIOR_SOURCES:
            raise InputError(f"unknown prior {self.prior!r}; use one of {', '.join(PRIOR_SOURCES)}")
        if self.grasp is not None and self.grasp not in GRASP_SOURCES:
            raise InputError(f"unknown grasp source {self.grasp!r}; use one of {', '.join(GRASP_SOURCES)}")
        if self.base not in BASES:
            raise InputError(f"unknown base {self.base!r}; use one of {', '.join(BASES)}")
        for name in ("tilt_flaps", "stand_again", "push_flaps", "clear_of_view"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"TrialConfig.{name} must be True or False, got {getattr(self, name)!r}")
        if not isinstance(self.clear_view, bool):
            raise InputError(f"TrialConfig.clear_view must be True or False, got {self.clear_view!r}")
        if self.click_uv is not None:
            if self.prior != "network" and self.grasp_source != "view":
                raise InputError(f"a click (TrialConfig.click_uv, --click) needs prior 'network' or grasp 'view', not "
                                 f"prior {self.prior!r} with grasp {self.grasp_source!r}")
            try:
                u, v = (float(c) for c in self.click_uv)
            except (TypeError, ValueError):
                raise InputError(f"TrialConfig.click_uv must be a pixel (u, v) of two numbers, got "
                                 f"{self.click_uv!r}") from None
            if not (np.isfinite(u) and np.isfinite(v)):
                raise InputError(f"TrialConfig.click_uv must be finite, got {self.click_uv!r}")
        for name in ("time_limit_s", "target_rad", "target_m", "frame_rate_hz", "slip_distance_m",
                     "grasp_lost_time_s", "prior_sigma"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise InputError(f"TrialConfig.{name} must be a positive number, got {value!r}")
        if self.max_resolve_measurements is not None and (
                isinstance(self.max_resolve_measurements, bool) or not isinstance(self.max_resolve_measurements, int)
                or self.max_resolve_measurements < 3):
            raise InputError(f"TrialConfig.max_resolve_measurements must be an integer >= 3 or None, got "
                             f"{self.max_resolve_measurements!r}")
        if not 0.0 < self.target_travel_fraction <= 1.0:
            raise InputError(f"TrialConfig.target_travel_fraction must be in (0, 1], got {self.target_travel_fraction!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise InputError(f"TrialConfig.seed must be an integer, got {self.seed!r}")

    def _check_object(self) -> None:
        if not isinstance(self.object_file, str) or not self.object_file:
            raise InputError(f"TrialConfig.object_file must be a path string, got {self.object_file!r}")
        if self.front is not None:
            raise InputError("TrialConfig.front must be None with object_file (the object is the front)")
        if (self.handle_site is None) == (self.handle_point is None):
            raise InputError("an object needs its handle, as a site (TrialConfig.handle_site, --handle-site NAME) or "
                             "a point (TrialConfig.handle_point, --handle-point x,y,z), one of the two")
        if self.handle_site is not None and (not isinstance(self.handle_site, str) or not self.handle_site):
            raise InputError(f"TrialConfig.handle_site must be a site name, got {self.handle_site!r}")
        if self.handle_point is not None:
            try:
                point = [float(v) for v in self.handle_point]
            except (TypeError, ValueError):
                point = []
            if len(point) != 3:
                raise InputError(f"TrialConfig.handle_point must be three numbers (x, y, z), got {self.handle_point!r}")
            for name, value in zip("xyz", point):
                check_finite("handle_point", name, value)
        if not isinstance(self.site_frame, bool):
            raise InputError(f"TrialConfig.site_frame must be True or False, got {self.site_frame!r}")
        if self.site_frame and self.handle_site is None:
            raise InputError("site_frame (--site-frame) trusts a handle site's frame; give the site (--handle-site)")
        if self.grasp == "site" and not self.site_frame:
            raise InputError("grasp 'site' grasps in the handle site's frame, which a point does not give; use grasp "
                             "'view' (the default for an object) or trust the site's frame (--site-frame)")
        if self.object_joint is not None and (not isinstance(self.object_joint, str) or not self.object_joint):
            raise InputError(f"TrialConfig.object_joint must be a joint name or None, got {self.object_joint!r}")
        if self.object_joint is None and self.site_frame and self.prior not in ("none", "network"):
            raise InputError(f"prior {self.prior!r} is drawn from the true joint; give the object's joint "
                             "(--joint NAME) or use prior 'none'")
        if self.object_pose is not None:
            try:
                (x, y, z), yaw = self.object_pose
            except (TypeError, ValueError):
                raise InputError(f"TrialConfig.object_pose must be ((x, y, z), yaw_deg), got {self.object_pose!r}") \
                    from None
            for name, value in zip(("x", "y", "z", "yaw_deg"), (x, y, z, yaw)):
                check_finite("object_pose", name, value)

    @property
    def world_scene(self) -> SceneDescription:
        """The scene the trial starts in: with a mobile base, the arm on its platform at the scene's (x, y, yaw)."""
        if self.base == "fixed":
            return self.scene
        x, y, _ = self.scene.robot_base_position_world_m
        return replace(self.scene, robot_base_position_world_m=(x, y, MOBILE_BASE.height_m), robot_platform=True)

    @property
    def grasp_source(self) -> str:
        """Where the trial grasps: ``grasp``, or by default ``view`` for an object given by a point, else ``site``."""
        if self.grasp is not None:
            return self.grasp
        return "view" if self.object_file is not None and not self.site_frame else "site"

    @property
    def frame_every(self) -> int:
        """Control cycles between two ``on_frame`` calls: ``frame_rate_hz`` in whole cycles, at least one."""
        return max(1, round(self.controller.control_rate_hz / self.frame_rate_hz))

    @property
    def object_name(self) -> str | None:
        """The object's name in the scene (its file's stem), which is also its front's name."""
        if self.object_file is None:
            return None
        return Path(self.object_file).stem.replace("/", "_") or "object"

    @property
    def front_name(self) -> str:
        if self.object_file is not None:
            return self.object_name
        return self.front if self.front is not None else self.scene.front_names()[0]
