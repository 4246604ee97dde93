"""Tests of the trial pictures: the GIF writer and the estimate-over-time plot."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from screwgraph.errors import InputError
from screwgraph.trials.trial_pictures import (
    axis_error_deg,
    plot_estimate_history,
    write_gif,
)


def test_gif_has_every_frame(tmp_path):
    frames = [np.full((24, 32, 3), 40 * i, dtype=np.uint8) for i in range(5)]
    path = write_gif(frames, tmp_path / "trial.gif", fps=10)
    with Image.open(path) as gif:
        assert gif.n_frames == 5 and gif.size == (32, 24)


@pytest.mark.parametrize("frames,name,match", [
    ([np.zeros((4, 4, 3), np.uint8)], "trial.mp4", "ending in .gif"),
    ([], "trial.gif", "no frames"),
])
def test_gif_bad_input_raises_input_error(tmp_path, frames, name, match):
    with pytest.raises(InputError, match=match):
        write_gif(frames, tmp_path / name)


def test_axis_error_is_sign_free_and_nan_across_types():
    hinge = np.r_[0.0, 0.0, 1.0, 0.2, 0.0, 0.0]
    tilted = np.r_[0.0, np.sin(0.1), np.cos(0.1), 0.0, 0.0, 0.0]
    assert axis_error_deg(-hinge, hinge) == pytest.approx(0.0, abs=1e-6)
    assert axis_error_deg(tilted, hinge) == pytest.approx(np.degrees(0.1), rel=1e-9)
    assert np.isnan(axis_error_deg(np.r_[0, 0, 0, 1.0, 0, 0], hinge))


def test_estimate_plot_is_written(tmp_path):
    truth = np.r_[0.0, 0.0, 1.0, 0.0, -0.5, 0.0]
    history = [{"t": 0.1 * k, "joint_type": "prismatic" if k < 5 else "revolute",
                "twist": np.r_[0.0, 0.05 * k, 1.0, 0.0, -0.5, 0.0].tolist(),
                "type_probabilities": {"revolute": k / 10, "prismatic": 1 - k / 10, "rigid": 0.0}}
               for k in range(10)]
    path = plot_estimate_history(history, truth, "revolute", tmp_path / "estimate.png",
                                 opening=[(0.1 * k, 0.05 * k) for k in range(10)])
    assert path.stat().st_size > 10_000
