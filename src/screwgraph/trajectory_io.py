"""Readers for pose-trajectory text files, with strict validation.

Two formats are read; which one a file is in is detected from its first content line (the first line
that is neither blank nor a comment):

(A) CSV with a header. The header names the columns, comma separated, in any order, from
    ``t, x, y, z, qx, qy, qz, qw``. ``x, y, z`` are required, ``t`` (seconds) is optional, and the
    quaternion columns are either all four present or all absent. Whitespace around names and values
    is allowed. Example::

        t, x, y, z, qx, qy, qz, qw
        0.0, 0.10, 0.20, 0.30, 0, 0, 0, 1

(B) Whitespace-separated numbers without a header, one pose per row: either 7 columns
    ``x y z qx qy qz qw`` or 3 columns ``x y z``; every row has the same count. This is the format of
    the ``articulation`` data set's ``*.log`` files. Example::

        0.10 0.20 0.30 0 0 0 1

The first content line is taken as a CSV header (format A) when it holds a token that contains a
letter and is not a number (so a first row such as ``1e-05 0.2 0.3`` is still format B).

In both formats lines that are blank or whose first non-blank character is ``#`` are skipped.
Positions are in metres; quaternions are scalar last (ROS order) and are normalised on reading.

Every problem is raised as :class:`~screwgraph.errors.InputError` naming the source and, where the
problem is on one line, its 1-based line number in the file: unreadable or non-UTF-8 files, empty
files, wrong column counts, values that are not numbers, NaN or infinite values, non-unit or zero
quaternions, position components over 1000 m, times that do not strictly increase, too few poses,
and trajectories with no motion at all.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from screwgraph.errors import InputError
from screwgraph.trajectory import Trajectory

_ALL_COLUMNS = ("t", "x", "y", "z", "qx", "qy", "qz", "qw")
_POSITION_COLUMNS = ("x", "y", "z")
_QUATERNION_COLUMNS = ("qx", "qy", "qz", "qw")
_MAX_ABS_POSITION_M = 1000.0
_QUAT_NORM_MIN, _QUAT_NORM_MAX = 0.99, 1.01
_ZERO_QUAT_NORM = 1e-9
_NO_MOTION_POSITION_M = 1e-6
_NO_MOTION_ANGLE_RAD = 1e-6


@dataclass(frozen=True)
class _Layout:
    """Where each quantity is in a row: column names in file order, and the separator (None: blanks)."""

    columns: tuple[str, ...]
    separator: str | None

    @property
    def has_time(self) -> bool:
        return "t" in self.columns

    @property
    def has_quaternion(self) -> bool:
        return "qw" in self.columns

    def index(self, name: str) -> int:
        return self.columns.index(name)


def read_trajectory(path: str | os.PathLike, min_poses: int = 3) -> Trajectory:
    """Read a trajectory file in either format (see the module docstring), validated.

    Raises:
        InputError: the file is missing, unreadable, not UTF-8 text, or its content is invalid.
    """
    source = str(path)
    try:
        with open(path, "rb") as stream:
            data = stream.read()
    except FileNotFoundError:
        raise InputError("file not found; check the path", source=source) from None
    except IsADirectoryError:
        raise InputError("is a directory, not a trajectory file; give the path of a file", source=source) from None
    except OSError as exc:
        raise InputError(f"cannot read the file ({exc.strerror or exc}); check its permissions", source=source) from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(
            f"not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
            "give a plain-text CSV or whitespace-separated file",
            source=source,
        ) from None
    return parse_trajectory_text(text, source=source, min_poses=min_poses)


def parse_trajectory_text(text: str, source: str = "<text>", min_poses: int = 3) -> Trajectory:
    """Parse trajectory text in either format (see the module docstring), validated.

    Raises:
        InputError: the content is invalid; ``line`` is the 1-based line number where it applies.
    """
    lines = _content_lines(text)
    if not lines:
        raise InputError("empty file: no data rows (only blank or '#' comment lines)", source=source)
    first_number, first_line = lines[0]
    if _looks_like_header(first_line):
        layout = _parse_header(first_line, first_number, source)
        rows = lines[1:]
        if not rows:
            raise InputError("header only: no data rows after the CSV header", source=source)
    else:
        layout = _whitespace_layout(first_line, first_number, source)
        rows = lines
    values, line_numbers = _parse_rows(rows, layout, source)
    trajectory = _build_trajectory(values, line_numbers, layout, source)
    _check_enough_poses(trajectory, min_poses, source)
    _check_motion(trajectory, source)
    return trajectory


def _content_lines(text: str) -> list[tuple[int, str]]:
    """(1-based line number, line) for each line that is neither blank nor a '#' comment."""
    result = []
    for number, raw in enumerate(text.removeprefix("\ufeff").split("\n"), start=1):
        line = raw.strip()
        if line and not line.startswith("#"):
            result.append((number, line))
    return result


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _looks_like_header(line: str) -> bool:
    """True when the line has a token with a letter that is not a number (so not '1e-05' or 'nan')."""
    tokens = line.replace(",", " ").split()
    return any(any(c.isalpha() for c in tok) and not _is_number(tok) for tok in tokens)


def _parse_header(line: str, number: int, source: str) -> _Layout:
    """The layout a CSV header names; rejects unknown, empty, duplicate and missing column names."""
    names = tuple(name.strip() for name in line.split(","))
    hint = f"use comma-separated names among {', '.join(_ALL_COLUMNS)}"
    for name in names:
        if not name:
            raise InputError(f"empty column name in the CSV header; {hint}", source=source, line=number)
        if name not in _ALL_COLUMNS:
            raise InputError(f"unknown column name {name!r} in the CSV header; {hint}", source=source, line=number)
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise InputError(f"duplicate column name(s) {', '.join(duplicates)} in the CSV header; name each once",
                         source=source, line=number)
    missing = [name for name in _POSITION_COLUMNS if name not in names]
    if missing:
        raise InputError(f"CSV header lacks required column(s) {', '.join(missing)}; x, y, z are required",
                         source=source, line=number)
    quats = [name for name in _QUATERNION_COLUMNS if name in names]
    if quats and len(quats) != 4:
        absent = [name for name in _QUATERNION_COLUMNS if name not in names]
        raise InputError(f"CSV header has quaternion column(s) {', '.join(quats)} but not {', '.join(absent)}; "
                         "give all of qx, qy, qz, qw or none", source=source, line=number)
    return _Layout(columns=names, separator=",")


def _whitespace_layout(line: str, number: int, source: str) -> _Layout:
    """The layout of a headerless whitespace-separated file, from the column count of its first row."""
    count = len(line.split())
    if count == 7:
        return _Layout(columns=("x", "y", "z", "qx", "qy", "qz", "qw"), separator=None)
    if count == 3:
        return _Layout(columns=_POSITION_COLUMNS, separator=None)
    hint = "; a comma-separated file needs a header line such as 'x,y,z'" if "," in line else ""
    raise InputError(f"wrong column count: expected 3 (x y z) or 7 (x y z qx qy qz qw) "
                     f"whitespace-separated columns, got {count}{hint}", source=source, line=number)


def _parse_rows(rows: list[tuple[int, str]], layout: _Layout, source: str) -> tuple[np.ndarray, np.ndarray]:
    """The (N, columns) values of the data rows and their line numbers; checks counts and numbers."""
    expected = len(layout.columns)
    what = "comma-separated" if layout.separator == "," else "whitespace-separated"
    values = np.empty((len(rows), expected), dtype=float)
    for k, (number, line) in enumerate(rows):
        tokens = line.split(layout.separator)
        if len(tokens) != expected:
            raise InputError(f"wrong column count: expected {expected} {what} values "
                             f"({' '.join(layout.columns)}), got {len(tokens)}", source=source, line=number)
        for j, token in enumerate(tokens):
            values[k, j] = _parse_number(token, layout.columns[j], number, source)
    return values, np.array([number for number, _ in rows], dtype=int)


def _parse_number(token: str, column: str, number: int, source: str) -> float:
    """One finite float from a token, or an InputError quoting the token."""
    token = token.strip()
    try:
        value = float(token)
    except ValueError:
        if not token:
            raise InputError(f"empty value in column {column}; give a number", source=source, line=number) from None
        raise InputError(f"value {token!r} in column {column} is not a number", source=source, line=number) from None
    if not math.isfinite(value):
        raise InputError(f"NaN or infinite value {token!r} in column {column}; all values must be finite",
                         source=source, line=number)
    return value


def _build_trajectory(values: np.ndarray, line_numbers: np.ndarray, layout: _Layout, source: str) -> Trajectory:
    """The Trajectory of parsed rows, after checking magnitudes, quaternions and times."""
    positions = values[:, [layout.index(name) for name in _POSITION_COLUMNS]]
    _check_positions(positions, line_numbers, source)
    quaternions = None
    if layout.has_quaternion:
        raw = values[:, [layout.index(name) for name in _QUATERNION_COLUMNS]]
        quaternions = _normalised_quaternions(raw, line_numbers, source)
    times = None
    if layout.has_time:
        times = values[:, layout.index("t")].copy()
        _check_times(times, line_numbers, source)
    return Trajectory(positions_world=np.ascontiguousarray(positions), quaternions_xyzw=quaternions,
                      times_s=times, source=source)


def _check_positions(positions: np.ndarray, line_numbers: np.ndarray, source: str) -> None:
    """Rejects position components over 1000 m in magnitude."""
    bad = np.abs(positions) > _MAX_ABS_POSITION_M
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise InputError(f"absurd position {_POSITION_COLUMNS[j]}={float(positions[k, j])!r} m (over "
                         f"{_MAX_ABS_POSITION_M:g} m): this looks like millimetres or garbage; give positions "
                         "in metres", source=source, line=int(line_numbers[k]))


def _normalised_quaternions(raw: np.ndarray, line_numbers: np.ndarray, source: str) -> np.ndarray:
    """The quaternions normalised; rejects zero ones and norms outside [0.99, 1.01]."""
    scale = np.max(np.abs(raw), axis=1)
    safe = np.where(scale > 0.0, scale, 1.0)
    with np.errstate(over="ignore"):  # scaled so huge components give a large or inf norm, no warning
        norms = scale * np.linalg.norm(raw / safe[:, None], axis=1)
    bad = np.flatnonzero((norms < _QUAT_NORM_MIN) | (norms > _QUAT_NORM_MAX))
    if bad.size:
        k = int(bad[0])
        if norms[k] < _ZERO_QUAT_NORM:
            raise InputError("zero quaternion (qx, qy, qz, qw all about 0); give a unit quaternion",
                             source=source, line=int(line_numbers[k]))
        raise InputError(f"non-unit quaternion |q|={float(norms[k]):.6g}; give a unit quaternion (norms within "
                         f"[{_QUAT_NORM_MIN}, {_QUAT_NORM_MAX}] are normalised)",
                         source=source, line=int(line_numbers[k]))
    return raw / norms[:, None]


def _check_times(times: np.ndarray, line_numbers: np.ndarray, source: str) -> None:
    """Rejects times that do not strictly increase (finiteness is checked while parsing)."""
    bad = np.flatnonzero(times[1:] <= times[:-1])
    if bad.size:
        k = int(bad[0]) + 1
        raise InputError(f"time not strictly increasing: t={float(times[k])!r} after t={float(times[k - 1])!r}; "
                         "sort the rows by time and remove duplicate time stamps",
                         source=source, line=int(line_numbers[k]))


def _check_enough_poses(trajectory: Trajectory, min_poses: int, source: str) -> None:
    if len(trajectory) < min_poses:
        raise InputError(f"too few poses: {len(trajectory)}, need at least {min_poses}; record a longer "
                         "trajectory", source=source)


def _check_motion(trajectory: Trajectory, source: str) -> None:
    """Rejects a trajectory whose poses all equal the first (within 1e-6 m and 1e-6 rad)."""
    offsets = np.linalg.norm(trajectory.positions_world - trajectory.positions_world[0], axis=1)
    if offsets.max() > _NO_MOTION_POSITION_M:
        return
    detail = f"all {len(trajectory)} positions are within {_NO_MOTION_POSITION_M:g} m of the first"
    q = trajectory.quaternions_xyzw
    if q is not None:
        # |q - q0| = 2 sin(angle / 4), taking the sign of q0 closer to q (q and -q are one rotation).
        chord = np.minimum(np.linalg.norm(q - q[0], axis=1), np.linalg.norm(q + q[0], axis=1))
        angles = 4.0 * np.arcsin(np.minimum(chord / 2.0, 1.0))
        if angles.max() > _NO_MOTION_ANGLE_RAD:
            return
        detail += f" and all orientations within {_NO_MOTION_ANGLE_RAD:g} rad of the first"
    raise InputError(f"no motion: {detail}; the part did not move, so there is nothing to estimate",
                     source=source)
