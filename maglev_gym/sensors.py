"""Sensor suite: what is measured, its noise and its range.

Readings are taken at the end of each control period from the true state:

=========  ======  =============================  ==================  ===============
index      name    quantity                       default noise std   range (clipped)
=========  ======  =============================  ==================  ===============
0          gap     air gap G, absolute            1.5e-4 m            [-0.01, 0.06] m
1          flux    flux density B                 0.01 T              [-3, 3] T
2          current coil current I                 0.1 A               [-100, 100] A
3          accel   carriage acceleration zddot    0.01 m/s^2          [-100, 100] m/s^2
=========  ======  =============================  ==================  ===============

The accelerometer (index 3) is optional and off by default.

**Noise defaults.** The source gives no sensor noise figures; its Kalman
filter's measurement covariance is "the square of 1 % of that signal's peak in
the deterministic response" (docs/model.md §8.2). We use the same rule for the
sensors themselves, taking 1 % of the nominal operating value (the peaks are
close to it): 0.01 * G_o, 0.01 * B_o, 0.01 * I_o. Noise is white, Gaussian,
independent per sensor and per sample. Set any std to 0 for noiseless sensors; a std
above :data:`NOISE_RANGE_FRACTION` of the sensor's range is refused.

**Range.** Every reading is clipped to its sensor's measuring range (a real
transducer saturates), so observations always lie in the observation space,
also under faults such as a large bias. The ranges are wide enough that a
healthy reading of a suspended carriage never reaches them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from maglev_gym._spec import spec_from_dict
from maglev_gym.errors import MaglevGymError

__all__ = ["SENSOR_NAMES", "SENSOR_UNITS", "NOISE_RANGE_FRACTION", "SensorSpec", "SensorError"]

SENSOR_NAMES: tuple[str, ...] = ("gap", "flux", "current", "accel")
SENSOR_UNITS: dict[str, str] = {"gap": "m", "flux": "T", "current": "A", "accel": "m/s^2"}


NOISE_RANGE_FRACTION: float = 0.1
"""Largest plausible noise std as a fraction of the sensor's range ``high - low`` (7 mm for the
gap sensor, 0.6 T flux, 20 A current, 20 m/s^2 acceleration; the defaults are 1 % of the
operating values). A noisier sensor reads mostly noise and clipping at its range ends: its
noise is of the order of the quantity it measures (the gap's 15 mm)."""


class SensorError(MaglevGymError, ValueError):
    """A sensor specification is invalid."""


@dataclass(frozen=True)
class SensorSpec:
    """Noise and range of the sensor suite.

    Attributes:
        gap_noise: Std of the gap sensor's white noise [m].
        flux_noise: Std of the flux (Hall) sensor's white noise [T].
        current_noise: Std of the current sensor's white noise [A].
        accel_noise: Std of the accelerometer's white noise [m/s^2].
        accelerometer: Whether the accelerometer reading is appended to the
            observation.
        gap_range, flux_range, current_range, accel_range: ``(low, high)``
            measuring range of each sensor; readings are clipped to it.
    """

    gap_noise: float = 1.5e-4
    flux_noise: float = 0.01
    current_noise: float = 0.1
    accel_noise: float = 0.01
    accelerometer: bool = False
    gap_range: tuple[float, float] = (-0.01, 0.06)
    flux_range: tuple[float, float] = (-3.0, 3.0)
    current_range: tuple[float, float] = (-100.0, 100.0)
    accel_range: tuple[float, float] = (-100.0, 100.0)

    def __post_init__(self) -> None:
        for name in SENSOR_NAMES:
            std = getattr(self, f"{name}_noise")
            if isinstance(std, bool) or not isinstance(std, (int, float, np.floating)):
                raise SensorError(f"sensors.{name}_noise must be a number, got {std!r}")
            if not (math.isfinite(std) and std >= 0):
                raise SensorError(f"sensors.{name}_noise = {std!r} must be finite and >= 0")
            object.__setattr__(self, f"{name}_noise", float(std))
            lo, hi = getattr(self, f"{name}_range")
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise SensorError(
                    f"sensors.{name}_range = {(lo, hi)!r} must be finite with low < high"
                )
            object.__setattr__(self, f"{name}_range", (float(lo), float(hi)))
            high = NOISE_RANGE_FRACTION * (hi - lo)
            if std > high:
                raise SensorError(
                    f"sensors.{name}_noise = {std!r} {SENSOR_UNITS[name]} is implausible; "
                    f"allowed: 0 .. {high:g} {SENSOR_UNITS[name]} ({NOISE_RANGE_FRACTION:g} x "
                    f"the sensor's range {(float(lo), float(hi))}; docs/model.md, plausibility "
                    "bounds)")
        if not isinstance(self.accelerometer, (bool, np.bool_)):
            raise SensorError(f"sensors.accelerometer must be a bool, got {self.accelerometer!r}")

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the sensors in the observation, in order."""
        return SENSOR_NAMES if self.accelerometer else SENSOR_NAMES[:3]

    @property
    def n(self) -> int:
        """Number of sensors in the observation."""
        return len(self.names)

    @property
    def noise_std(self) -> np.ndarray:
        """Noise std per observed sensor, shape (n,)."""
        return np.array([getattr(self, f"{s}_noise") for s in self.names])

    @property
    def low(self) -> np.ndarray:
        """Lower range per observed sensor."""
        return np.array([getattr(self, f"{s}_range")[0] for s in self.names])

    @property
    def high(self) -> np.ndarray:
        """Upper range per observed sensor."""
        return np.array([getattr(self, f"{s}_range")[1] for s in self.names])

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-friendly)."""
        # every field is a scalar or a tuple of floats: no recursive copy (dataclasses.asdict)
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any] | SensorSpec | None) -> SensorSpec:
        """Build from a dict (``None``: defaults), rejecting unknown keys."""
        if isinstance(data, dict):  # JSON gives ranges as lists
            data = {k: (tuple(v) if k.endswith("_range") else v) for k, v in data.items()}
        return spec_from_dict(cls, data, SensorError, "sensor")
