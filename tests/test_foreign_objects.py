"""Other projects' articulated objects, as their files are, opened given only a point on the handle.

The objects and where they come from: :mod:`screwgraph.world.registry_objects`. Each test skips, naming the package,
when that package is not installed.
"""

from __future__ import annotations

import numpy as np
import pytest

from foreign_objects import FOREIGN_OBJECTS, foreign_object_file
from screwgraph.trials.open_trial import run_trial
from screwgraph.trials.trial_config import TrialConfig
from screwgraph.world.handle_point import locate_handle

IDS = [obj.id for obj in FOREIGN_OBJECTS]


@pytest.mark.parametrize("obj", FOREIGN_OBJECTS, ids=IDS)
def test_the_point_finds_the_part_and_joint_the_authors_named(obj, tmp_path):
    path = foreign_object_file(obj, tmp_path)
    (kind, value), = obj.handle.items()
    mark = locate_handle(path, **{"site" if kind == "handle_site" else "point": value})
    assert mark.joint_name == obj.joint
    assert abs(mark.normal_obj[2]) < 0.1  # these fronts all face sideways
    assert mark.handle_shape == "bar"


@pytest.mark.slow
@pytest.mark.parametrize("prior", ["none", "network"])
@pytest.mark.parametrize("obj", FOREIGN_OBJECTS, ids=IDS)
def test_it_opens_from_the_point_alone(obj, prior, tmp_path):
    result = run_trial(TrialConfig(object_file=foreign_object_file(obj, tmp_path), prior=prior, **obj.handle))
    assert result.success, (result.failure, result.events[-3:])
    assert result.joint_type_true == obj.joint_type and result.joint_type_est == obj.joint_type
    assert result.limit_violations == 0 and result.velocity_violations == 0 and not result.slipped
    assert result.grasp["source"] == "view" and result.grasp["centre_error_m"] < 0.07
    if prior == "network":
        assert result.vision is not None and result.vision.get("failure") is None, result.vision
    assert np.isfinite(result.tangent_similarity) and result.tangent_similarity > 0.95
