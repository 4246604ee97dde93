"""The command line: the main job runs, the JSON has its stable keys, bad input exits 2 with one line."""

from __future__ import annotations

import json

import pytest

from screwgraph.cli import main

JSON_KEYS = {"joint_type", "axis_direction", "axis_point", "twist", "theta", "n_measurements", "covariance"}


def test_estimate_on_the_bundled_example_finds_the_revolute_door(capsys):
    assert main(["estimate", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert JSON_KEYS <= set(out)
    assert out["joint_type"] == "revolute"
    assert len(out["twist"]) == 6 and len(out["axis_point"]) == 3
    assert len(out["theta"]) == out["n_measurements"] == 150
    # The example opens the door by 60 degrees; theta grows from the first pose to the last.
    assert out["theta"][-1] == pytest.approx(1.0472, abs=0.02)
    assert len(out["covariance"]) == 6


def test_estimate_prints_a_human_summary_without_json(capsys):
    assert main(["estimate"]) == 0
    assert "joint type: revolute" in capsys.readouterr().out


@pytest.mark.parametrize(
    "content, reason",
    [
        ("1 2 3\n4 5 6\n", "too few poses"),
        ("0 0 0\n0 0 nan\n1 1 1\n", "NaN or infinite"),
        ("0 0 0\n1 1\n2 2 2\n", "wrong column count"),
        ("0 0 0 0 0 0 0\n0.01 0 0 0 0 0 1\n0.02 0 0 0 0 0 1\n", "zero quaternion"),
    ],
)
def test_bad_files_exit_2_with_one_line_naming_the_problem(tmp_path, capsys, content, reason):
    path = tmp_path / "bad.log"
    path.write_text(content)
    assert main(["estimate", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert reason in err and str(path) in err


def test_missing_file_exits_2(tmp_path, capsys):
    assert main(["estimate", str(tmp_path / "nope.csv")]) == 2
    assert "file not found" in capsys.readouterr().err


def test_hand_guiding_experiment_writes_json_markdown_and_png(tmp_path, capsys, monkeypatch):
    from screwgraph.experiments import hand_guiding_scoring

    monkeypatch.setattr(hand_guiding_scoring, "WINDOWS_DEG", (1.0, 10.0))
    monkeypatch.setattr(hand_guiding_scoring, "N_STUDY", (3, 10))
    assert main(["experiment", "hand-guiding", "--trials", "1", "--no-real", "--given-noise",
                 "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    cell = results["synthetic"]["encoder"]["door"]["n"]["10"]
    for method in ("screwgraph", "screwgraph-given-noise"):  # the noise read from the data, and given
        assert cell[method]["mean"] > 0.99 and cell[method]["type_accuracy"] == 1.0
    assert "| screwgraph | screwgraph-given-noise | screwgraph-bic |" in (tmp_path / "results.md").read_text()
    assert (tmp_path / "hand_guiding_noisy.png").stat().st_size > 10_000
    assert "# Hand-guiding experiment" in (tmp_path / "results.md").read_text()


def test_bench_rejects_bad_sizes(capsys):
    assert main(["bench", "estimator", "--sizes", "a,b"]) == 2
    assert "--sizes" in capsys.readouterr().err


@pytest.mark.parametrize("sizes,message", [("3,x", "comma-separated"), ("2,10", "at least 3")])
def test_bench_rejects_bad_batch_sizes(capsys, sizes, message):
    assert main(["bench", "estimator", "--batch-sizes", sizes]) == 2
    err = capsys.readouterr().err
    assert "--batch-sizes" in err and message in err


def test_bench_times_both_graph_forms_on_the_same_poses(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "estimator", "--batch-sizes", "3,10", "--repeats", "1", "--out", str(out)]) == 0
    rows = json.loads(out.read_text())["batch"]
    assert [r["poses"] for r in rows] == [3, 10]
    for row in rows:
        for form in ("variables", "eliminated"):
            assert row[form]["cpu_ms"] > 0.0 and row[form]["joint_type"] == "revolute"
            assert row[form]["similarity_to_truth"] > 0.99
    assert "| poses |" in capsys.readouterr().out


@pytest.mark.parametrize("flag", ["--seconds", "--rate-hz"])
def test_bench_cycle_rejects_a_non_positive_duration_or_rate(capsys, flag):
    assert main(["bench", "cycle", flag, "0"]) == 2
    assert flag in capsys.readouterr().err


def test_bench_cycle_writes_its_three_rows(tmp_path, capsys):
    out = tmp_path / "cycle.json"
    assert main(["bench", "cycle", "--seconds", "0.3", "--out", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [r["placement"] for r in rows] == ["none", "inline", "background"]
    assert rows[0]["measurements"] == 0 and rows[1]["measurements"] > 3 and rows[2]["measurements"] > 3
    assert all(r["cycles"] == 300 and r["work_max_ms"] >= r["work_median_ms"] > 0.0 for r in rows)


def test_hand_guiding_rejects_no_workers(capsys):
    assert main(["experiment", "hand-guiding", "--trials", "1", "--workers", "0", "--no-real"]) == 2
    assert "--workers" in capsys.readouterr().err


def test_estimate_reads_the_noise_from_the_data_unless_a_sigma_is_given(capsys):
    assert main(["estimate", "--json"]) == 0
    read = json.loads(capsys.readouterr().out)
    # The example was made with 1 mm / 0.5 deg; 150 poses read it to within a fifth.
    assert read["noise"]["source"] == "estimated"
    assert read["noise"]["sigma_position_mm"] == pytest.approx(1.0, rel=0.2)
    assert read["noise"]["sigma_rotation_deg"] == pytest.approx([0.5] * 3, rel=0.2)
    assert read["n_selected"] == read["n_measurements"] == 150  # every pose is fitted by default

    assert main(["estimate", "--json", "--sigma-rotation-deg", "0.2"]) == 0
    given = json.loads(capsys.readouterr().out)
    assert given["noise"] == {"sigma_position_mm": pytest.approx(1.0), "sigma_rotation_deg": [pytest.approx(0.2)] * 3,
                              "source": "given"}


def test_estimate_select_fits_the_papers_selection_and_still_gives_every_pose_an_angle(capsys):
    assert main(["estimate", "--json", "--select"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_selected"] < out["n_measurements"] == len(out["theta"]) == 150
    assert out["joint_type"] == "revolute"
