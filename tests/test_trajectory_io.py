"""Tests of screwgraph.trajectory_io: both formats, every rejection, the real data, and fuzzing."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from screwgraph.errors import InputError
from screwgraph.trajectory import Trajectory
from screwgraph.trajectory_io import parse_trajectory_text, read_trajectory

REAL_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"

# Three poses that move (a translation along x plus a rotation about z).
_Q1 = (0.0, 0.0, math.sin(0.05), math.cos(0.05))
_Q2 = (0.0, 0.0, math.sin(0.10), math.cos(0.10))
POSES_7 = [
    (0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0),
    (0.2, 0.2, 0.3, *_Q1),
    (0.3, 0.2, 0.3, *_Q2),
]


def _fmt(values) -> list[str]:
    return ["%.17g" % v for v in values]


def _rejects(text: str, reason: str, line: int | None = None, source: str = "traj.txt", **kwargs) -> InputError:
    """Parse ``text``, expect an InputError whose reason contains ``reason``, at ``line``."""
    with pytest.raises(InputError) as info:
        parse_trajectory_text(text, source=source, **kwargs)
    err = info.value
    assert reason in err.reason, err.reason
    assert err.source == source
    assert source in str(err)
    assert err.line == line, (err.line, str(err))
    return err


def _csv(header: str, rows) -> str:
    return header + "\n" + "\n".join(",".join(_fmt(r)) for r in rows) + "\n"


def _ws(rows) -> str:
    return "\n".join(" ".join(_fmt(r)) for r in rows) + "\n"


# --------------------------------------------------------------------------------------------- formats


def test_csv_with_time_and_quaternions():
    rows = [(0.5 * k, *pose) for k, pose in enumerate(POSES_7)]
    traj = parse_trajectory_text(_csv("t,x,y,z,qx,qy,qz,qw", rows), source="a.csv")
    assert isinstance(traj, Trajectory)
    assert traj.source == "a.csv"
    np.testing.assert_allclose(traj.times_s, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(traj.positions_world, [p[:3] for p in POSES_7])
    np.testing.assert_allclose(traj.quaternions_xyzw, [p[3:] for p in POSES_7])
    assert traj.positions_world.shape == (3, 3) and traj.quaternions_xyzw.shape == (3, 4)


def test_csv_without_time():
    traj = parse_trajectory_text(_csv("x,y,z,qx,qy,qz,qw", POSES_7))
    assert traj.times_s is None
    assert traj.has_orientation
    np.testing.assert_allclose(traj.positions_world[:, 0], [0.1, 0.2, 0.3])
    assert traj.source == "<text>"


def test_csv_reordered_columns_and_whitespace_around_names_and_values():
    text = " qw , z, t ,x,qz,  y ,qy,qx\n"
    for k, (x, y, z, qx, qy, qz, qw) in enumerate(POSES_7):
        text += f" {qw!r} ,{z!r},  {k} , {x!r},{qz!r},{y!r} , {qy!r},{qx!r}  \n"
    traj = parse_trajectory_text(text)
    np.testing.assert_allclose(traj.times_s, [0, 1, 2])
    np.testing.assert_allclose(traj.positions_world, [p[:3] for p in POSES_7])
    np.testing.assert_allclose(traj.quaternions_xyzw, [p[3:] for p in POSES_7])


def test_csv_position_only_with_and_without_time():
    traj = parse_trajectory_text(_csv("x,y,z", [p[:3] for p in POSES_7]))
    assert traj.quaternions_xyzw is None and traj.times_s is None
    np.testing.assert_allclose(traj.positions_world, [p[:3] for p in POSES_7])
    traj = parse_trajectory_text(_csv("z,t,y,x", [(p[2], k, p[1], p[0]) for k, p in enumerate(POSES_7)]))
    np.testing.assert_allclose(traj.times_s, [0, 1, 2])
    np.testing.assert_allclose(traj.positions_world, [p[:3] for p in POSES_7])


def test_whitespace_seven_columns():
    traj = parse_trajectory_text(_ws(POSES_7))
    assert traj.times_s is None
    np.testing.assert_allclose(traj.positions_world, [p[:3] for p in POSES_7])
    np.testing.assert_allclose(traj.quaternions_xyzw, [p[3:] for p in POSES_7])


def test_whitespace_three_columns_tabs_and_exponents():
    text = "1e-05\t0.2   0.3\n0.1 0.2 0.3\n  2.5E-1 0.2 0.3  \n"
    traj = parse_trajectory_text(text)
    assert traj.quaternions_xyzw is None
    np.testing.assert_allclose(traj.positions_world, [[1e-5, 0.2, 0.3], [0.1, 0.2, 0.3], [0.25, 0.2, 0.3]])


def test_comments_blank_lines_crlf_and_bom_are_handled():
    text = "\ufeff# recorded 2024\r\n\r\n   # indented comment\r\n" + _ws(POSES_7).replace("\n", "\r\n\r\n")
    traj = parse_trajectory_text(text)
    assert len(traj) == 3
    csv = "# a comment\n\nx,y,z\n# another\n0,0,0\n\n0.1,0,0\n   \n0.2,0,0\n"
    traj = parse_trajectory_text(csv)
    np.testing.assert_allclose(traj.positions_world[:, 0], [0.0, 0.1, 0.2])


def test_nearly_unit_quaternions_are_normalised():
    rows = [(*p[:3], *(1.009 * np.array(p[3:]))) for p in POSES_7]
    rows[1] = (*POSES_7[1][:3], *(0.991 * np.array(POSES_7[1][3:])))
    traj = parse_trajectory_text(_ws(rows))
    np.testing.assert_allclose(np.linalg.norm(traj.quaternions_xyzw, axis=1), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(traj.quaternions_xyzw, [p[3:] for p in POSES_7], atol=1e-12)


def test_small_motion_and_rotation_only_motion_are_accepted():
    traj = parse_trajectory_text("0 0 0\n0 0 0\n0 0 1e-5\n")
    assert len(traj) == 3
    text = "0 0 0 0 0 0 1\n0 0 0 0 0 0 1\n0 0 0 %r 0 0 %r\n" % (math.sin(1e-5), math.cos(1e-5))
    traj = parse_trajectory_text(text)
    assert traj.has_orientation


def test_min_poses_argument():
    traj = parse_trajectory_text("0 0 0\n1 0 0\n", min_poses=2)
    assert len(traj) == 2


def test_read_trajectory_from_file(tmp_path: Path):
    path = tmp_path / "traj.csv"
    path.write_text(_csv("t,x,y,z", [(k, *p[:3]) for k, p in enumerate(POSES_7)]), encoding="utf-8")
    traj = read_trajectory(path)
    assert traj.source == str(path)
    np.testing.assert_allclose(traj.positions_world, [p[:3] for p in POSES_7])
    assert read_trajectory(str(path)).source == str(path)


# ------------------------------------------------------------------------------------------ rejections


def test_rejects_missing_file(tmp_path: Path):
    path = tmp_path / "nope.log"
    with pytest.raises(InputError) as info:
        read_trajectory(path)
    assert "file not found" in info.value.reason
    assert info.value.source == str(path) and info.value.line is None


def test_rejects_directory(tmp_path: Path):
    with pytest.raises(InputError) as info:
        read_trajectory(tmp_path)
    assert "is a directory" in info.value.reason
    assert info.value.line is None


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root can read any file")
def test_rejects_unreadable_file(tmp_path: Path):
    path = tmp_path / "locked.log"
    path.write_text(_ws(POSES_7))
    path.chmod(0)
    try:
        with pytest.raises(InputError) as info:
            read_trajectory(path)
        assert "cannot read" in info.value.reason and info.value.line is None
    finally:
        path.chmod(0o600)


def test_rejects_non_utf8_file(tmp_path: Path):
    path = tmp_path / "binary.log"
    path.write_bytes(b"0 0 0\n\xff\xfe\x00 1 2\n")
    with pytest.raises(InputError) as info:
        read_trajectory(path)
    assert "not UTF-8 text" in info.value.reason
    assert info.value.source == str(path) and info.value.line is None


def test_rejects_empty_file(tmp_path: Path):
    path = tmp_path / "empty.log"
    path.write_text("")
    with pytest.raises(InputError) as info:
        read_trajectory(path)
    assert "empty file" in info.value.reason and info.value.line is None
    _rejects("# only\n\n   \n# comments\n", "empty file")


def test_rejects_header_only():
    _rejects("# comment\nt,x,y,z\n\n", "header only")


def test_rejects_wrong_column_count_csv():
    err = _rejects("x,y,z\n0,0,0\n1,0,0\n1,2\n", "wrong column count", line=4)
    assert "expected 3" in err.reason and "got 2" in err.reason


def test_rejects_wrong_column_count_whitespace():
    err = _rejects("0 0 0 0 0 0 1\n\n1 0 0 0 0 0 1\n1 0 0 0 0 1\n", "wrong column count", line=4)
    assert "expected 7" in err.reason and "got 6" in err.reason


def test_rejects_unsupported_first_row_width():
    err = _rejects("# c\n0 0 0 0\n1 0 0 0\n", "wrong column count", line=2)
    assert "got 4" in err.reason
    err = _rejects("0,0,0\n1,0,0\n2,0,0\n", "wrong column count", line=1)
    assert "header" in err.reason


def test_rejects_non_number():
    err = _rejects("0 0 0\n1 0 0\n1 abc 0\n", "is not a number", line=3)
    assert "'abc'" in err.reason
    err = _rejects("x,y,z\n0,0,0\n1,0x1,0\n", "is not a number", line=3)
    assert "'0x1'" in err.reason
    _rejects("x,y,z\n0,0,0\n1,,0\n", "empty value", line=3)


@pytest.mark.parametrize("token", ["nan", "NaN", "inf", "-inf", "Infinity", "1e999"])
def test_rejects_nan_and_inf(token: str):
    err = _rejects(f"0 0 0\n1 0 0\n2 {token} 0\n", "NaN or infinite", line=3)
    assert repr(token) in err.reason
    _rejects(f"x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,1\n1,0,0,0,0,0,{token}\n", "NaN or infinite", line=3)


def test_rejects_nan_in_first_row():
    # 'nan' is a number to float(), so a first row of them is data (format B), not a header.
    _rejects("nan 0 0\n1 0 0\n2 0 0\n", "NaN or infinite", line=1)


def test_rejects_unknown_column():
    err = _rejects("x,y,z,w\n0,0,0,1\n", "unknown column name 'w'", line=1)
    assert "t, x, y, z, qx, qy, qz, qw" in err.reason
    _rejects("x y z\n0 0 0\n", "unknown column name 'x y z'", line=1)
    _rejects("\n\nx,y,z,\n0,0,0\n", "empty column name", line=3)


def test_rejects_duplicate_column():
    _rejects("x,y,z,x\n0,0,0,0\n", "duplicate column name(s) x", line=1)


def test_rejects_missing_required_column():
    _rejects("t,x,y\n0,0,0\n", "lacks required column(s) z", line=1)


def test_rejects_partial_quaternion():
    err = _rejects("x,y,z,qx,qy,qz\n0,0,0,0,0,0\n", "quaternion column(s)", line=1)
    assert "qw" in err.reason


def test_rejects_non_unit_quaternion():
    err = _rejects("0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n2 0 0 0 0 0 1.02\n", "non-unit quaternion |q|=1.02", line=3)
    assert "unit quaternion" in err.reason
    _rejects("0 0 0 0 0 0 1\n1 0 0 0 0.5 0 0.5\n2 0 0 0 0 0 1\n", "non-unit quaternion |q|=0.707", line=2)
    _rejects("0 0 0 0 0 0 1\n1 0 0 1e308 1e308 0 0\n2 0 0 0 0 0 1\n", "non-unit quaternion", line=2)


def test_rejects_zero_quaternion():
    _rejects("x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,1\n1,0,0,0,0,0,0\n2,0,0,0,0,0,1\n", "zero quaternion", line=3)
    _rejects("0 0 0 0 0 0 1e-12\n1 0 0 0 0 0 1\n2 0 0 0 0 0 1\n", "zero quaternion", line=1)


def test_rejects_absurd_position():
    err = _rejects("0 0 0\n1 0 0\n2 0 1500.5\n", "absurd position z=1500.5", line=3)
    assert "millimetres" in err.reason
    _rejects("x,y,z\n0,0,0\n-1000.001,0,0\n", "absurd position x", line=3)
    assert len(parse_trajectory_text("0 0 0\n1000 0 0\n-1000 0 0\n")) == 3


def test_rejects_non_increasing_time():
    err = _rejects("t,x,y,z\n0,0,0,0\n1,1,0,0\n1,2,0,0\n", "time not strictly increasing", line=4)
    assert "t=1.0 after t=1.0" in err.reason
    _rejects("t,x,y,z\n# c\n0,0,0,0\n2,1,0,0\n1,2,0,0\n", "time not strictly increasing", line=5)


def test_rejects_non_finite_time():
    _rejects("t,x,y,z\n0,0,0,0\nnan,1,0,0\n2,2,0,0\n", "NaN or infinite value 'nan' in column t", line=3)


def test_rejects_too_few_poses():
    err = _rejects("0 0 0\n1 0 0\n", "too few poses: 2, need at least 3")
    assert err.line is None
    _rejects("0 0 0\n1 0 0\n2 0 0\n", "too few poses: 3, need at least 4", min_poses=4)


def test_rejects_no_motion_positions_only():
    err = _rejects("0.5 0.5 0.5\n0.5 0.5 0.5\n0.5000001 0.5 0.5\n", "no motion")
    assert err.line is None and "positions" in err.reason


def test_rejects_no_motion_with_orientations():
    q = (math.sin(1e-7), 0.0, 0.0, math.cos(1e-7))  # rotation of 2e-7 rad
    text = "0 0 0 0 0 0 1\n0 0 0 0 0 0 -1\n0 0 0 %r %r %r %r\n" % q
    err = _rejects(text, "no motion")
    assert "orientations" in err.reason


def test_rejects_through_read_trajectory_carry_file_and_line(tmp_path: Path):
    path = tmp_path / "bad.log"
    path.write_text("0 0 0\n1 0 0\n2 oops 0\n")
    with pytest.raises(InputError) as info:
        read_trajectory(path)
    assert info.value.source == str(path) and info.value.line == 3
    assert str(info.value).startswith(f"{path}:3: ")


# ----------------------------------------------------------------------------------------- real data


def test_real_data_parses():
    if not REAL_DATA.is_dir():
        pytest.skip("real data folder ../shared/data/real absent")
    files = sorted(REAL_DATA.rglob("*.log"))
    assert files
    for path in files:
        traj = read_trajectory(path)
        assert len(traj) >= 3, path
        assert traj.times_s is None
        assert np.isfinite(traj.positions_world).all()
        if "kitchen-dev" in path.parts:
            assert traj.has_orientation, path
            np.testing.assert_allclose(np.linalg.norm(traj.quaternions_xyzw, axis=1), 1.0, atol=1e-12)
        elif "mechanisms_iros_2010" in path.parts:
            assert not traj.has_orientation, path


# -------------------------------------------------------------------------------------------- fuzzing

_FUZZ = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _assert_valid(traj: Trajectory, min_poses: int = 3) -> None:
    n = len(traj)
    assert n >= min_poses
    assert traj.positions_world.shape == (n, 3)
    assert np.isfinite(traj.positions_world).all()
    assert (np.abs(traj.positions_world) <= 1000.0).all()
    if traj.quaternions_xyzw is not None:
        assert traj.quaternions_xyzw.shape == (n, 4)
        assert np.isfinite(traj.quaternions_xyzw).all()
        np.testing.assert_allclose(np.linalg.norm(traj.quaternions_xyzw, axis=1), 1.0, atol=1e-9)
    if traj.times_s is not None:
        assert traj.times_s.shape == (n,)
        assert np.isfinite(traj.times_s).all()
        assert (np.diff(traj.times_s) > 0).all()


@_FUZZ
@given(st.text())
def test_fuzz_arbitrary_text_raises_only_input_error(text: str):
    try:
        traj = parse_trajectory_text(text, source="fuzz")
    except InputError as err:
        assert err.source == "fuzz"
        assert err.line is None or err.line >= 1
    else:
        _assert_valid(traj)


_tokens = st.one_of(
    st.floats(min_value=-2.0, max_value=2.0, allow_nan=False).map(repr),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-3, 3).map(str),
    st.sampled_from(["nan", "inf", "-inf", "NaN", "1e999", "0x1", "abc", "", "1.2.3", "--1", "1e", "+.5",
                     "t", "x", "y", "z", "qx", "qy", "qz", "qw", "#", "0", "1", "0.5"]),
)


_HEADERS = ["x,y,z", "t,x,y,z", "x,y,z,qx,qy,qz,qw", "t,x,y,z,qx,qy,qz,qw", "qw,z,y,x,qz,t,qy,qx",
            "x,y", "x,y,z,qx", "x,y,z,w", "t,x,x,y,z", "x y z"]


@st.composite
def _good_row(draw, columns: list[str], k: int) -> list[str]:
    """Numbers for one row of ``columns``: small positions, a unit quaternion, time ``k``."""
    q = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4)))
    q = q / np.linalg.norm(q) if np.linalg.norm(q) > 1e-3 else np.array([0.0, 0.0, 0.0, 1.0])
    values = dict(zip(["qx", "qy", "qz", "qw"], q), t=float(k))
    return [repr(float(values[c])) if c in values else draw(st.floats(-2.0, 2.0).map(repr)) for c in columns]


@st.composite
def _messy_text(draw) -> str:
    """Mostly well-formed rows (with or without a header), with garbage tokens, nan/inf and odd
    column counts mixed in."""
    header = draw(st.sampled_from([None, None, None, *_HEADERS]))
    sep = draw(st.sampled_from([" ", "\t", "  "])) if header is None else draw(st.sampled_from([",", " , "]))
    columns = (header or draw(st.sampled_from(["x y z", "x y z qx qy qz qw"]))).replace(",", " ").split()
    lines = [] if header is None else [header]
    for k in range(draw(st.integers(0, 10))):
        kind = draw(st.integers(0, 19))
        if kind == 0:
            lines.append(draw(st.sampled_from(["", "   ", "# comment", "  # x,y,z"])))
        elif kind <= 2:
            count = draw(st.integers(0, 9))
            lines.append(sep.join(draw(st.lists(_tokens, min_size=count, max_size=count))))
        else:
            row = draw(_good_row(columns, k))
            if kind <= 4:  # corrupt one value
                row[draw(st.integers(0, len(row) - 1))] = draw(_tokens)
            lines.append(sep.join(row))
    return "\n".join(lines)


@_FUZZ
@given(_messy_text(), st.integers(1, 4))
def test_fuzz_messy_lines_give_valid_trajectory_or_input_error(text: str, min_poses: int):
    try:
        traj = parse_trajectory_text(text, source="messy", min_poses=min_poses)
    except InputError as err:
        assert err.source == "messy"
        assert err.line is None or 1 <= err.line <= text.count("\n") + 1
    else:
        _assert_valid(traj, min_poses)


@st.composite
def _valid_trajectory(draw) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    n = draw(st.integers(3, 12))
    coord = st.floats(-1000.0, 1000.0, allow_nan=False, allow_infinity=False)
    positions = np.array(draw(st.lists(st.tuples(coord, coord, coord), min_size=n, max_size=n)), dtype=float)
    assume(np.linalg.norm(positions - positions[0], axis=1).max() > 1e-6)
    quats = None
    if draw(st.booleans()):
        comp = st.floats(-1.0, 1.0, allow_nan=False)
        raw = np.array(draw(st.lists(st.tuples(comp, comp, comp, comp), min_size=n, max_size=n)), dtype=float)
        norms = np.linalg.norm(raw, axis=1)
        assume((norms > 1e-3).all())
        quats = raw / norms[:, None]
    steps = draw(st.lists(st.floats(1e-3, 100.0), min_size=n, max_size=n))
    times = draw(st.floats(-1e3, 1e3)) + np.cumsum(steps)
    assume((np.diff(times) > 0).all())
    return positions, quats, times


def _assert_round_trip(traj: Trajectory, positions, quats, times) -> None:
    np.testing.assert_allclose(traj.positions_world, positions, rtol=1e-9, atol=0)
    if quats is None:
        assert traj.quaternions_xyzw is None
    else:
        np.testing.assert_allclose(traj.quaternions_xyzw, quats, rtol=1e-9, atol=1e-15)
    if times is None:
        assert traj.times_s is None
    else:
        np.testing.assert_allclose(traj.times_s, times, rtol=1e-9, atol=0)


@_FUZZ
@given(_valid_trajectory(), st.booleans(), st.randoms(use_true_random=False))
def test_fuzz_round_trip_csv(data, with_time: bool, rnd):
    positions, quats, times = data
    columns = {"x": positions[:, 0], "y": positions[:, 1], "z": positions[:, 2]}
    if quats is not None:
        columns.update(qx=quats[:, 0], qy=quats[:, 1], qz=quats[:, 2], qw=quats[:, 3])
    if with_time:
        columns["t"] = times
    names = list(columns)
    rnd.shuffle(names)
    lines = [", ".join(names)] + [",".join(_fmt(columns[c][k] for c in names)) for k in range(len(positions))]
    traj = parse_trajectory_text("\n".join(lines) + "\n", source="rt.csv")
    _assert_round_trip(traj, positions, quats, times if with_time else None)


@_FUZZ
@given(_valid_trajectory())
def test_fuzz_round_trip_whitespace(data):
    positions, quats, _ = data
    rows = positions if quats is None else np.hstack([positions, quats])
    traj = parse_trajectory_text(_ws(rows), source="rt.log")
    _assert_round_trip(traj, positions, quats, None)
