"""The scene of one trial, built from its :class:`~screwgraph.trials.trial_config.TrialConfig`.

:func:`trial_scene` gives the scene, the object fronts to hand to
:class:`~screwgraph.world.sim_world.SimWorld` and the object's placement: without ``object_file`` the
config's scene as it is; with one, the file's worldbody replaces the scene's cabinets and objects (with the
handle located from its point, :func:`~screwgraph.world.handle_point.locate_handle`, unless the config
trusts the site's frame), at
``object_pose`` or, without one, where :func:`~screwgraph.world.object_placement.place_object_in_reach` puts
its handle in comfortable reach.
"""

from __future__ import annotations

from dataclasses import replace

from screwgraph.trials.trial_config import TrialConfig
from screwgraph.world.front_lookup import ObjectFront
from screwgraph.world.handle_point import HANDLE_SITE, locate_handle
from screwgraph.world.object_placement import place_object_in_reach
from screwgraph.world.scene import ObjectPlacement, SceneDescription, T_world_base_of


def trial_scene(config: TrialConfig) -> tuple[SceneDescription, tuple[ObjectFront, ...], ObjectPlacement | None]:
    """The trial's scene, the object fronts to hand to SimWorld, and the object's placement (or None).

    Raises InputError for a missing or malformed object file or an unknown handle site.
    """
    if config.object_file is None:
        return config.world_scene, (), None
    name = config.object_name
    if config.site_frame:  # the file's site, frame and all
        handle, site, joint = None, config.handle_site, config.object_joint
    else:  # only a point: the part, its joint and the handle's frame are found from the geometry there
        handle = locate_handle(config.object_file, point=config.handle_point,
                               site=None if config.handle_point is not None else config.handle_site)
        site, joint = HANDLE_SITE, config.object_joint or handle.joint_name
    if config.object_pose is None:
        placement = place_object_in_reach(config.object_file, site, name, T_world_base_of(config.world_scene), handle)
    else:
        (x, y, z), yaw = config.object_pose
        placement = ObjectPlacement(config.object_file, name, (float(x), float(y), float(z)), float(yaw), handle)
    scene = replace(config.world_scene, cabinets=(), objects=(placement,))
    return scene, (ObjectFront(name, site, joint),), placement
