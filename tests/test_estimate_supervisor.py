"""The supervisor's check before the opening stops (control/estimate_supervisor.py)."""

from types import SimpleNamespace

import numpy as np
import pytest

from screwgraph.control.estimate_supervisor import EstimateSupervisor
from screwgraph.control.opening_config import OpeningConfig
from screwgraph.errors import InputError
from screwgraph.screw import JointType

SLIDE_X = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0])


class _Estimator:
    """An online estimator stand-in: its estimate, its measured positions, and what a batch re-solve says."""

    def __init__(self, positions, joint_type, p_type, batch_type):
        self.positions, self.solves = np.asarray(positions, float), 0
        self._estimate = SimpleNamespace(joint_type=joint_type, type_probabilities={joint_type: p_type})
        self._batch = SimpleNamespace(joint_type=batch_type, type_probabilities={batch_type: 0.99})

    def estimate(self, covariance=True):
        return self._estimate

    @property
    def n_measurements(self):
        return len(self.positions)

    def trajectory(self):
        return SimpleNamespace(positions_world=self.positions)

    def solve_batch(self):
        self.solves += 1
        return self._batch


def _line(n=20, travel_m=0.05):
    return np.column_stack([np.linspace(0.0, travel_m, n), np.zeros(n), np.zeros(n)])


def _arc(n=20, radius_m=0.13, angle_rad=0.4):
    a = np.linspace(0.0, angle_rad, n)
    return np.column_stack([radius_m * np.sin(a), radius_m * (1.0 - np.cos(a)), np.zeros(n)])


def test_an_unsure_estimate_is_re_solved_before_stopping_even_when_it_explains_the_path():
    """Seed 15 #345: a prismatic estimate at 0.53 whose chord missed a short arc by millimetres."""
    estimator = _Estimator(_arc(radius_m=0.13, angle_rad=0.4), JointType.PRISMATIC, 0.53, JointType.REVOLUTE)
    chord = _arc(radius_m=0.13, angle_rad=0.4)[-1]
    xi = np.r_[np.zeros(3), chord / np.linalg.norm(chord)]
    event = EstimateSupervisor(OpeningConfig()).check_before_stop(estimator, xi)
    assert estimator.solves == 1
    assert event == ("re-solve before stopping: the prismatic estimate had a probability of only 0.53; revolute now, "
                     "opening on")


def test_a_sure_estimate_that_explains_the_path_is_not_re_solved():
    estimator = _Estimator(_line(), JointType.PRISMATIC, 0.95, JointType.REVOLUTE)
    assert EstimateSupervisor(OpeningConfig()).check_before_stop(estimator, SLIDE_X) is None
    assert estimator.solves == 0


def test_an_estimate_that_misses_the_path_is_re_solved_and_the_opening_goes_on_only_if_the_type_changed():
    arc = _arc(radius_m=0.4, angle_rad=0.8)  # 32 cm of a door's arc: its chord misses it by centimetres
    estimator = _Estimator(arc, JointType.PRISMATIC, 0.99, JointType.REVOLUTE)
    event = EstimateSupervisor(OpeningConfig()).check_before_stop(estimator, SLIDE_X)
    assert estimator.solves == 1
    assert event.startswith("re-solve before stopping: the prismatic estimate missed the path by ")
    same = _Estimator(_line(), JointType.PRISMATIC, 0.5, JointType.PRISMATIC)
    assert EstimateSupervisor(OpeningConfig()).check_before_stop(same, SLIDE_X) is None
    assert same.solves == 1  # re-solved, but nothing changed: stop


def test_the_check_before_stopping_runs_once_and_not_when_closing_or_switched_off():
    supervisor = EstimateSupervisor(OpeningConfig())
    estimator = _Estimator(_line(), JointType.PRISMATIC, 0.5, JointType.REVOLUTE)
    assert supervisor.check_before_stop(estimator, SLIDE_X) is not None
    assert supervisor.check_before_stop(estimator, SLIDE_X) is None and estimator.solves == 1
    for config in (OpeningConfig(resolve_on_mismatch=False), OpeningConfig(close_after_opening=True)):
        estimator = _Estimator(_line(), JointType.PRISMATIC, 0.5, JointType.REVOLUTE)
        assert EstimateSupervisor(config).check_before_stop(estimator, SLIDE_X) is None and estimator.solves == 0


def test_an_opening_that_ends_at_the_workspace_edge_is_re_solved_once_and_says_when_the_type_changed():
    """Seed 16 #254: the online estimate said prismatic at probability 1 where a batch solve said revolute."""
    estimator = _Estimator(_arc(), JointType.PRISMATIC, 1.0, JointType.REVOLUTE)
    supervisor = EstimateSupervisor(OpeningConfig())
    assert supervisor.resolve_at_workspace_edge(estimator) == \
        "re-solve at the workspace's edge: the prismatic estimate is revolute now"
    assert supervisor.resolve_at_workspace_edge(estimator) is None and estimator.solves == 1
    # The same type after the re-solve: re-solved (what comes next plans with it), nothing to say.
    same = _Estimator(_arc(), JointType.REVOLUTE, 1.0, JointType.REVOLUTE)
    assert EstimateSupervisor(OpeningConfig()).resolve_at_workspace_edge(same) is None and same.solves == 1
    # Too few measurements to solve, or the supervisor switched off: nothing is solved.
    few = _Estimator(_arc(n=2), JointType.PRISMATIC, 1.0, JointType.REVOLUTE)
    off = _Estimator(_arc(), JointType.PRISMATIC, 1.0, JointType.REVOLUTE)
    assert EstimateSupervisor(OpeningConfig()).resolve_at_workspace_edge(few) is None
    assert EstimateSupervisor(OpeningConfig(resolve_on_mismatch=False)).resolve_at_workspace_edge(off) is None
    assert few.solves == 0 and off.solves == 0


@pytest.mark.parametrize("value", [-0.1, 1.5, float("nan"), "high"])
def test_a_bad_stop_check_probability_is_refused(value):
    with pytest.raises(InputError, match="OpeningConfig.stop_check_probability must be a probability from 0 to 1"):
        OpeningConfig(stop_check_probability=value)
