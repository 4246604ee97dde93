"""``screwgraph campaign``: the trials as functions of (seed, index), resuming, the report's taxonomy, Ray."""

from __future__ import annotations

import json

import numpy as np
import pytest

from screwgraph.cli import main
from screwgraph.errors import InputError
from screwgraph.experiments.campaign import TRIALS_FILE, ProgressBar, _end_with_newline, read_records, run_campaign
from screwgraph.experiments.campaign_report import FAILURE_CLASSES, failure_class, summarise, write_report
from screwgraph.experiments.campaign_trials import FOREIGN_EVERY, campaign_scene, campaign_trial
from screwgraph.perception.point_cloud import pixels_from_points_cam
from screwgraph.world.cabinet import FRONT_KINDS
from screwgraph.world.registry_objects import available_registry_objects
from screwgraph.world.sim_world import SimWorld


def test_a_trial_is_a_function_of_the_seed_and_its_index():
    assert campaign_trial(3, 17) == campaign_trial(3, 17)
    assert campaign_trial(3, 17) != campaign_trial(4, 17)
    kinds = [campaign_trial(0, i, foreign=False)["kind"] for i in range(12)]
    assert kinds == list(FRONT_KINDS) * 2  # every kind the same share


def test_a_switch_off_from_its_default_is_in_the_spec_and_the_defaults_leave_older_specs_as_they_were():
    plain = campaign_trial(3, 17, foreign=False)
    assert not {"tilt_flaps", "stand_again", "push_flaps"} & set(plain)
    assert campaign_trial(3, 17, foreign=False, push_flaps=False) == {**plain, "push_flaps": False}
    assert campaign_trial(3, 17, foreign=False, stand_again=False) == {**plain, "stand_again": False}


def test_every_row_of_every_kind_comes_up_and_the_target_is_of_its_kind():
    specs = [campaign_trial(1, i, foreign=False) for i in range(120)]
    rows = {(s["kind"], s["row"]) for s in specs}
    assert {(k, 0) for k in FRONT_KINDS} <= rows and {(k, 1) for k in FRONT_KINDS} <= rows
    for spec in specs[:6]:
        keywords = campaign_scene(spec)
        cabinet = keywords["scene"].cabinets[0]
        target = next(f for row in cabinet.rows for f in row if f.name == keywords["front"])
        assert target.kind == spec["kind"]
        assert keywords["scene"].cabinet_of(keywords["front"]) is cabinet


# (2, 0) is a single-column cabinet; (4, 35) and (5, 5) are sliders in the outer column of 3 and 2: aimed at
# the cabinet's middle, the camera had their handles outside the image.
@pytest.mark.parametrize("seed, index", [(2, 0), (4, 35), (5, 5)])
def test_the_target_faces_the_robots_start_and_the_camera_sees_its_handle(seed, index):
    spec = campaign_trial(seed, index, foreign=False)
    keywords = campaign_scene(spec)
    with SimWorld(keywords["scene"]) as world:
        T = world.handle_pose_world(keywords["front"])
        to_start = -T[:2, 3] / (T[:2, 3] ** 2).sum() ** 0.5
        assert float(T[:2, 2] @ to_start) > 0.8  # within about 37 deg (the 30 deg jitter and the offset)
        camera = world.camera
        p_cam = np.linalg.inv(camera.T_world_cam()) @ np.append(T[:3, 3], 1.0)
        (u, v), = pixels_from_points_cam(camera.K, p_cam[None, :3])
        assert 40 <= u < 600 and 40 <= v < 440  # well inside the 640 x 480 image


@pytest.mark.skipif(not available_registry_objects(), reason="no other project's objects installed "
                    "(.ci/run installs gymnasium-robotics, metaworld and robosuite with --no-deps)")
def test_every_eighth_trial_opens_another_projects_object():
    spec = campaign_trial(0, FOREIGN_EVERY - 1)
    assert spec["source"] == "foreign" and spec["kind"].startswith("foreign ")
    assert 0.25 <= spec["handle_height_m"] <= 1.2


def _record(index, success, failure=None, **extra):
    return {"index": index, "kind": "left", "source": "cabinet", "row": 0, "success": success, "failure": failure,
            "events": [], "spec": {"seed": 0, "prior": "none", "grasp": "site"}, **extra}


def test_every_failure_falls_in_one_class_of_the_taxonomy(tmp_path):
    records = [
        _record(0, True),
        _record(1, False, "error", error="RuntimeError: boom"),
        _record(2, False, "error", error="PerceptionError: no handle stands off the part"),
        _record(3, False, "unreachable", base={"failure": "no base pose reaches the grasp"}),
        _record(4, False, "unreachable", events=[[1.0, "approach"]]),
        _record(5, False, "unreachable", events=[[1.0, "open"]]),
        _record(6, False, "grasp_failed"), _record(7, False, "slipped"), _record(8, False, "no_motion"),
        _record(9, False, "stopped_short"), _record(10, False, "timeout"),
    ]
    classes = [failure_class(r) for r in records]
    assert classes[0] is None
    assert set(classes[1:]) == set(FAILURE_CLASSES)  # one trial per class, all of them
    summary = write_report(records, tmp_path, {"seed": 0, "prior": "none", "grasp": "site", "trials": 11, "runs": []})
    assert summary["unclassified"] == 0 and sum(summary["failures"].values()) == 10
    report = (tmp_path / "report.md").read_text()
    assert "* #5 left: **left the workspace**" in report and "RuntimeError: boom" in report
    assert (tmp_path / "outcomes.png").stat().st_size > 0 and (tmp_path / "failures.png").stat().st_size > 0
    assert json.loads((tmp_path / "summary.json").read_text())["successes"] == 1


def test_a_line_cut_short_by_an_interruption_is_dropped_and_another_campaigns_folder_refused(tmp_path):
    good = json.dumps(_record(0, True))
    (tmp_path / TRIALS_FILE).write_text(good + "\n" + good[:40])
    assert [r["index"] for r in read_records(tmp_path)] == [0]
    # Before appending, the cut line goes, so the next record starts a line of its own.
    _end_with_newline(tmp_path / TRIALS_FILE)
    with (tmp_path / TRIALS_FILE).open("a") as sink:
        sink.write(json.dumps(_record(1, True)) + "\n")
    assert [r["index"] for r in read_records(tmp_path)] == [0, 1]
    with pytest.raises(InputError, match="holds trials of another campaign"):
        run_campaign(1, tmp_path, seed=5, prior="none", grasp="site", workers=1, progress=False)


def test_the_progress_bar_counts_and_estimates(capsys):
    import io

    stream = io.StringIO()
    bar = ProgressBar(10, 2, 2, stream=stream, width=10)
    bar.update({"index": 2, "kind": "left", "success": False, "failure": "slipped"})
    line = stream.getvalue().strip().splitlines()[-1]
    assert line.startswith("[###.......] 3/10  ok 2  failed 1") and "last: #2 left slipped" in line


def test_bad_campaign_flags_give_one_line(capsys, tmp_path):
    assert main(["campaign", "--trials", "0", "--out", str(tmp_path)]) == 2
    assert "--trials must be at least 1" in capsys.readouterr().err
    assert main(["campaign", "--report-only", "--out", str(tmp_path / "empty")]) == 2
    assert "no trials in" in capsys.readouterr().err


#: Two drawers of campaign seed 9 (trial 4 and every sixth after it is a drawer): its quickest trials, a third
#: of a door's time (campaign seed 13's median wall time: 17 s for a drawer, 44-46 s for a door).
DRAWERS = [4, 10]
QUICK = {"seed": 9, "prior": "none", "grasp": "site", "foreign": False, "progress": False}


@pytest.mark.slow
def test_a_campaign_resumes_where_it_stopped(tmp_path):
    first = run_campaign(11, tmp_path, workers=1, indices=DRAWERS[:1], **QUICK)
    assert first["trials"] == 1
    second = run_campaign(11, tmp_path, workers=1, indices=DRAWERS, **QUICK)
    assert second["trials"] == 2 and [r["index"] for r in read_records(tmp_path)] == DRAWERS
    runs = json.loads((tmp_path / "runs.json").read_text())
    assert [r["new_trials"] for r in runs] == [1, 1]
    assert summarise(read_records(tmp_path))["unclassified"] == 0


@pytest.mark.slow
def test_the_same_trials_run_on_a_local_ray(tmp_path):
    pytest.importorskip("ray", reason="the ray package is not installed (the test extra installs it)")
    summary = run_campaign(11, tmp_path, ray_address="local", indices=DRAWERS, **QUICK)
    records = read_records(tmp_path)
    assert sorted(r["index"] for r in records) == DRAWERS and summary["trials"] == 2
    assert all(r.get("error") is None for r in records), [r.get("error") for r in records]
    # A trial is a function of its spec: the same trial under Ray and locally gives the same outcome.
    local = tmp_path / "local"
    run_campaign(11, local, workers=1, indices=DRAWERS[:1], **QUICK)
    ray_record = next(r for r in records if r["index"] == DRAWERS[0])
    local_record = read_records(local)[0]
    assert local_record["success"] == ray_record["success"]
    assert local_record["opened"] == pytest.approx(ray_record["opened"], abs=1e-9)


def test_a_second_stance_is_classed_by_what_its_own_approach_did_and_counted(tmp_path):
    first = [[1.0, "approach"], [2.0, "open"], [5.0, "failed: unreachable"], [5.0, "return"], [9.0, "done"]]
    stood = {"reason": None, "summary": "stood again for ..."}
    approach_failed = _record(0, False, "unreachable", events=first + [[9.0, "approach"], [12.0, "failed: unreachable"]],
                              second_stance=stood)
    left_again = _record(1, False, "unreachable", events=first + [[9.0, "approach"], [11.0, "open"]],
                         second_stance=stood)
    opened = _record(2, True, events=first + [[9.0, "approach"], [11.0, "open"], [20.0, "done"]], second_stance=stood)
    not_stood = _record(3, False, "unreachable", events=first[:3], second_stance={"reason": "no moving estimate"})
    no_grasp_pose = _record(4, False, "unreachable", events=first + [[9.0, "failed: unreachable"]], second_stance=stood)
    assert failure_class(approach_failed) == failure_class(no_grasp_pose) == "unreachable before the grasp"
    assert failure_class(left_again) == failure_class(not_stood) == "left the workspace"
    summary = write_report([approach_failed, left_again, opened, not_stood], tmp_path,
                           {"seed": 0, "prior": "none", "grasp": "site", "trials": 4, "runs": []})
    assert summary["second_stances"] == 3 and summary["second_stances_opened"] == 1
    assert "Stood again after the opening left the workspace (carried back, let go, moved, grasped again): 3 " \
           "trials, 1 of them opened." in (tmp_path / "report.md").read_text()


def test_a_push_after_the_opening_left_the_workspace_is_counted_and_a_failed_one_classed(tmp_path):
    first = [[1.0, "approach"], [2.0, "open"], [5.0, "failed: unreachable"], [5.0, "push: release"]]
    pushed = _record(0, True, events=first + [[9.0, "push: done"]],
                     push={"pushed": True, "summary": "push the flap 15 deg on ...: pushed 16 deg", "failure": None})
    pushed_short = _record(1, False, "unreachable", events=first + [[9.0, "push failed: the flap stopped"]],
                           push={"pushed": True, "summary": "...", "failure": "the flap stopped after 3 deg"})
    not_pushed = _record(2, False, "unreachable", events=first[:3], push={"pushed": False, "reason": "not a flap"})
    assert failure_class(pushed_short) == failure_class(not_pushed) == "left the workspace"
    summary = write_report([pushed, pushed_short, not_pushed], tmp_path,
                           {"seed": 0, "prior": "none", "grasp": "site", "trials": 3, "runs": []})
    assert summary["pushes"] == 2 and summary["pushes_opened"] == 1
    assert "Let go and pushed a flap on from above after the opening left the workspace: 2 trials, 1 of them " \
           "opened." in (tmp_path / "report.md").read_text()
