"""The requirements of docs/model.md §7 (source Table I) and the check of figures against them."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from baselines.analysis.common import TWO_PI, AnalysisError

__all__ = ["Requirements", "check_requirements", "check_noise_voltage"]


@dataclass(frozen=True)
class Requirements:
    """docs/model.md §7 limits (source Table I), configurable.

    Attributes:
        zddot_rms_max: RMS vertical acceleration [m/s^2] (stochastic).
        gap_rms_max: RMS air-gap variation [m] (stochastic).
        gap_peak_max: Peak air-gap deviation [m] (deterministic).
        u_peak_max: Peak control effort ``|u - u_o|`` [V] (deterministic).
        settling_max: Settling time [s] (deterministic).
        pm_min, pm_max: Outer loop phase margin bounds [deg].
        inner_bw_min, inner_bw_max: Inner (flux) loop bandwidth bounds.
        outer_bw_max: Outer (gap) loop bandwidth bound.
        bandwidth_unit: ``"Hz"`` or ``"rad/s"`` (unit of the bandwidth bounds).
        bandwidth_measure: ``"crossover"`` (loop gain crossover) or ``"-3dB"``
            (closed-loop -3 dB bandwidth).
        u_noise_max: RMS control voltage driven by the sensor noise alone [V]
            (``u_noise_rms``). Not a Table I row: the source's section VI
            ("the maximum level of the noise is restricted to around 25 V rms").
            Checked by :func:`check_noise_voltage`, not by
            :func:`check_requirements` (whose keys are Table I's); ``inf``
            disables it.
    """

    zddot_rms_max: float = 0.5
    gap_rms_max: float = 5e-3
    gap_peak_max: float = 7.5e-3
    u_peak_max: float = 300.0
    settling_max: float = 3.0
    pm_min: float = 35.0
    pm_max: float = 45.0
    inner_bw_min: float = 50.0
    inner_bw_max: float = 100.0
    outer_bw_max: float = 10.0
    bandwidth_unit: str = "Hz"
    bandwidth_measure: str = "crossover"
    u_noise_max: float = 25.0

    def __post_init__(self) -> None:
        if not (isinstance(self.u_noise_max, (int, float)) and self.u_noise_max > 0):
            raise AnalysisError(f"u_noise_max = {self.u_noise_max!r} V must be > 0")
        if self.bandwidth_unit not in ("Hz", "rad/s"):
            raise AnalysisError(
                f"bandwidth_unit {self.bandwidth_unit!r} unknown; allowed: ('Hz', 'rad/s')")
        if self.bandwidth_measure not in ("crossover", "-3dB"):
            raise AnalysisError(f"bandwidth_measure {self.bandwidth_measure!r} unknown; "
                                "allowed: ('crossover', '-3dB')")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict."""
        return asdict(self)


def check_requirements(figures: dict[str, Any], requirements: Requirements | None = None
                       ) -> dict[str, tuple[Any, Any, Any]]:
    """Compare figures (from :func:`analyse` or :func:`figures_batch`) to the limits.

    Returns:
        ``{name: (value, limit, met)}``; ``limit`` is a float (upper bound) or a
        ``(low, high)`` tuple. Works elementwise on batched arrays.
    """
    r = requirements or Requirements()
    scale = 1.0 if r.bandwidth_unit == "Hz" else TWO_PI
    key = "crossover_hz" if r.bandwidth_measure == "crossover" else "bw3db_hz"
    inner = np.asarray(figures[f"inner_{key}"]) * scale
    outer = np.asarray(figures[f"outer_{key}"]) * scale
    res: dict[str, tuple[Any, Any, Any]] = {}

    def upper(name: str, value: Any, lim: float) -> None:
        value = np.asarray(value, dtype=float)
        met = value < lim
        res[name] = (_unwrap(value), lim, _unwrap(met))

    def band(name: str, value: Any, lo: float, hi: float) -> None:
        value = np.asarray(value, dtype=float)
        met = (value > lo) & (value < hi)
        res[name] = (_unwrap(value), (lo, hi), _unwrap(met))

    upper("zddot_rms", figures["zddot_rms"], r.zddot_rms_max)
    upper("gap_rms", figures["gap_rms"], r.gap_rms_max)
    upper("gap_peak", figures["gap_peak"], r.gap_peak_max)
    upper("u_peak", figures["u_peak"], r.u_peak_max)
    upper("settling_time", figures["settling_time"], r.settling_max)
    band("phase_margin", figures["pm"], r.pm_min, r.pm_max)
    band("inner_bandwidth", inner, r.inner_bw_min, r.inner_bw_max)
    upper("outer_bandwidth", outer, r.outer_bw_max)
    return res


def check_noise_voltage(u_noise_rms: Any, requirements: Requirements | None = None
                        ) -> tuple[Any, float, Any]:
    """``(value, limit, met)`` of the noise-driven voltage ``u_noise_rms`` [V] against
    :attr:`Requirements.u_noise_max` (strict, like :func:`check_requirements`; elementwise)."""
    r = requirements or Requirements()
    value = np.asarray(u_noise_rms, dtype=float)
    return _unwrap(value), float(r.u_noise_max), _unwrap(value < r.u_noise_max)


def _unwrap(x: np.ndarray) -> Any:
    return x.item() if x.ndim == 0 else x
