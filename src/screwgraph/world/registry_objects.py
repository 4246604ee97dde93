"""Articulated objects shipped in other projects' PyPI packages, opened as their files are (docs/objects.md).

Usage::

    for obj in available_registry_objects():
        path = obj.file(Path("results/wrappers"))   # the file, or the few lines a user writes around it
        TrialConfig(object_file=path, **obj.handle)

The models are read from the installed packages (never copied into this project): the Franka kitchen of
``gymnasium-robotics`` (microwave, hinged cabinet with two doors, sliding cabinet), ``metaworld``
(drawer, sliding window: whole scenes with a table and a floor) and ``robosuite`` (a door with a lever
handle). They need only the packages' files: ``pip install --no-deps gymnasium-robotics metaworld
robosuite`` is enough, and nothing of theirs is imported (the package is found with
``importlib.util.find_spec``, which runs none of its code).

The kitchen's objects are MuJoCo include files, and robosuite's door is written to be included in a model
that reads angles in radians, so :meth:`RegistryObject.file` writes the wrapper a user would (a compiler
line and the includes) into a folder of the caller's; nothing in the files is edited.
"""

from __future__ import annotations

import importlib.util
import os
from dataclasses import dataclass
from pathlib import Path

from screwgraph.errors import InputError


@dataclass(frozen=True)
class RegistryObject:
    """One object of a package: where its file is, the point on its handle, and its joint (as named there)."""

    project: str  # the importable package name (its PyPI name with '-' for '_')
    name: str
    relative: str  # the file, or for a wrapper the folder, inside the package
    handle: dict  # TrialConfig keywords: handle_site=... or handle_point=(x, y, z)
    joint: str
    joint_type: str  # 'revolute' or 'prismatic'
    wrapper: str | None = None  # 'kitchen' or 'radian'

    @property
    def id(self) -> str:
        return f"{self.project}:{self.name}" + (f":{self.handle['handle_site']}" if "handle_site" in self.handle
                                                  else "")

    @property
    def installed(self) -> bool:
        return package_folder(self.project) is not None

    def file(self, folder: Path) -> str:
        """The object's file, or its wrapper written into ``folder``; InputError if the package is missing."""
        root = package_folder(self.project)
        if root is None:
            raise InputError(f"the {self.project.replace('_', '-')!r} package is not installed (pip install "
                             f"--no-deps {self.project.replace('_', '-')})")
        root = root / self.relative
        if self.wrapper is None:
            return str(root)
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{self.project}_{self.name}.xml"
        if self.wrapper == "kitchen":
            # As the kitchen's own scene (kitchen_env_model.xml) includes them, with its mesh and texture folders.
            items = root / "kitchen_assets" / "item_assets"
            text = (f"""<mujoco model="{self.name}">
  <compiler meshdir="{root / 'franka_assets' / 'meshes'}" texturedir="{root / 'kitchen_assets' / 'textures'}"/>
  <include file="{items / (self.name + '_asset.xml')}"/>
  <worldbody><include file="{items / (self.name + '_chain.xml')}"/></worldbody>
</mujoco>
""")
        else:  # robosuite's files are included into a model with angle="radian"; its textures are ../textures
            text = (f"""<mujoco model="{self.name}">
  <compiler angle="radian" texturedir="{root.parent}/"/>
  <include file="{root}"/>
</mujoco>
""")
        # Written once, whole (several trials may want the same wrapper at the same time).
        if not path.is_file() or path.read_text() != text:
            temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            temporary.write_text(text)
            os.replace(temporary, path)
        return str(path)


_KITCHEN = "envs/assets/kitchen_franka"
REGISTRY_OBJECTS = (
    RegistryObject("gymnasium_robotics", "microwave", _KITCHEN, {"handle_site": "microhandle_site"}, "microwave",
                   "revolute", "kitchen"),
    RegistryObject("gymnasium_robotics", "hingecabinet", _KITCHEN, {"handle_site": "hinge_site1"},
                   "left_hinge_cabinet", "revolute", "kitchen"),
    RegistryObject("gymnasium_robotics", "hingecabinet", _KITCHEN, {"handle_site": "hinge_site2"},
                   "right_hinge_cabinet", "revolute", "kitchen"),
    RegistryObject("gymnasium_robotics", "slidecabinet", _KITCHEN, {"handle_site": "slide_site"}, "slide_cabinet",
                   "prismatic", "kitchen"),
    # Meta-World's drawer has no site at its handle: the point on the bar (drawer_link + the capsule's pos).
    RegistryObject("metaworld", "drawer", "assets/objects/drawer.xml", {"handle_point": (0.0, -0.16, 0.09)},
                   "goal_slidey", "prismatic"),
    # The window's sites mark where its own robot starts, 2.6 cm off the bar: the point on the bar instead.
    RegistryObject("metaworld", "window_horiz", "assets/objects/window_horiz.xml",
                   {"handle_point": (-0.014, 0.705, 0.202)}, "window_slide", "prismatic"),
    RegistryObject("robosuite", "door", "models/assets/objects/door.xml", {"handle_site": "handle"}, "hinge",
                   "revolute", "radian"),
)


def package_folder(project: str) -> Path | None:
    """The installed package's folder, found without importing it; None if it is not installed."""
    spec = importlib.util.find_spec(project)
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(list(spec.submodule_search_locations)[0])


def available_registry_objects() -> tuple[RegistryObject, ...]:
    """The objects of :data:`REGISTRY_OBJECTS` whose package is installed."""
    return tuple(obj for obj in REGISTRY_OBJECTS if obj.installed)
