"""The per-step ``info`` dict of both envs, built in one place.

:class:`~maglev_gym.env.MaglevEMSEnv` passes one env's values (floats, 1-D
arrays, a tuple of fault type names); :class:`~maglev_gym.vector_env.MaglevEMSVectorEnv`
passes arrays with a leading ``num_envs`` axis. Either way the keys, their
order and their meaning are those of :data:`INFO_KEYS` (the single env's
docstring describes them); the vector env adds Gymnasium's ``_key`` masks.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from maglev_gym.functional import INFO_BLOCK_FIELDS

__all__ = ["INFO_KEYS", "BLOCK_KEYS", "STATE_ROWS", "build_info"]

BLOCK_KEYS: dict[str, str] = {
    "time": "time",
    "true_gap": "gap",
    "gap_deviation": "gap_deviation",
    "zddot": "zddot",
    "flux": "flux",
    "current": "current",
    "velocity": "velocity",
    "voltage": "u",
    "voltage_command": "u_cmd",
    "rail_velocity": "zt_dot",
}
"""Info keys read from the ground-truth block, and their rows in
:data:`~maglev_gym.functional.INFO_BLOCK_FIELDS`."""

STATE_ROWS = slice(INFO_BLOCK_FIELDS.index("current"), INFO_BLOCK_FIELDS.index("gap") + 1)
"""Rows of the block that hold the true state ``[I, zdot, G]``."""

_ROW = {key: INFO_BLOCK_FIELDS.index(row) for key, row in BLOCK_KEYS.items()}
_TIME, _GAP, _DEV, _ACC, _FLUX, _CUR, _VEL, _U, _UCMD, _ZT = (
    _ROW[k] for k in ("time", "true_gap", "gap_deviation", "zddot", "flux", "current",
                      "velocity", "voltage", "voltage_command", "rail_velocity"))

INFO_KEYS: tuple[str, ...] = (*BLOCK_KEYS, "state", "fault_active", "fault_label", "fault_type",
                              "fault_onset", "sensor_names", "scenario")
"""Keys of the per-step info, in order (``termination_reason`` is added on termination)."""


def build_info(block: Sequence[Any], state: Any, fault_active: Any, fault_label: Any,
               fault_type: Any, fault_onset: Any, sensor_names: Any,
               scenario: Any) -> dict[str, Any]:
    """The info dict (keys :data:`INFO_KEYS`) of one env or of a batch.

    Args:
        block: Ground truth in :data:`~maglev_gym.functional.INFO_BLOCK_FIELDS`
            order: a sequence of 10 floats (one env) or a (10, n) array whose
            rows become the info arrays (views, not copies).
        state: True state ``[I, zdot, G]``, (3,) or (n, 3).
        fault_active, fault_label, fault_type, fault_onset: Per sensor, in
            observation order ((n_sensors,) or (n, n_sensors)).
        sensor_names: The observed sensors ((n_sensors,) or (n, n_sensors)).
        scenario: The scenario name ("" if none), or an (n,) array of names.
    """
    return {
        "time": block[_TIME],
        "true_gap": block[_GAP],
        "gap_deviation": block[_DEV],
        "zddot": block[_ACC],
        "flux": block[_FLUX],
        "current": block[_CUR],
        "velocity": block[_VEL],
        "voltage": block[_U],
        "voltage_command": block[_UCMD],
        "rail_velocity": block[_ZT],
        "state": state,
        "fault_active": fault_active,
        "fault_label": fault_label,
        "fault_type": fault_type,
        "fault_onset": fault_onset,
        "sensor_names": sensor_names,
        "scenario": scenario,
    }
