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
        sigma_rotation_rad: rotation noise, radians: one number for every axis of the rotation vector, or
            three, about the measured frame's own x, y and z. A grasp that holds the part firmly about
            one axis only is three numbers: the trials' parallel gripper on a round bar holds the
            rotation about its approach axis z, while the bar can turn between the pads about its own
            axis x and about the closing axis y (see ``TrialConfig.measurement_noise``).
    """

    sigma_position_m: float = 1e-3
    sigma_rotation_rad: float | tuple[float, float, float] = float(np.deg2rad(0.5))

    def __post_init__(self):
        value = self.sigma_position_m
        if not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0.0:
            raise InputError(f"sigma_position_m must be a positive finite number; got {value!r}")
        rotation = self.sigma_rotation_rad
        values = np.asarray(rotation, dtype=float) if isinstance(rotation, (int, float, tuple, list, np.ndarray)) \
            else np.array([np.nan])
        if values.shape not in ((), (3,)) or not np.all(np.isfinite(values)) or np.any(values <= 0.0):
            raise InputError("sigma_rotation_rad must be a positive finite number, or three (about x, y, z); "
                             f"got {rotation!r}")
        # Stored as a float or a tuple, so that the noise stays hashable (graph settings are cached on it).
        object.__setattr__(self, "sigma_rotation_rad", float(values) if values.shape == () else tuple(map(float, values)))

    @property
    def rotation_sigmas_rad(self) -> np.ndarray:
        """The rotation noise about the measured frame's x, y and z, radians, shape (3,)."""
        return np.broadcast_to(np.asarray(self.sigma_rotation_rad, dtype=float), (3,)).copy()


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
