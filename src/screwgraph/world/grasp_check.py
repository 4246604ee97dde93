"""What the simulator says about a grasp: the TCP-to-handle distance and which finger pads touch the handle.

Ground truth for detecting a slipping or lost grasp while scoring a trial, never for a controller's
feedback. The handle is the set of geoms a front's grasp must hold
(:attr:`~screwgraph.world.front_lookup.ModelFront.grasp_geoms`); the pads are the geoms named
:data:`PAD_GEOMS` in the gripper of :mod:`screwgraph.robots.iiwa14`, under the scene's robot prefix.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from screwgraph.world.scene import ROBOT_PREFIX

PAD_GEOMS = ("pad_left", "pad_right")


@dataclass(frozen=True)
class GraspCheck:
    """What the simulator says about the grasp of one handle."""

    tcp_to_handle_m: float  # distance between the TCP site and the handle site
    pads_touching: tuple[bool, bool]  # (left, right) pad in contact with the handle

    @property
    def both_pads_touching(self) -> bool:
        return all(self.pads_touching)


def pad_geom_ids(model: mujoco.MjModel) -> tuple[int, ...]:
    """Ids of the (left, right) finger pads of the scene's robot."""
    return tuple(model.geom(ROBOT_PREFIX + name).id for name in PAD_GEOMS)


def check_grasp(data: mujoco.MjData, pad_geoms: tuple[int, ...], handle_geoms: tuple[int, ...],
                p_world_tcp: np.ndarray, p_world_handle: np.ndarray) -> GraspCheck:
    """The TCP-to-handle distance and, from the simulator's contacts, which pads touch a handle geom."""
    touching = [False, False]
    for geom1, geom2 in data.contact.geom[:data.ncon]:
        for handle, other in ((geom1, geom2), (geom2, geom1)):
            if handle in handle_geoms:
                for k, pad in enumerate(pad_geoms):
                    touching[k] |= bool(other == pad)
    distance = float(np.linalg.norm(p_world_tcp - p_world_handle))
    return GraspCheck(distance, (touching[0], touching[1]))
