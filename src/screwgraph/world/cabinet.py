"""Procedural cabinets: a carcass with a grid of look-alike fronts that open in different ways.

A front is one of :data:`FRONT_KINDS`:

* ``left`` / ``right``: a door hinged on its left / right edge as seen by someone facing the cabinet;
* ``top``: a flap hinged on its top edge that swings up and outwards;
* ``bottom``: an oven-style door hinged on its bottom edge that swings down and outwards (spring-balanced:
  gravity is compensated, so it stays where it is left);
* ``drawer``: slides straight out of the carcass;
* ``slider``: a sliding door that moves sideways in the front plane (to the ``slide_to`` side).

All fronts of a cabinet have the same colour, thickness and bar handle, so a camera cannot tell them apart;
only the handle's place differs (near the edge opposite the hinge, at the centre of a drawer, near the
trailing edge of a sliding door, which therefore looks exactly like a door hinged on the side it slides to).

Cabinet frame (``cab``): origin on the floor at the centre of the front plane (the front edge of the
carcass), x out of the front (towards whoever faces the cabinet), z up, so y points to the *right* of
someone facing the cabinet. ``yaw_deg`` is the world yaw of that x axis: a cabinet at ``x = 0.8`` with
``yaw_deg = 180`` faces a robot at the origin.

Joint sign: every front's joint is 0 when closed and increases as it opens (towards the viewer, or
sideways for a slider), within ``[0, open_limit]`` (radians for hinged fronts, metres for sliding ones).
:func:`~screwgraph.world.front_truth.front_joint_truth` returns the axis in the world frame with the same sign:
rotating the front by ``+theta`` about ``axis_direction_world`` through ``axis_point_world`` opens it.
The MuJoCo geometry is built by :mod:`screwgraph.world.cabinet_mjcf`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from screwgraph.errors import InputError
from screwgraph.world.validation import check_finite, check_number, check_vector

FRONT_KINDS = ("left", "right", "top", "bottom", "drawer", "slider")
HINGED_KINDS = ("left", "right", "top", "bottom")
SLIDE_SIDES = ("left", "right")

#: Joint axis of each kind in the cabinet frame, signed so that positive motion opens the front
#: (right-hand rule: e.g. a left-hinged door turns about -z so that its free edge moves towards +x).
AXIS_CAB = {
    "left": (0.0, 0.0, -1.0),
    "right": (0.0, 0.0, 1.0),
    "top": (0.0, -1.0, 0.0),
    "bottom": (0.0, 1.0, 0.0),
    "drawer": (1.0, 0.0, 0.0),
}

_DEFAULT_LIMIT = {"left": math.radians(110), "right": math.radians(110),
                  "top": math.radians(90), "bottom": math.radians(90)}
#: (damping, frictionloss): N m s/rad and N m for hinged fronts, N s/m and N for sliding ones.
_DEFAULT_DAMPING_FRICTION = {"left": (0.5, 0.3), "right": (0.5, 0.3), "top": (0.5, 0.3),
                             "bottom": (0.5, 0.3), "drawer": (5.0, 2.0), "slider": (5.0, 2.0)}
GAP_M = 0.003  # gap between neighbouring fronts
MIN_PANEL_M, MAX_PANEL_M = 0.2, 1.5


@dataclass(frozen=True)
class FrontSpec:
    """One front panel of a cabinet. Sizes in metres, seen from the front (width along y, height along z).

    ``damping`` (N m s/rad or N s/m), ``frictionloss`` (N m or N) and ``open_limit`` (rad or m) default
    per kind when None: doors 110 deg, flaps 90 deg, drawers min(0.35 m, 0.8 x carcass depth), sliders one
    panel width. ``handle_offset_m`` is the handle centre relative to the panel centre, (right, up) seen
    from the front, and ``handle_vertical`` the bar's direction; both default per kind when None.
    """

    name: str
    kind: str
    width_m: float
    height_m: float
    thickness_m: float = 0.018
    mass_kg: float = 2.0
    damping: float | None = None
    frictionloss: float | None = None
    open_limit: float | None = None
    slide_to: str = "left"
    handle_offset_m: tuple[float, float] | None = None
    handle_vertical: bool | None = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.strip():
            raise InputError(f"front name must be a non-empty string, got {self.name!r}")
        owner = f"front {self.name!r}"
        if self.kind not in FRONT_KINDS:
            raise InputError(f"{owner}: unknown kind {self.kind!r}; use one of {', '.join(FRONT_KINDS)}")
        check_number(owner, "width_m", self.width_m, MIN_PANEL_M, MAX_PANEL_M, low_inclusive=True)
        check_number(owner, "height_m", self.height_m, MIN_PANEL_M, MAX_PANEL_M, low_inclusive=True)
        check_number(owner, "thickness_m", self.thickness_m, 0.0, 0.1)
        check_number(owner, "mass_kg", self.mass_kg, 0.0, 50.0)
        for field in ("damping", "frictionloss"):
            if getattr(self, field) is not None:
                check_number(owner, field, getattr(self, field), 0.0, low_inclusive=True)
        if self.open_limit is not None:
            check_number(owner, "open_limit", self.open_limit, 0.0, math.pi if self.hinged else 2.0)
        if self.slide_to not in SLIDE_SIDES:
            raise InputError(f"{owner}: slide_to must be 'left' or 'right', got {self.slide_to!r}")
        if self.handle_offset_m is not None:
            if len(self.handle_offset_m) != 2:
                raise InputError(f"{owner}: handle_offset_m must be (right_m, up_m)")
            for v, half in zip(self.handle_offset_m, (self.width_m / 2, self.height_m / 2)):
                check_finite(owner, "handle_offset_m", v)
                if abs(v) > half:
                    raise InputError(f"{owner}: handle_offset_m {self.handle_offset_m} is off the panel")
        if self.handle_vertical is not None and not isinstance(self.handle_vertical, bool):
            raise InputError(f"{owner}: handle_vertical must be true or false")

    @property
    def hinged(self) -> bool:
        return self.kind in HINGED_KINDS

    def joint_defaults(self) -> tuple[float, float]:
        """(damping, frictionloss) after applying the per-kind defaults."""
        d, f = _DEFAULT_DAMPING_FRICTION[self.kind]
        return (d if self.damping is None else self.damping,
                f if self.frictionloss is None else self.frictionloss)

    def resolved_open_limit(self, carcass_depth_m: float) -> float:
        """The opening limit in rad (hinged) or m (sliding) after applying the per-kind default."""
        if self.open_limit is not None:
            return float(self.open_limit)
        if self.kind == "drawer":
            return min(0.35, 0.8 * carcass_depth_m)
        if self.kind == "slider":
            return float(self.width_m)
        return _DEFAULT_LIMIT[self.kind]

    def axis_cab(self) -> np.ndarray:
        """Unit joint axis in the cabinet frame, signed so that positive motion opens the front."""
        if self.kind == "slider":
            return np.array([0.0, -1.0 if self.slide_to == "left" else 1.0, 0.0])
        return np.array(AXIS_CAB[self.kind])


@dataclass(frozen=True)
class CabinetSpec:
    """A cabinet: ``rows`` of fronts, bottom row first, each row listed left to right seen from the front.

    A row is as tall as its tallest front; fronts are centred in their row and rows centred on the
    cabinet's front plane. The carcass is as wide as the widest row and ``depth_m`` deep; the fronts start
    at ``plinth_height_m`` above the floor. ``position_world_m`` and ``yaw_deg`` place the cabinet frame
    (see the module docstring) in the world.
    """

    name: str
    rows: tuple[tuple[FrontSpec, ...], ...]
    position_world_m: tuple[float, float, float] = (0.8, 0.0, 0.0)
    yaw_deg: float = 180.0
    depth_m: float = 0.45
    plinth_height_m: float = 0.1
    wall_thickness_m: float = 0.018
    front_rgba: tuple[float, float, float, float] = (0.85, 0.82, 0.74, 1.0)
    handle_rgba: tuple[float, float, float, float] = (0.55, 0.56, 0.58, 1.0)
    carcass_rgba: tuple[float, float, float, float] = (0.62, 0.5, 0.38, 1.0)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.strip():
            raise InputError(f"cabinet name must be a non-empty string, got {self.name!r}")
        owner = f"cabinet {self.name!r}"
        if not self.rows or any(not row for row in self.rows):
            raise InputError(f"{owner}: needs at least one row, and every row at least one front")
        check_vector(owner, "position_m", self.position_world_m)
        check_finite(owner, "yaw_deg", self.yaw_deg)
        check_number(owner, "depth_m", self.depth_m, 0.1, 2.0)
        check_number(owner, "plinth_height_m", self.plinth_height_m, 0.0, 2.0, low_inclusive=True)
        check_number(owner, "wall_thickness_m", self.wall_thickness_m, 0.0, 0.1)
        for field in ("front_rgba", "handle_rgba", "carcass_rgba"):
            rgba = getattr(self, field)
            check_vector(owner, field, rgba, 4)
            for v in rgba:
                check_number(owner, field, v, 0.0, 1.0, low_inclusive=True)
        names = [f.name for f in self.fronts]
        if len(set(names)) != len(names):
            raise InputError(f"{owner}: front names must be unique, got {names}")

    @property
    def fronts(self) -> tuple[FrontSpec, ...]:
        return tuple(f for row in self.rows for f in row)

    def row_heights_m(self) -> list[float]:
        return [max(f.height_m for f in row) for row in self.rows]

    def width_m(self) -> float:
        return max(sum(f.width_m for f in row) + GAP_M * (len(row) - 1) for row in self.rows)

    def height_m(self) -> float:
        """Height of the top of the carcass above the floor."""
        rows = self.row_heights_m()
        return self.plinth_height_m + sum(rows) + GAP_M * (len(rows) - 1)

    def front_centres_cab(self) -> dict[str, np.ndarray]:
        """Closed centre of each front's back face, (x=0, y, z) in the cabinet frame."""
        centres, z0 = {}, self.plinth_height_m
        for row, h_row in zip(self.rows, self.row_heights_m()):
            y = -(sum(f.width_m for f in row) + GAP_M * (len(row) - 1)) / 2
            for front in row:
                centres[front.name] = np.array([0.0, y + front.width_m / 2, z0 + h_row / 2])
                y += front.width_m + GAP_M
            z0 += h_row + GAP_M
        return centres


def random_cabinet(rng: np.random.Generator, kinds=FRONT_KINDS, name: str = "cabinet",
                   position_world_m=(0.8, 0.0, 0.0), yaw_deg: float = 180.0,
                   n_rows: int | None = None, n_cols: int | None = None) -> CabinetSpec:
    """A cabinet with 1-2 rows x 1-3 columns of fronts of random kinds (from ``kinds``) and sizes.

    Panels are 0.3-0.6 m wide and 0.25-0.45 m tall, 1-3 kg, with joint damping 0.5-2 times and friction
    0.75-1.5 times the defaults; a sliding door slides towards a neighbour in its row.
    """
    kinds = tuple(kinds)
    for kind in kinds:
        if kind not in FRONT_KINDS:
            raise InputError(f"unknown front kind {kind!r}; use one of {', '.join(FRONT_KINDS)}")
    n_rows = int(rng.integers(1, 3)) if n_rows is None else n_rows
    n_cols = int(rng.integers(1, 4)) if n_cols is None else n_cols
    widths = rng.uniform(0.3, 0.6, n_cols)
    heights = rng.uniform(0.25, 0.45, n_rows)
    rows = tuple(tuple(_random_front(rng, f"{name}_r{r}c{c}", kinds, widths[c], heights[r], c, n_cols)
                       for c in range(n_cols)) for r in range(n_rows))
    return CabinetSpec(name=name, rows=rows, position_world_m=tuple(position_world_m), yaw_deg=yaw_deg,
                       depth_m=float(rng.uniform(0.35, 0.55)), plinth_height_m=float(rng.uniform(0.08, 0.2)))


def _random_front(rng, name, kinds, width, height, col, n_cols) -> FrontSpec:
    kind = str(rng.choice(kinds))
    d0, f0 = _DEFAULT_DAMPING_FRICTION[kind]
    if col == 0 and n_cols > 1:
        slide_to = "right"
    elif col == n_cols - 1 and n_cols > 1:
        slide_to = "left"
    else:
        slide_to = str(rng.choice(SLIDE_SIDES))
    return FrontSpec(name=name, kind=kind, width_m=float(width), height_m=float(height),
                     mass_kg=float(rng.uniform(1.0, 3.0)), damping=float(d0 * rng.uniform(0.5, 2.0)),
                     frictionloss=float(f0 * rng.uniform(0.75, 1.5)), slide_to=slide_to)
