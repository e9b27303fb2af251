"""The learned detector's per-step inputs and targets, defined once.

Both the dataset (:mod:`training.fdi.data`, columns stored per step) and the
deployed detector (:mod:`training.fdi.policy`, the FDI's signals of the
running loop) build the feature matrix with :func:`feature_matrix` from the
same named columns, so training and deployment cannot drift apart.

**Columns** (:data:`SIGNAL_COLUMNS`; names of
:meth:`baselines.fdi.FaultTolerantGap.signals`, plus ``u_prev``, the voltage
the controller applied over the last period, which the FDI's circuit
residuals used, and the flux and current readings).

**Features** (:data:`FEATURES`, in this order; deviations from the operating
point, before the per-feature normalisation fitted on the training split):

========================  =======================================================
``r_me``, ``r_mc``,       unsmoothed gap residuals: measured - estimated,
``r_ec``                  measured - calculated, estimated - calculated [mm]
``s_me``, ``s_mc``,       the FDI's smoothed gap residuals [mm]
``s_ec``
``s_u``, ``s_ub``,        the coil-circuit residual and its flux-free and
``s_ui``                  current-free variants [V]
``gap``                   measured gap (the FDI's cleaned reading) - ``G_o`` [mm]
``flux``, ``current``     flux [T] and current [A] readings - ``B_o``, ``I_o``
                          (an invalid, i.e. non-finite, reading reads 0: the
                          FDI's rule 0 isolates its sensor anyway)
``u``                     ``u_prev - u_o`` [V / 10]
``dR``                    online coil-resistance estimate - ``R`` [ohm]
========================  =======================================================

**Targets** (:data:`CLASSES`): per sensor (:data:`SENSORS`), ``0`` healthy or
the env's fault type code (:func:`maglev_gym.faults.fault_type_name`), i.e.
``info["fault_label"]`` of that sensor, which is the fault's window (onset to
end) whatever its momentary effect.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from maglev_gym.faults import FAULT_TYPES, fault_type_name
from maglev_gym.params import EMSParams

__all__ = ["SENSORS", "FEATURES", "SIGNAL_COLUMNS", "CLASSES", "N_CLASSES",
           "feature_matrix", "class_names", "invalid_readings"]

SENSORS: tuple[str, ...] = ("gap", "flux", "current")
"""Sensors the detector diagnoses (observation order)."""

FEATURES: tuple[str, ...] = ("r_me", "r_mc", "r_ec", "s_me", "s_mc", "s_ec", "s_u", "s_ub",
                             "s_ui", "gap", "flux", "current", "u", "dR")
"""Feature columns of :func:`feature_matrix` (module docstring)."""

SIGNAL_COLUMNS: tuple[str, ...] = (
    "gap_measured", "gap_estimated", "gap_calculated", "residual_me", "residual_mc",
    "residual_ec", "residual_circuit", "residual_circuit_flux_free",
    "residual_circuit_current_free", "R_estimate", "flux_reading", "current_reading", "u_prev",
)
"""Columns :func:`feature_matrix` reads."""

CLASSES: tuple[str, ...] = ("healthy", *FAULT_TYPES)
"""Per-sensor classes: index 0 healthy, then the env's fault type codes 1..8."""
N_CLASSES = len(CLASSES)

assert all(fault_type_name(i + 1) == t for i, t in enumerate(FAULT_TYPES))


def class_names() -> tuple[str, ...]:
    """:data:`CLASSES`."""
    return CLASSES


def feature_matrix(cols: Mapping[str, np.ndarray], params: EMSParams | None = None,
                   out: np.ndarray | None = None) -> np.ndarray:
    """Features :data:`FEATURES` from the columns :data:`SIGNAL_COLUMNS`.

    Args:
        cols: Each column an array of the same shape ``S`` (e.g. ``(T,)`` or ``(n,)``).
        params: Nominal plant parameters (operating point, ``R``).
        out: Optional float32 output of shape ``S + (len(FEATURES),)``.

    Returns:
        float32 array ``S + (len(FEATURES),)``, finite.

    Raises:
        KeyError: a column missing.
    """
    p = params or EMSParams()
    missing = [c for c in SIGNAL_COLUMNS if c not in cols]
    if missing:
        raise KeyError(f"feature_matrix: columns {missing} missing; needs {SIGNAL_COLUMNS}")
    gm = np.asarray(cols["gap_measured"], dtype=np.float64)
    ge = np.asarray(cols["gap_estimated"], dtype=np.float64)
    gc = np.asarray(cols["gap_calculated"], dtype=np.float64)
    if out is None:
        out = np.empty(gm.shape + (len(FEATURES),), dtype=np.float32)
    mm = 1e3
    out[..., 0] = (gm - ge) * mm
    out[..., 1] = (gm - gc) * mm
    out[..., 2] = (ge - gc) * mm
    out[..., 3] = np.asarray(cols["residual_me"]) * mm
    out[..., 4] = np.asarray(cols["residual_mc"]) * mm
    out[..., 5] = np.asarray(cols["residual_ec"]) * mm
    out[..., 6] = cols["residual_circuit"]
    out[..., 7] = cols["residual_circuit_flux_free"]
    out[..., 8] = cols["residual_circuit_current_free"]
    out[..., 9] = (gm - p.G_o) * mm
    out[..., 10] = np.asarray(cols["flux_reading"], dtype=np.float64) - p.B_o
    out[..., 11] = np.asarray(cols["current_reading"], dtype=np.float64) - p.I_o
    out[..., 12] = (np.asarray(cols["u_prev"], dtype=np.float64) - p.u_o) / 10.0
    out[..., 13] = np.asarray(cols["R_estimate"], dtype=np.float64) - p.R_eff
    np.nan_to_num(out, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
    np.clip(out, -1e4, 1e4, out=out)
    return out


def invalid_readings(readings: np.ndarray, ranges: tuple[tuple[float, float], ...]
                     ) -> np.ndarray:
    """Readings that are not finite or not strictly inside their sensor's range.

    The FDI's rule 0 (:mod:`baselines.fdi`): such a reading isolates its sensor
    at once, for every method alike.

    Args:
        readings: ``(..., len(SENSORS))`` gap, flux, current readings.
        ranges: ``(lo, hi)`` per sensor.

    Returns:
        bool array of ``readings``' shape.
    """
    r = np.asarray(readings, dtype=np.float64)
    lo = np.array([a for a, _ in ranges])
    hi = np.array([b for _, b in ranges])
    with np.errstate(invalid="ignore"):
        return ~((r > lo) & (r < hi))
