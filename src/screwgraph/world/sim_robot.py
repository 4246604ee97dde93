"""The simulated iiwa: a joint impedance controller with gravity compensation on a MuJoCo model.

:class:`SimRobot` implements :class:`screwgraph.robot_interface.RobotInterface` on any ``MjModel`` that
contains the robot of :mod:`screwgraph.robots.iiwa14`, attached with a name prefix or not. Like the
iiwa's joint impedance mode it commands, on every physics step,

    tau = K (q_d - q) - D qdot + b(q, qdot),     D_i = 2 zeta sqrt(K_i M_ii(q)),

clipped to the datasheet torque limits, where ``b`` is MuJoCo's ``qfrc_bias`` (gravity, Coriolis and
centrifugal terms) of the arm dofs and ``M_ii`` the diagonal of the joint-space inertia matrix. The law is
evaluated between ``mj_step1`` and ``mj_step2``, so ``b`` and ``M`` belong to the very state that is then
integrated: with ``K = 0`` the arm floats exactly where it is. A grasped object's weight is not
compensated, as on the real robot without a load model.

``step`` advances the whole model (door, handles and all), so a scene has exactly one ``SimRobot`` and
nothing else calls ``mj_step`` on the same data.
"""

from __future__ import annotations

import mujoco
import numpy as np

from screwgraph.errors import InputError, ScrewgraphError
from screwgraph.robot_interface import JointLimits
from screwgraph.robots.iiwa14 import (
    ARM_JOINT_NAMES,
    FINGER_JOINT_NAMES,
    GRASP_SITE,
    GRIPPER_ACTUATOR,
    GRIPPER_SPEED_M_S,
    GRIPPER_STROKE_M,
    JOINT_LIMITS,
)

# KUKA's joint impedance examples use a few hundred to a thousand N m/rad; the wrist is softer because its
# links are light and its motors weak (40 N m).
DEFAULT_STIFFNESS_NM_RAD = np.array([1000.0, 1000.0, 800.0, 800.0, 500.0, 300.0, 200.0])
DEFAULT_DAMPING_RATIO = 0.7
# The ranges KUKA Sunrise.OS accepts in joint impedance mode. 5000 N m/rad is also about the stability limit
# of the explicit spring on the wrist at a 2 ms step: K < (0.5 / timestep)^2 M_77 with M_77 ~ 0.1 kg m^2
# (measured: 5000 converges, 10000 oscillates).
MAX_STIFFNESS_NM_RAD = 5000.0
DAMPING_RATIO_RANGE = (0.1, 1.0)


def _as_joint_vector(values: np.ndarray, what: str) -> np.ndarray:
    """Check that ``values`` holds 7 finite numbers and return it as a float array."""
    array = np.asarray(values, dtype=float)
    if array.shape != (len(ARM_JOINT_NAMES),) or not np.all(np.isfinite(array)):
        raise InputError(f"{what} must be 7 finite numbers, got {values!r}")
    return array


def _contiguous(indices: np.ndarray) -> slice | np.ndarray:
    """A slice when the indices are consecutive (indexing with it is several times cheaper)."""
    if np.all(np.diff(indices) == 1):
        return slice(int(indices[0]), int(indices[-1]) + 1)
    return indices


class SimRobot:
    """The iiwa with its gripper in a MuJoCo simulation, driven through joint impedance control.

    Args:
        model, data: a compiled model containing the robot, and its data (which this object steps).
        prefix: the name prefix the robot was attached with (``""`` for the standalone model).
        stiffness_nm_rad: initial impedance stiffness per joint, N m/rad (default
            ``DEFAULT_STIFFNESS_NM_RAD``).
        damping_ratio: the damping ratio zeta of every joint's spring-damper.
        encoder_noise_rad: standard deviation of Gaussian noise on ``joint_positions()``, rad.
        rng: the generator for the encoder noise; required when ``encoder_noise_rad > 0``.

    The set point starts at the current joint angles, so the arm holds still until commanded.
    """

    joint_names: tuple[str, ...] = ARM_JOINT_NAMES
    limits: JointLimits = JOINT_LIMITS

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        prefix: str = "",
        *,
        stiffness_nm_rad: np.ndarray | None = None,
        damping_ratio: float = DEFAULT_DAMPING_RATIO,
        encoder_noise_rad: float = 0.0,
        rng: np.random.Generator | None = None,
    ):
        low, high = DAMPING_RATIO_RANGE
        if not low <= damping_ratio <= high:
            raise InputError(f"damping_ratio must be in [{low}, {high}] as on the iiwa, got {damping_ratio!r}")
        if not (np.isfinite(encoder_noise_rad) and encoder_noise_rad >= 0.0):
            raise InputError(f"encoder_noise_rad must be finite and >= 0, got {encoder_noise_rad!r}")
        if encoder_noise_rad > 0.0 and rng is None:
            raise InputError("encoder_noise_rad > 0 needs rng, a numpy.random.Generator")
        self.model, self.data, self.prefix = model, data, prefix
        self._damping_ratio = float(damping_ratio)
        self._noise_rad, self._rng = float(encoder_noise_rad), rng
        self._lookup_indices(prefix)
        self.set_stiffness(DEFAULT_STIFFNESS_NM_RAD if stiffness_nm_rad is None else stiffness_nm_rad)
        self._q_desired = data.qpos[self._qadr].copy()
        self._tau_max = JOINT_LIMITS.torque_nm.copy()
        # The pads' width reference, walked towards the commanded width at GRIPPER_SPEED_M_S; it starts at the
        # pads' width, so they hold still until commanded.
        self._gripper_ref = self._gripper_goal = min(self.gripper_width_m(), GRIPPER_STROKE_M)

    def _lookup_indices(self, prefix: str) -> None:
        """Find the robot's joints, actuators and site in the model by name."""
        m = self.model
        try:
            joints = [m.joint(prefix + name).id for name in ARM_JOINT_NAMES]
            fingers = [m.joint(prefix + name).id for name in FINGER_JOINT_NAMES]
            actuators = [m.actuator(prefix + name).id for name in ARM_JOINT_NAMES]
            self._gripper_act = m.actuator(prefix + GRIPPER_ACTUATOR).id
            self._grasp_site = m.site(prefix + GRASP_SITE).id
        except KeyError as error:
            raise InputError(f"the model has no iiwa with name prefix {prefix!r}: {error}") from error
        self._qadr = _contiguous(m.jnt_qposadr[joints])
        dofs = m.jnt_dofadr[joints]
        self._dofs = _contiguous(dofs)
        self._acts = _contiguous(np.array(actuators))
        self._finger_qadr = m.jnt_qposadr[fingers]
        # MuJoCo 4 (checked with 4.0.1) stores M in CSR form, lower triangle, each row ending with its
        # diagonal element; reading those entries is much cheaper than mj_fullM on every step.
        self._m_diag_adr = m.M_rowadr[dofs] + m.M_rownnz[dofs] - 1
        if not np.array_equal(m.M_colind[self._m_diag_adr], dofs):
            raise ScrewgraphError("unexpected sparse inertia layout: this MuJoCo version is not supported")

    # --- RobotInterface ---------------------------------------------------------------------------

    def joint_positions(self) -> np.ndarray:
        """Measured joint angles, rad, shape (7,): the simulator's, plus encoder noise if configured."""
        q = self.data.qpos[self._qadr].copy()
        if self._noise_rad > 0.0:
            q += self._rng.normal(0.0, self._noise_rad, q.shape)
        return q

    def joint_velocities(self) -> np.ndarray:
        """Measured joint velocities, rad/s, shape (7,)."""
        return self.data.qvel[self._dofs].copy()

    def command_joint_positions(self, q_desired_rad: np.ndarray) -> None:
        """Set the impedance set point, rad; it must lie inside the joint ranges (the iiwa refuses otherwise)."""
        q = _as_joint_vector(q_desired_rad, "q_desired_rad")
        outside = (q < JOINT_LIMITS.lower_rad) | (q > JOINT_LIMITS.upper_rad)
        if np.any(outside):
            raise InputError(f"set point outside the joint ranges at joints {np.flatnonzero(outside) + 1}: {q}")
        self._q_desired = q

    def set_stiffness(self, stiffness_nm_rad: np.ndarray) -> None:
        """Set the per-joint stiffness, N m/rad, in [0, MAX_STIFFNESS_NM_RAD]; the damping follows from it."""
        k = _as_joint_vector(stiffness_nm_rad, "stiffness_nm_rad")
        if np.any(k < 0.0) or np.any(k > MAX_STIFFNESS_NM_RAD):
            raise InputError(f"stiffness_nm_rad must be in [0, {MAX_STIFFNESS_NM_RAD}] N m/rad, got {k}")
        self._stiffness = k
        self._two_zeta_sqrt_k = 2.0 * self._damping_ratio * np.sqrt(k)

    def set_gripper(self, closed: bool, open_width_m: float | None = None) -> None:
        """Close the gripper (squeeze with the full grip force) or open it: to the full stroke, or to
        ``open_width_m`` (m, in (0, stroke]). The pads move at most ``GRIPPER_SPEED_M_S`` (the 2F-85's
        150 mm/s): from the full stroke onto a 2 cm bar in 0.43 s, the full force 0.1 s later."""
        if open_width_m is not None:
            try:
                width = float(open_width_m)
            except (TypeError, ValueError):
                width = float("nan")
            if not (0.0 < width <= GRIPPER_STROKE_M):
                raise InputError(f"open_width_m must be in (0, {GRIPPER_STROKE_M}] m (the stroke), got {open_width_m!r}")
        else:
            width = GRIPPER_STROKE_M
        self._gripper_goal = 0.0 if closed else width

    def gripper_width_m(self) -> float:
        """Distance between the inner faces of the finger pads, m."""
        return float(self.data.qpos[self._finger_qadr].sum())

    def step(self, dt_s: float) -> None:
        """Advance the simulation by ``dt_s`` s, a whole number of physics steps, with the torque law
        recomputed every step."""
        h = self.model.opt.timestep
        n_steps = round(dt_s / h) if np.isfinite(dt_s) else 0
        if n_steps < 1 or abs(n_steps * h - dt_s) > 1e-6 * h:
            raise InputError(f"dt_s must be a positive multiple of the {h} s physics step, got {dt_s!r}")
        m, d = self.model, self.data
        stride = GRIPPER_SPEED_M_S * h
        for _ in range(n_steps):
            mujoco.mj_step1(m, d)
            d.ctrl[self._acts] = self._torque()
            self._gripper_ref += min(max(self._gripper_goal - self._gripper_ref, -stride), stride)
            d.ctrl[self._gripper_act] = self._gripper_ref
            mujoco.mj_step2(m, d)
        # mj_step2 leaves body and site poses at the pre-step state; bring them up to date for cameras
        # and ground-truth queries (a few microseconds, unlike a full mj_forward).
        mujoco.mj_kinematics(m, d)

    def time_s(self) -> float:
        """Simulation time, s."""
        return float(self.data.time)

    # --- extras -------------------------------------------------------------------------------------

    @property
    def stiffness_nm_rad(self) -> np.ndarray:
        """The current impedance stiffness, N m/rad."""
        return self._stiffness.copy()

    @property
    def q_desired_rad(self) -> np.ndarray:
        """The current impedance set point, rad."""
        return self._q_desired.copy()

    def _torque(self) -> np.ndarray:
        """The impedance torque, N m, for the state after ``mj_step1`` (its bias forces and inertia)."""
        d = self.data
        q, qdot = d.qpos[self._qadr], d.qvel[self._dofs]
        damping = self._two_zeta_sqrt_k * np.sqrt(d.M[self._m_diag_adr])
        tau = self._stiffness * (self._q_desired - q) - damping * qdot + d.qfrc_bias[self._dofs]
        return np.clip(tau, -self._tau_max, self._tau_max)

    def tcp_pose_sim(self) -> np.ndarray:
        """T_world_grasp, 4x4, of the simulator's ``grasp`` site: ground truth, for tests only.

        Current after ``step`` (which ends with ``mj_kinematics``) or ``mj_forward``; a controller must
        compute its own forward kinematics from ``joint_positions()``.
        """
        T_world_grasp = np.eye(4)
        T_world_grasp[:3, :3] = self.data.site_xmat[self._grasp_site].reshape(3, 3)
        T_world_grasp[:3, 3] = self.data.site_xpos[self._grasp_site]
        return T_world_grasp
