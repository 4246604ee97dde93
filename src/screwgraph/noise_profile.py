"""Measurement noise: the standard deviations the estimator assumes, and named sensor profiles."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from screwgraph.errors import InputError


@dataclass(frozen=True)
class MeasurementNoise:
    """Per-axis standard deviations of one grasp-pose measurement.

    Attributes:
        sigma_position_m: position noise, metres, each axis.
        sigma_rotation_rad: rotation noise, radians, each axis of the rotation vector.
    """

    sigma_position_m: float = 1e-3
    sigma_rotation_rad: float = float(np.deg2rad(0.5))

    def __post_init__(self):
        for name in ("sigma_position_m", "sigma_rotation_rad"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                raise InputError(f"{name} must be a positive finite number; got {value!r}")


#: The hand-guiding experiment's two noise profiles (issue 2): joint encoders through forward
#: kinematics, and a noisier tracker.
NOISE_PROFILES: dict[str, MeasurementNoise] = {
    "encoder": MeasurementNoise(1e-4, float(np.deg2rad(0.05))),
    "noisy": MeasurementNoise(1e-3, float(np.deg2rad(0.5))),
}


def noise_profile(name: str) -> MeasurementNoise:
    """The named profile; raises InputError listing the known names."""
    try:
        return NOISE_PROFILES[name]
    except KeyError:
        raise InputError(f"unknown noise profile {name!r}; choose one of {sorted(NOISE_PROFILES)}") from None
