"""Helpers for tests that look through the simulated scene camera."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from screwgraph.robot_interface import RGBDFrame
from screwgraph.robots.iiwa14 import ARM_JOINT_NAMES
from screwgraph.world.sim_world import SimWorld


def capture_with_arm_at(world: SimWorld, q: np.ndarray) -> RGBDFrame:
    """The scene camera's frame with the arm put (not moved) at ``q``; skips the test without OpenGL."""
    addresses = [world.model.jnt_qposadr[world.model.joint(f"robot/{n}").id] for n in ARM_JOINT_NAMES]
    world.data.qpos[addresses] = q
    mujoco.mj_forward(world.model, world.data)
    try:
        return world.camera.capture()
    except Exception as error:  # no OpenGL on this machine
        pytest.skip(f"offscreen rendering unavailable: {error}")
