"""Bring-your-own articulated objects: place any MJCF file's worldbody in a scene, and look names up.

Usage::

    spec = build_scene_spec(DEFAULT_SCENE)
    box = add_object_file(spec, "my_box.xml", position_world_m=(0.7, -0.4, 0.0), yaw_deg=180.0)
    model = spec.compile()
    site_id = find_site(model, "handle", box)  # the file's site "handle", now named "my_box/handle"

Everything in the file's ``<worldbody>`` (bodies, static geoms, sites, lights) and everything it refers to
(meshes, textures, materials, defaults, actuators) is attached under a frame at the given pose, with every
name prefixed by ``<name>/``. Mesh and texture files are resolved relative to the MJCF file (and its
``meshdir``/``texturedir``), as MuJoCo does when it loads the file directly.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mujoco

from screwgraph.errors import InputError

#: The robot's geoms' contype (:mod:`screwgraph.robots.iiwa14`). An object file's collision geoms follow
#: its authors' convention (the Franka kitchen's have ``contype=0, conaffinity=1``, which our robot would
#: pass through): attaching adds this bit to the conaffinity of every geom that collides with anything.
ROBOT_CONTYPE = 2
_SOLVER_OPTIONS = ("timestep", "integrator", "cone", "impratio", "solver", "iterations", "tolerance", "ls_iterations",
                   "ls_tolerance", "noslip_iterations", "noslip_tolerance", "jacobian")


@dataclass(frozen=True)
class PlacedObject:
    """An object file attached to a scene spec: its name prefix and the names it brought (unprefixed)."""

    name: str
    source: str
    site_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    body_names: tuple[str, ...]

    @property
    def prefix(self) -> str:
        return f"{self.name}/"


def load_object_spec(path: str | Path) -> mujoco.MjSpec:
    """Parse an MJCF or URDF file (MuJoCo reads both; a URDF's root link is fixed to the world, its meshes are
    found beside the file) and check that it compiles on its own (so missing meshes are reported here)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("object file not found", source=str(path))
    try:
        spec = mujoco.MjSpec.from_file(str(path))
        spec.copy().compile()
    except ValueError as error:
        kind = "URDF" if path.suffix.lower() == ".urdf" else "MJCF"
        raise InputError(f"not a valid {kind} model: {_first_line(error)}", source=str(path)) from None
    return spec


def add_object_file(spec: mujoco.MjSpec, path: str | Path, position_world_m=(0.0, 0.0, 0.0),
                    yaw_deg: float = 0.0, name: str | None = None,
                    edit: Callable[[mujoco.MjSpec], None] | None = None) -> PlacedObject:
    """Attach the worldbody of the MJCF file ``path`` to ``spec`` at the given pose; names get ``name/``.

    Every geom of the file that collides with anything also collides with the robot (:data:`ROBOT_CONTYPE`).
    ``name`` defaults to the file's stem; ``edit(child_spec)``, if given, changes the file's spec before it is
    attached (e.g. :func:`~screwgraph.world.handle_point.add_handle_site`). The file's own floor (a plane on its world body) is left out: the
    scene has its floor, and the object may be lifted. Raises InputError for a missing or malformed file.
    """
    child = load_object_spec(path)
    for geom in list(child.worldbody.geoms):
        if geom.type == mujoco.mjtGeom.mjGEOM_PLANE:
            child.delete(geom)
    for geom in child.geoms:
        if geom.contype or geom.conaffinity:  # a geom meant to touch things touches our robot too
            geom.conaffinity |= ROBOT_CONTYPE
    if edit is not None:
        edit(child)
    # Attaching keeps the scene's solver options and warns about each of the file's that differs (Meta-World's
    # scenes set their own): the file's are the scene's from the start, so it need not.
    for option in _SOLVER_OPTIONS:
        setattr(child.option, option, getattr(spec.option, option))
    name = Path(path).stem if name is None else name
    placed = PlacedObject(name=name, source=str(path),
                          site_names=tuple(s.name for s in child.sites if s.name),
                          joint_names=tuple(j.name for j in child.joints if j.name),
                          body_names=tuple(b.name for b in child.bodies if b.name and b.name != "world"))
    yaw = math.radians(yaw_deg)
    frame = spec.worldbody.add_frame(pos=[float(v) for v in position_world_m],
                                     quat=[math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    try:
        spec.attach(child, prefix=placed.prefix, frame=frame)
    except ValueError as error:
        raise InputError(f"cannot add the object as {name!r}: {_first_line(error)}", source=str(path)) from None
    return placed


def find_site(model: mujoco.MjModel, name: str, obj: PlacedObject | None = None) -> int:
    """Id of site ``name`` (looked up as ``<obj.name>/name`` first when ``obj`` is given)."""
    return _find(model, mujoco.mjtObj.mjOBJ_SITE, "site", name, obj, model.nsite, obj and obj.site_names)


def find_joint(model: mujoco.MjModel, name: str, obj: PlacedObject | None = None) -> int:
    """Id of joint ``name`` (looked up as ``<obj.name>/name`` first when ``obj`` is given)."""
    return _find(model, mujoco.mjtObj.mjOBJ_JOINT, "joint", name, obj, model.njnt, obj and obj.joint_names)


def _find(model, obj_type, word, name, obj, count, names_in_file) -> int:
    candidates = [obj.prefix + name, name] if obj is not None else [name]
    for candidate in candidates:
        found = mujoco.mj_name2id(model, obj_type, candidate)
        if found >= 0:
            return found
    if obj is not None:
        listing = ", ".join(names_in_file) or "(none)"
        raise InputError(f"unknown {word} {name!r}; {word}s in the file: {listing}", source=obj.source)
    all_names = [mujoco.mj_id2name(model, obj_type, i) for i in range(count)]
    listing = ", ".join(n for n in all_names if n) or "(none)"
    raise InputError(f"unknown {word} {name!r}; {word}s in the model: {listing}")


def _first_line(error: Exception) -> str:
    return " ".join(str(error).split("\n")[:2]).strip()
