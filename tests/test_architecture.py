"""The package's layers (pyproject.toml's import-linter contracts) hold, and break when a forbidden import is added.

The second half copies the package into a temporary folder, adds one forbidden import to the copy, and runs
the same contracts on it: each must then fail and name the import, so the check in CI can fail.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = ("import sys; from importlinter.cli import lint_imports; "
        "raise SystemExit(lint_imports(config_filename='pyproject.toml', limit_to_contracts=tuple(sys.argv[1:]), "
        "no_cache=True, no_logo=True))")


def _lint(root: Path, *contract_ids: str) -> subprocess.CompletedProcess:
    """Run the contracts ``contract_ids`` (default: all) of ``root/pyproject.toml`` on the package under
    ``root/src``."""
    env = {**os.environ, "PYTHONPATH": str(root / "src")}
    return subprocess.run([sys.executable, "-c", LINT, *contract_ids], cwd=root, env=env, capture_output=True,
                          text=True, timeout=120)


def test_every_layer_contract_is_kept():
    result = _lint(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout


# (module of the copy that gains the import, the import line, the id of the contract that must break, the
# import it must name)
FORBIDDEN = [
    ("estimation/online_estimator.py", "from screwgraph.world import sim_world",
     "no-simulator", "screwgraph.estimation.online_estimator -> screwgraph.world.sim_world"),
    ("perception/flow_network.py", "from screwgraph.flow_training import flow_dataset",
     "no-simulator", "screwgraph.perception.flow_network -> screwgraph.flow_training.flow_dataset"),
    ("perception/vision_prior.py", "from screwgraph.control import opening_schedule",
     "layers", "screwgraph.perception.vision_prior -> screwgraph.control.opening_schedule"),
    ("estimation/batch_estimator.py", "import mujoco",
     "estimation-deps", "screwgraph.estimation.batch_estimator -> mujoco"),
    ("screw.py", "from screwgraph.estimation import articulation_estimate",
     "layers", "screwgraph.screw -> screwgraph.estimation.articulation_estimate"),
    ("experiments/hand_guiding_scoring.py", "from screwgraph.experiments import hand_guiding_report",
     "acyclic", "hand_guiding_report"),
]


@pytest.mark.parametrize("module, line, contract, chain", FORBIDDEN, ids=[f[0] for f in FORBIDDEN])
def test_a_forbidden_import_breaks_its_contract(tmp_path, module, line, contract, chain):
    shutil.copytree(ROOT / "src" / "screwgraph", tmp_path / "src" / "screwgraph",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pt", "*.csv"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tmp_path / "src" / "screwgraph" / module
    target.write_text(target.read_text() + f"\n{line}  # added by the test\n")
    assert _lint(tmp_path).returncode != 0
    result = _lint(tmp_path, contract)
    output = result.stdout + result.stderr
    assert result.returncode != 0 and "1 broken" in output, output
    assert chain in output, output
