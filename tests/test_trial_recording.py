"""``screwgraph open --record PATH.rrd``: a trial for the rerun viewer, and what it draws for a twist."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from screwgraph.cli import main
from screwgraph.errors import InputError
from screwgraph.screw import JointType, twist_from_joint
from screwgraph.trials.trial_recording import SLIDE_ARROW_M, TrialRecording, axis_segment


def test_a_hinge_is_drawn_along_its_axis_centred_on_the_handles_foot():
    xi = twist_from_joint(JointType.REVOLUTE, [0, 0, 1], [1.0, 2.0, 0.0])
    start, end = axis_segment(xi, [1.5, 2.0, 0.7], half_length_m=0.4)
    np.testing.assert_allclose((start + end) / 2, [1.0, 2.0, 0.7], atol=1e-12)
    np.testing.assert_allclose(end - start, [0, 0, 0.8], atol=1e-12)


def test_a_slide_is_drawn_as_an_arrow_from_the_handle():
    xi = twist_from_joint(JointType.PRISMATIC, [0, 3, 0])
    start, end = axis_segment(xi, [1.0, 2.0, 0.7])
    np.testing.assert_allclose(start, [1.0, 2.0, 0.7])
    np.testing.assert_allclose(end - start, [0, SLIDE_ARROW_M, 0], atol=1e-12)


def test_a_recording_must_be_an_rrd_file(tmp_path):
    with pytest.raises(InputError, match="give a path ending in .rrd"):
        TrialRecording(tmp_path / "trial.mp4")


def test_without_rerun_the_error_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)
    with pytest.raises(InputError, match=r"--record needs the rerun-sdk package: pip install 'screwgraph\[record\]'"):
        TrialRecording(tmp_path / "trial.rrd")


@pytest.mark.slow
def test_open_records_the_cloud_flow_prior_estimate_and_tcp_path(tmp_path, capsys):
    pytest.importorskip("rerun", reason="rerun-sdk is not installed (the test extra installs it)")
    path = tmp_path / "trial.rrd"
    assert main(["open", "--door", "3", "--prior", "network", "--record", str(path)]) == 0
    assert f"wrote {path}" in capsys.readouterr().out
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    assert rerun is not None, "the rerun-sdk package installs the rerun command beside python"
    printed = subprocess.run([rerun, "rrd", "print", str(path)], capture_output=True, text=True, check=True,
                             env={**os.environ, "RERUN_ANALYTICS": "0"}).stdout
    for entity in ("/camera/image", "/camera/depth", "/camera/mask", "/world/cloud", "/world/flow",
                   "/world/prior_axis", "/world/estimate/axis", "/estimate/p_revolute", "/world/true_axis",
                   "/world/grasp", "/world/tcp", "/world/tcp_path", "/world/base"):
        assert f" - {entity} " in printed, entity
