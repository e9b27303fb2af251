"""FDI thresholds (the calibrated file) and the analytic-redundancy gap (:mod:`baselines.fdi`).

:class:`FDIThresholds`: the residual tests' thresholds, smoothing time
constants and persistence, read from the calibration file
``baselines/data/fdi_thresholds.json`` (:data:`THRESHOLDS_PATH`, written by
:mod:`baselines.calibrate_fdi`). :func:`calculated_gap`: the magnet-law gap
``G_o B_o I / (I_o B)`` the residuals compare with the measured and estimated
gaps (the compiled kernel, :mod:`baselines.fdi.kernel`, computes the same
per env and step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from maglev_gym.errors import MaglevGymError
from maglev_gym.io import read_json_object
from maglev_gym.params import EMSParams

__all__ = [
    "FDIError",
    "FDIThresholds",
    "THRESHOLDS_PATH",
    "calculated_gap",
    "check_count",
    "check_positive",
]

THRESHOLDS_PATH = Path(__file__).parent.with_name("data") / "fdi_thresholds.json"
"""Default thresholds file (written by :mod:`baselines.calibrate_fdi`)."""


class FDIError(MaglevGymError, ValueError):
    """Invalid FDI configuration, thresholds or thresholds file."""


def check_positive(name: str, v: Any, unit: str) -> float:
    """``v`` as a float; :class:`FDIError` unless a finite number > 0 (``unit`` for the message)."""
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        raise FDIError(f"{name} must be a number [{unit}], got {v!r}")
    v = float(v)
    if not (math.isfinite(v) and v > 0):
        raise FDIError(f"{name} = {v!r} [{unit}] must be finite and > 0")
    return v


def check_count(name: str, v: Any) -> int:
    """``v`` as an int; :class:`FDIError` unless an integer in [1, 100000]."""
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 1 <= v <= 100000:
        raise FDIError(f"{name} = {v!r} must be an integer in [1, 100000]")
    return int(v)


@dataclass(frozen=True)
class FDIThresholds:
    """Detection thresholds, filters and persistence.

    Attributes:
        h_me: Threshold on the smoothed ``g_m - g_e`` [m].
        h_mc: Threshold on the smoothed ``g_m - g_c`` [m].
        h_ec: Threshold on the smoothed ``g_e - g_c`` [m].
        h_u: Threshold on the smoothed coil-circuit residual [V].
        tau_gap: Smoothing time constant of the gap residuals [s].
        tau_u: Smoothing time constant of the circuit residual [s].
        persistence: Consecutive samples above threshold for the gap tests.
        persistence_u: Consecutive samples above threshold for the circuit test.
    """

    h_me: float = 1.0e-3
    h_mc: float = 1.0e-3
    h_ec: float = 1.0e-3
    h_u: float = 5.0
    tau_gap: float = 5e-3
    tau_u: float = 0.2
    persistence: int = 5
    persistence_u: int = 20

    def __post_init__(self) -> None:
        for n, unit in (("h_me", "m"), ("h_mc", "m"), ("h_ec", "m"), ("h_u", "V"),
                        ("tau_gap", "s"), ("tau_u", "s")):
            v = check_positive(f"FDIThresholds.{n}", getattr(self, n), unit)
            object.__setattr__(self, n, v)
        for n in ("persistence", "persistence_u"):
            object.__setattr__(self, n, check_count(f"FDIThresholds.{n}", getattr(self, n)))

    def to_dict(self) -> dict[str, float | int]:
        """Plain dict of the fields."""
        return {n: getattr(self, n) for n in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FDIThresholds:
        """Build from a dict holding a subset of the fields (unknown keys are an error)."""
        if not isinstance(data, dict):
            raise FDIError(f"thresholds must be a dict, got {type(data).__name__}")
        unknown = sorted(set(data) - set(cls.__dataclass_fields__))
        if unknown:
            raise FDIError(
                f"unknown threshold key(s) {unknown}; allowed: {sorted(cls.__dataclass_fields__)}"
            )
        return cls(**data)

    @classmethod
    def load(cls, path: str | Path = THRESHOLDS_PATH) -> FDIThresholds:
        """Read the ``"thresholds"`` entry of a calibration file.

        Raises:
            FDIError: missing or unreadable file, or bad content.
        """
        path = Path(path)
        th = read_json_object(path, "FDI thresholds file", FDIError, key="thresholds")
        try:
            return cls.from_dict(th)
        except FDIError as exc:
            raise FDIError(f"FDI thresholds file {str(path)!r}: {exc}") from exc

    @classmethod
    def default(cls) -> FDIThresholds:
        """The calibrated thresholds if the data file exists, else the class defaults."""
        if THRESHOLDS_PATH.is_file():
            return cls.load(THRESHOLDS_PATH)
        return cls()


def calculated_gap(current: Any, flux: Any, params: EMSParams | None = None,
                   b_min: float = 0.05, gap_clip: float = 0.1) -> np.ndarray:
    """Gap from current and flux by the ideal magnet law, ``G_o B_o I / (I_o B)`` [m].

    Args:
        current: Coil current reading(s) [A].
        flux: Flux density reading(s) [T].
        params: Plant parameters (``G_o``, ``B_o``, ``I_o``).
        b_min: Flux [T] at or below which (or non-finite) the result is ``gap_clip``.
        gap_clip: The result is clipped to ``[-gap_clip, gap_clip]`` [m].

    Returns:
        Absolute calculated gap, broadcast shape of the inputs, always finite.
    """
    p = params or EMSParams()
    i = np.asarray(current, dtype=float)
    b = np.asarray(flux, dtype=float)
    ok = np.isfinite(i) & np.isfinite(b) & (b > b_min)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.where(ok, (p.G_o * p.B_o / p.I_o) * i / np.where(ok, b, 1.0), gap_clip)
    return np.clip(g, -gap_clip, gap_clip)
