"""The package root's public API: every name resolves to its defining module's object, lazily, and the
README's library example runs as written."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

import screwgraph

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", sorted(screwgraph._PUBLIC))
def test_public_name_is_the_object_of_its_defining_module(name):
    module = importlib.import_module(screwgraph._PUBLIC[name])
    assert getattr(screwgraph, name) is getattr(module, name)
    assert name in dir(screwgraph) and name in screwgraph.__all__


def test_all_lists_exactly_the_public_names():
    assert sorted(screwgraph.__all__) == sorted([*screwgraph._PUBLIC, "__version__"])


def test_import_screwgraph_loads_no_heavy_library():
    code = ("import sys, screwgraph; "
            "print(','.join(m for m in ('gtsam', 'numpy', 'torch', 'mujoco', 'scipy') if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == ""


def test_unknown_name_raises_attribute_error_naming_it():
    with pytest.raises(AttributeError, match="no attribute 'estimate_joint'"):
        screwgraph.estimate_joint  # noqa: B018


def test_readme_library_example_runs():
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    assert blocks, "README has no python example"
    result = subprocess.run([sys.executable, "-c", blocks[0]], cwd=ROOT, capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().splitlines()[-1] == "JointType.REVOLUTE"
