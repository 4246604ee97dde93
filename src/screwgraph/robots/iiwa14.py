"""MJCF of a KUKA LBR iiwa 14 R820 with a parallel-jaw gripper, generated in code (no downloaded assets).

The robot of Buchanan et al. (ICRA 2024) is an iiwa 14 in joint impedance mode; this module writes its
kinematics, limits and approximate inertias as an MJCF string and returns it as an ``mujoco.MjSpec``,
so the scene builder can attach it anywhere. All body frames are parallel to the base frame at
``q = 0`` (the arm points straight up), so each link offset is one number along z.

Where the numbers come from:

    ====================  ==========================================================  ====================
    quantity              value                                                      source
    ====================  ==========================================================  ====================
    link offsets (m)      base-J2 0.36 (0.1575+0.2025), J2-J4 0.42 (0.2045+0.2155),  KUKA LBR iiwa 14 R820
                          J4-J6 0.40 (0.1845+0.2155), J6-flange 0.126 (0.081+0.045)  datasheet; split as in
                                                                                     Drake iiwa14 URDF
    joint axes            z, y, z, -y, z, y, z (in the base frame at q = 0)           Drake iiwa14 URDF
    joint range (deg)     +-170, +-120, +-170, +-120, +-170, +-120, +-175             datasheet
    max speed (deg/s)     85, 85, 100, 75, 130, 135, 135                              datasheet
    max torque (N m)      320, 320, 176, 176, 110, 40, 40                             datasheet
    link masses (kg)      base 5, links 5.76, 6.35, 3.5, 3.5, 3.5, 1.8, 1.2           Drake iiwa14 URDF (via
                          (total 30.6 kg; datasheet weight approx. 29.5 kg)          mujoco_menagerie)
    link COM, inertia     Drake values rotated into the base-parallel frames here     Drake iiwa14 URDF
    joint damping         0.5 N m s/rad (small viscous friction)                     assumption
    joint armature        0.1 kg m^2 (order of a motor rotor seen through a harmonic  assumption; it keeps
                          drive); keeps the light wrist stable at a 2 ms step         the wrist stable
    gripper               stroke 0-85 mm, grip force limit 140 N, mass 0.9 kg         Robotiq 2F-85 spec
                          (20-235 N), simplified to two sliding pads
    gripper speed         150 mm/s, the pads' reference never faster (the servo       Robotiq 2F-85 spec
                          alone closed 85 mm in 20 ms)                               (20-150 mm/s)
    ====================  ==========================================================  ====================

TCP convention: the site ``grasp`` lies midway between the finger pads, at the centre of their length
(``GRASP_OFFSET_M`` = 0.1175 m beyond the flange). Its z axis is the approach direction (out of the
gripper, the flange z axis), its y axis the closing direction (the left finger sits at +y) and
x = y cross z. At q = 0 every robot frame, the TCP included, is parallel to the world frame. The site
``flange`` is the tool flange (the gripper's mounting face).

Collision filtering: robot geoms have ``contype=2, conaffinity=1``, so they never collide with each
other but do collide with anything at MuJoCo's default ``contype=conaffinity=1`` (doors, handles).

Attaching into a scene (checked with mujoco 4.0.1). The actuators, the tendon and the equality that refer
to the attached bodies come along, every name prefixed. The child's ``<option>`` does not: the parent's
values are kept, and compiling warns ("Attach conflict ... keeping parent value") for every option that
differs, so call :func:`apply_sim_options` on the scene first. Attaching moves the body out of the child
spec (``child.body("iiwa_base")`` is ``None`` afterwards), so build a fresh ``iiwa_spec()`` each time::

    scene = mujoco.MjSpec()
    apply_sim_options(scene)
    frame = scene.worldbody.add_frame(pos=[0.0, 0.0, 0.0])
    frame.attach_body(iiwa_spec().body("iiwa_base"), "iiwa/", "")
    model = scene.compile()  # joints "iiwa/joint1".., site "iiwa/grasp", actuator "iiwa/gripper"

``scene.attach(iiwa_spec(), prefix="iiwa/", frame=frame)`` gives the same result.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from screwgraph.robot_interface import JointLimits

ARM_JOINT_NAMES: tuple[str, ...] = tuple(f"joint{i}" for i in range(1, 8))
GRASP_SITE = "grasp"
FLANGE_SITE = "flange"
BASE_BODY = "iiwa_base"
GRIPPER_ACTUATOR = "gripper"
FINGER_JOINT_NAMES: tuple[str, str] = ("finger_left", "finger_right")

_RANGE_DEG = (170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0)
_VELOCITY_DEG_S = (85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0)
_TORQUE_NM = (320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0)

JOINT_LIMITS = JointLimits(
    lower_rad=-np.deg2rad(_RANGE_DEG),
    upper_rad=np.deg2rad(_RANGE_DEG),
    velocity_rad_s=np.deg2rad(_VELOCITY_DEG_S),
    torque_nm=np.array(_TORQUE_NM),
)

# Upper arm almost vertical, forearm horizontal, wrist bent back to level: the TCP is 0.60 m in front of
# the base at 0.75 m height with the approach axis along +x world and the fingers closing along world y
# (around a vertical handle). Every joint is at least 19 deg inside its range.
_HOME_Q2, _HOME_Q4 = -0.1, -1.75
HOME_Q_RAD = np.array([0.0, _HOME_Q2, 0.0, _HOME_Q4, 0.0, math.pi / 2 - _HOME_Q2 + _HOME_Q4, 0.0])

FLANGE_OFFSET_M = 0.045  # J7 to flange, Drake iiwa14 URDF
GRIPPER_STROKE_M = 0.085
GRIP_FORCE_N = 140.0
#: The fastest the pads open or close (m/s, of the width): the Robotiq 2F-85's top speed.
GRIPPER_SPEED_M_S = 0.15
_FINGER_BASE_M = 0.09  # flange to the root of the finger pads (housing length)
PAD_HALF_SIZE_M = (0.011, 0.005, 0.0275)  # pad half-sizes x (width), y (thickness), z (length), m
HOUSING_HALF_SIZE_M = (0.03, 0.055, _FINGER_BASE_M / 2)  # the housing box between flange and pads, m
GRASP_OFFSET_M = _FINGER_BASE_M + PAD_HALF_SIZE_M[2]  # flange to TCP: the pads' root plus half their length

# name, offset from the parent joint along z (m), joint axis, mass (kg), COM (m), diag inertia (kg m^2),
# capsule radius (m); the capsule runs from this joint to the next.
_LINKS = (
    ("link1", 0.1575, "0 0 1", 5.76, "0 -0.03 0.12", "0.0333 0.033 0.0123", 0.07),
    ("link2", 0.2025, "0 1 0", 6.35, "-0.0003 0.042 0.059", "0.0305 0.011 0.0304", 0.07),
    ("link3", 0.2045, "0 0 1", 3.5, "0 0.03 0.13", "0.025 0.0238 0.0076", 0.065),
    ("link4", 0.2155, "0 -1 0", 3.5, "0 -0.034 0.067", "0.017 0.006 0.0164", 0.065),
    ("link5", 0.1845, "0 0 1", 3.5, "-0.0001 -0.021 0.076", "0.01 0.0087 0.00449", 0.06),
    ("link6", 0.2155, "0 1 0", 1.8, "0 0.0004 0.0006", "0.0049 0.0036 0.0047", 0.06),
    ("link7", 0.081, "0 0 1", 1.2, "0 0 0.02", "0.001 0.001 0.001", 0.045),
)
_ROBOT_GEOM = 'contype="2" conaffinity="1"'
_ORANGE, _GREY = "1 0.42 0.04 1", "0.6 0.6 0.6 1"


def _link_xml(index: int, inner: str) -> str:
    """One arm link: body, joint, inertial and a capsule up to the next joint, wrapping ``inner``."""
    name, offset, axis, mass, com, inertia, radius = _LINKS[index]
    length = _LINKS[index + 1][1] if index + 1 < len(_LINKS) else FLANGE_OFFSET_M
    half_range = math.radians(_RANGE_DEG[index])
    rgba = _ORANGE if index % 2 else _GREY
    return f"""
<body name="{name}" pos="0 0 {offset}">
  <inertial mass="{mass}" pos="{com}" diaginertia="{inertia}"/>
  <joint name="{ARM_JOINT_NAMES[index]}" type="hinge" axis="{axis}" range="{-half_range} {half_range}"
         damping="0.5" armature="0.1"/>
  <geom name="{name}_geom" type="capsule" fromto="0 0 0 0 0 {length}" size="{radius}" rgba="{rgba}"
        {_ROBOT_GEOM}/>
  {inner}
</body>"""


def _finger_xml(side: str, sign: int) -> str:
    """A sliding finger pad; its joint coordinate is the distance of its inner face from the TCP plane."""
    px, py, pz = PAD_HALF_SIZE_M
    return f"""
<body name="finger_{side}" pos="0 0 {_FINGER_BASE_M}">
  <inertial mass="0.1" pos="0 {sign * py} {pz}" diaginertia="3e-5 3e-5 1e-5"/>
  <joint name="finger_{side}" type="slide" axis="0 {sign} 0" range="0 {GRIPPER_STROKE_M / 2}"
         damping="2" armature="0.05"/>
  <geom name="pad_{side}" type="box" size="{px} {py} {pz}" pos="0 {sign * py} {pz}" rgba="0.15 0.15 0.15 1"
        friction="1.5 0.02 0.0001" condim="4" solref="0.004 1" solimp="0.95 0.99 0.001" solmix="100" {_ROBOT_GEOM}/>
</body>"""


def _gripper_xml() -> str:
    """The gripper housing on the flange with two pads, the TCP site and the flange site."""
    return f"""
<site name="{FLANGE_SITE}" pos="0 0 {FLANGE_OFFSET_M}" size="0.005" rgba="0 0 1 1" group="4"/>
<body name="gripper" pos="0 0 {FLANGE_OFFSET_M}">
  <inertial mass="0.7" pos="0 0 0.045" diaginertia="0.0012 0.0010 0.0006"/>
  <geom name="gripper_housing" type="box" size="{" ".join(str(v) for v in HOUSING_HALF_SIZE_M)}" pos="0 0 {_FINGER_BASE_M / 2}"
        rgba="0.2 0.2 0.2 1" {_ROBOT_GEOM}/>
  {_finger_xml("left", 1)}
  {_finger_xml("right", -1)}
  <site name="{GRASP_SITE}" pos="0 0 {GRASP_OFFSET_M}" size="0.004" rgba="1 0 0 1" group="4"/>
</body>"""


def iiwa_xml() -> str:
    """The standalone MJCF: one top-level body ``iiwa_base`` at the origin, arm, gripper, actuators."""
    inner = _gripper_xml()
    for index in reversed(range(len(_LINKS))):
        inner = _link_xml(index, inner)
    motors = "\n".join(
        f'<motor name="{j}" joint="{j}" ctrlrange="{-t} {t}" forcerange="{-t} {t}"/>'
        for j, t in zip(ARM_JOINT_NAMES, _TORQUE_NM)
    )
    # The tendon's length is the opening width; the equality keeps the fingers symmetric about the TCP.
    # A stiff position servo saturating at GRIP_FORCE_N squeezes anything 1-8 cm wide with the full force.
    return f"""
<mujoco model="iiwa14_parallel_gripper">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10" noslip_iterations="5"/>
  <worldbody>
    <body name="{BASE_BODY}" pos="0 0 0">
      <inertial mass="5" pos="-0.1 0 0.07" diaginertia="0.05 0.06 0.03"/>
      <geom name="base_geom" type="cylinder" size="0.11 0.075" pos="0 0 0.075" rgba="{_GREY}" {_ROBOT_GEOM}/>
      {inner}
    </body>
  </worldbody>
  <tendon>
    <fixed name="gripper_width">
      <joint joint="finger_left" coef="1"/>
      <joint joint="finger_right" coef="1"/>
    </fixed>
  </tendon>
  <equality>
    <joint name="finger_coupling" joint1="finger_right" joint2="finger_left" polycoef="0 1 0 0 0"/>
  </equality>
  <actuator>
    {motors}
    <position name="{GRIPPER_ACTUATOR}" tendon="gripper_width" kp="10000" dampratio="1"
              ctrlrange="0 {GRIPPER_STROKE_M}" forcerange="{-GRIP_FORCE_N} {GRIP_FORCE_N}"/>
  </actuator>
</mujoco>"""


def iiwa_spec() -> mujoco.MjSpec:
    """A fresh spec of the robot (see the module docstring for attaching it into a scene)."""
    return mujoco.MjSpec.from_string(iiwa_xml())


def apply_sim_options(spec: mujoco.MjSpec) -> None:
    """Set the solver options the robot was tuned for on a scene spec.

    A 2 ms step with ``implicitfast`` keeps the stiff wrist and gripper servo stable. MuJoCo's soft
    friction lets a grasped handle creep between the pads at a speed proportional to the load (0.26 mm/s
    under a 20 N pull with elliptic cones and ``impratio=10``); five noslip iterations remove the creep
    (under 0.01 mm in 3 s) for about 10% more time per step.
    """
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.option.noslip_iterations = 5
