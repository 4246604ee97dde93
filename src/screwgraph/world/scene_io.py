"""Scene files: :class:`~screwgraph.world.scene.SceneDescription` to and from JSON and TOML.

The format is documented, with a full example, in ``docs/scenes.md``; ``examples/scene_default.toml``
reproduces :data:`~screwgraph.world.scene.DEFAULT_SCENE`. Every problem is raised as
:class:`~screwgraph.errors.InputError` naming the file and the key (``cabinets[0].fronts[2].width_m``).
Relative object paths are resolved against the scene file's folder.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import tomllib

from screwgraph.errors import InputError
from screwgraph.world.cabinet import CabinetSpec, FrontSpec, random_cabinet
from screwgraph.world.scene import CameraPlacement, ObjectPlacement, SceneDescription
from screwgraph.world.scene_toml import dumps_toml

_REQUIRED = object()


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_vector(n):
    return lambda v: isinstance(v, list) and len(v) == n and all(_is_number(x) for x in v)


_KINDS = {  # name: (check, description, conversion)
    "number": (_is_number, "a number", float),
    "int": (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer", int),
    "str": (lambda v: isinstance(v, str), "a string", str),
    "bool": (lambda v: isinstance(v, bool), "true or false", bool),
    "vec2": (_is_vector(2), "a list of 2 numbers", lambda v: tuple(float(x) for x in v)),
    "vec3": (_is_vector(3), "a list of 3 numbers", lambda v: tuple(float(x) for x in v)),
    "vec4": (_is_vector(4), "a list of 4 numbers", lambda v: tuple(float(x) for x in v)),
    "strs": (lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v), "a list of strings", tuple),
    "table": (lambda v: isinstance(v, dict), "a table", dict),
    "tables": (lambda v: isinstance(v, list) and all(isinstance(x, dict) for x in v), "a list of tables", list),
}


class _Table:
    """One table of the file, read key by key; unknown keys are errors (they are usually typos)."""

    def __init__(self, data, where: str, source: str | None, keys: dict[str, str]):
        if not isinstance(data, dict):
            raise InputError(f"{where or 'the file'} must be a table, got {type(data).__name__}", source)
        unknown = sorted(set(data) - set(keys))
        if unknown:
            raise InputError(f"{where or 'top level'}: unknown key {unknown[0]!r}; expected one of "
                             f"{', '.join(keys)}", source)
        self.data, self.where, self.source, self.keys = data, where, source, keys

    def key_path(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def get(self, key: str, default=_REQUIRED):
        if key not in self.data:
            if default is _REQUIRED:
                raise InputError(f"{self.key_path(key)}: missing (required)", self.source)
            return default
        check, description, convert = _KINDS[self.keys[key]]
        value = self.data[key]
        if not check(value):
            raise InputError(f"{self.key_path(key)}: expected {description}, got {value!r}", self.source)
        return convert(value)

    def kwargs(self, mapping: dict[str, str]) -> dict:
        """Dataclass keyword arguments ``{field: value}`` for the file keys ``{key: field}`` present."""
        return {field: self.get(key) for key, field in mapping.items() if key in self.data}

    def build(self, cls, **kwargs):
        """Construct ``cls``, re-raising its validation error with this table's location."""
        try:
            return cls(**kwargs)
        except InputError as error:
            raise InputError(f"{self.where}: {error.reason}", self.source) from None


_FRONT_KEYS = {"name": "str", "kind": "str", "row": "int", "width_m": "number", "height_m": "number",
               "thickness_m": "number", "mass_kg": "number", "damping": "number", "frictionloss": "number",
               "open_limit_deg": "number", "open_limit_m": "number", "slide_to": "str",
               "handle_offset_m": "vec2", "handle_vertical": "bool"}
_FRONT_FIELDS = {k: k for k in ("name", "kind", "width_m", "height_m", "thickness_m", "mass_kg", "damping",
                                "frictionloss", "slide_to", "handle_offset_m", "handle_vertical")}
_CABINET_KEYS = {"name": "str", "position_m": "vec3", "yaw_deg": "number", "depth_m": "number",
                 "plinth_height_m": "number", "wall_thickness_m": "number", "front_rgba": "vec4",
                 "handle_rgba": "vec4", "carcass_rgba": "vec4", "fronts": "tables", "seed": "int",
                 "kinds": "strs", "n_rows": "int", "n_cols": "int"}
_CABINET_FIELDS = {"position_m": "position_world_m", "yaw_deg": "yaw_deg", "depth_m": "depth_m",
                   "plinth_height_m": "plinth_height_m", "wall_thickness_m": "wall_thickness_m",
                   "front_rgba": "front_rgba", "handle_rgba": "handle_rgba", "carcass_rgba": "carcass_rgba"}
_CAMERA_KEYS = {"position_m": "vec3", "look_at_m": "vec3", "width_px": "int", "height_px": "int",
                "fovy_deg": "number"}
_CAMERA_FIELDS = {"position_m": "position_world_m", "look_at_m": "look_at_world_m", "width_px": "width_px",
                  "height_px": "height_px", "fovy_deg": "fovy_deg"}
_OBJECT_KEYS = {"file": "str", "name": "str", "position_m": "vec3", "yaw_deg": "number"}
_TOP_KEYS = {"timestep_s": "number", "robot_base": "table", "camera": "table", "cabinets": "tables",
             "objects": "tables"}


def _read_front(data, where, source) -> tuple[int, FrontSpec]:
    table = _Table(data, where, source, _FRONT_KEYS)
    kwargs = table.kwargs(_FRONT_FIELDS)
    kwargs.setdefault("name", table.get("name"))
    kwargs.setdefault("kind", table.get("kind"))
    hinged = kwargs["kind"] in ("left", "right", "top", "bottom")
    wrong, right = ("open_limit_m", "open_limit_deg") if hinged else ("open_limit_deg", "open_limit_m")
    if wrong in table.data:
        raise InputError(f"{table.key_path(wrong)}: a {kwargs['kind']!r} front takes {right}", source)
    if right in table.data:
        limit = table.get(right)
        kwargs["open_limit"] = math.radians(limit) if hinged else limit
    row = table.get("row", 0)
    if row < 0:
        raise InputError(f"{table.key_path('row')}: must be 0 (bottom row) or more, got {row}", source)
    return row, table.build(FrontSpec, **kwargs)


def _read_cabinet(data, where, source) -> CabinetSpec:
    table = _Table(data, where, source, _CABINET_KEYS)
    name, kwargs = table.get("name"), table.kwargs(_CABINET_FIELDS)
    if "seed" in table.data:
        if "fronts" in table.data:
            raise InputError(f"{where}: give either fronts or seed (random fronts), not both", source)
        kinds = table.get("kinds", None)
        try:
            cabinet = random_cabinet(np.random.default_rng(table.get("seed")), name=name,
                                     **({"kinds": kinds} if kinds else {}),
                                     n_rows=table.get("n_rows", None), n_cols=table.get("n_cols", None))
        except InputError as error:
            raise InputError(f"{where}: {error.reason}", source) from None
        return table.build(lambda **changes: replace(cabinet, **changes), **kwargs)
    for key in ("kinds", "n_rows", "n_cols"):
        if key in table.data:
            raise InputError(f"{table.key_path(key)}: only used with seed (random fronts)", source)
    fronts = [_read_front(f, f"{where}.fronts[{i}]", source) for i, f in enumerate(table.get("fronts"))]
    n_rows = max((row for row, _ in fronts), default=-1) + 1
    rows = tuple(tuple(f for row, f in fronts if row == r) for r in range(n_rows))
    if any(not row for row in rows):
        raise InputError(f"{where}.fronts: rows must be numbered 0, 1, ... without gaps", source)
    return table.build(CabinetSpec, name=name, rows=rows, **kwargs)


def _read_object(data, where, source) -> ObjectPlacement:
    table = _Table(data, where, source, _OBJECT_KEYS)
    path = Path(table.get("file"))
    if not path.is_absolute():
        path = (Path(source).parent if source else Path.cwd()) / path
    if not path.is_file():
        raise InputError(f"{table.key_path('file')}: object file not found: {path}", source)
    kwargs = {"name": table.get("name", path.stem)}
    kwargs.update(table.kwargs({"position_m": "position_world_m", "yaw_deg": "yaw_deg"}))
    return table.build(ObjectPlacement, path=str(path), **kwargs)


def scene_from_dict(data, source: str | None = None) -> SceneDescription:
    """The scene described by ``data`` (the parsed file); ``source`` names the file in error messages."""
    top = _Table(data, "", source, _TOP_KEYS)
    kwargs = {"timestep_s": top.get("timestep_s")} if "timestep_s" in data else {}
    if "robot_base" in data:
        base = _Table(top.get("robot_base"), "robot_base", source,
                      {"position_m": "vec3", "yaw_deg": "number", "platform": "bool"})
        kwargs.update(base.kwargs({"position_m": "robot_base_position_world_m", "yaw_deg": "robot_base_yaw_deg",
                                   "platform": "robot_platform"}))
    if "camera" in data:
        camera = _Table(top.get("camera"), "camera", source, _CAMERA_KEYS)
        kwargs["camera"] = camera.build(CameraPlacement, **camera.kwargs(_CAMERA_FIELDS))
    kwargs["cabinets"] = tuple(_read_cabinet(c, f"cabinets[{i}]", source)
                               for i, c in enumerate(top.get("cabinets", [])))
    kwargs["objects"] = tuple(_read_object(o, f"objects[{i}]", source)
                              for i, o in enumerate(top.get("objects", [])))
    return top.build(SceneDescription, **kwargs)


def _parse(text: str, suffix: str, source: str):
    if suffix == ".json":
        try:
            return json.loads(text)
        except json.JSONDecodeError as error:
            raise InputError(f"not valid JSON: {error.msg}", source, error.lineno) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        match = re.search(r"at line (\d+)", str(error))
        raise InputError(f"not valid TOML: {error}", source, int(match.group(1)) if match else None) from None


def load_scene(path: str | Path) -> SceneDescription:
    """Read a scene from a ``.json`` or ``.toml`` file."""
    path = Path(path)
    if path.suffix not in (".json", ".toml"):
        raise InputError("a scene file must end in .json or .toml", str(path))
    if not path.is_file():
        raise InputError("scene file not found", str(path))
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(f"cannot read the scene file: {error}", str(path)) from None
    return scene_from_dict(_parse(text, path.suffix, str(path)), str(path))


def _front_to_dict(front: FrontSpec, row: int) -> dict:
    out = {"name": front.name, "kind": front.kind, "row": row, "width_m": front.width_m,
           "height_m": front.height_m, "thickness_m": front.thickness_m, "mass_kg": front.mass_kg}
    optional = {"damping": front.damping, "frictionloss": front.frictionloss,
                "handle_offset_m": front.handle_offset_m, "handle_vertical": front.handle_vertical}
    if front.open_limit is not None:
        optional["open_limit_deg" if front.hinged else "open_limit_m"] = (
            math.degrees(front.open_limit) if front.hinged else front.open_limit)
    if front.kind == "slider":
        optional["slide_to"] = front.slide_to
    out.update({k: list(v) if isinstance(v, tuple) else v for k, v in optional.items() if v is not None})
    return out


def _cabinet_to_dict(cabinet: CabinetSpec) -> dict:
    out = {"name": cabinet.name}
    out.update({key: getattr(cabinet, field) for key, field in _CABINET_FIELDS.items()})
    out = {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}
    out["fronts"] = [_front_to_dict(f, r) for r, row in enumerate(cabinet.rows) for f in row]
    return out


def scene_to_dict(desc: SceneDescription) -> dict:
    """The file form of ``desc``: random cabinets are written out front by front."""
    camera = {key: getattr(desc.camera, field) for key, field in _CAMERA_FIELDS.items()}
    out = {
        "timestep_s": desc.timestep_s,
        "robot_base": {"position_m": list(desc.robot_base_position_world_m), "yaw_deg": desc.robot_base_yaw_deg,
                       **({"platform": True} if desc.robot_platform else {})},
        "camera": {k: list(v) if isinstance(v, tuple) else v for k, v in camera.items()},
        "cabinets": [_cabinet_to_dict(c) for c in desc.cabinets],
    }
    if desc.objects:
        out["objects"] = [{"file": o.path, "name": o.name, "position_m": list(o.position_world_m),
                           "yaw_deg": o.yaw_deg} for o in desc.objects]
    return out


def save_scene(desc: SceneDescription, path: str | Path) -> None:
    """Write ``desc`` to a ``.json`` or ``.toml`` file (which :func:`load_scene` reads back)."""
    path = Path(path)
    data = scene_to_dict(desc)
    if path.suffix == ".json":
        path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    elif path.suffix == ".toml":
        path.write_text(dumps_toml(data), encoding="utf-8")
    else:
        raise InputError("a scene file must end in .json or .toml", str(path))
