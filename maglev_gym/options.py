"""What the env's options and the scenarios share: :class:`OptionsError` and the initial-state rule.

The rule of an initial state (``reset(options={"initial_state": ...})``, the
env's ``initial_state`` argument and :attr:`Scenario.initial_state
<maglev_gym.scenarios.Scenario>`) is written once, in
:func:`check_initial_state`, and a bad one raises :class:`InitialStateError`
(an :class:`OptionsError`). A scenario, which knows no env, checks the gap
against ``(0, inf)``; the env checks it against its own gap limits
``(gap_min, gap_max)``. This module sits below :mod:`maglev_gym.config` and
:mod:`maglev_gym.scenarios`, so that both use it without importing each other
the wrong way round.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from maglev_gym._spec import is_real
from maglev_gym.errors import MaglevGymError

__all__ = ["OptionsError", "InitialStateError", "INITIAL_STATE_KEYS", "VELOCITY_MAX",
           "check_initial_state", "check_initial_current"]


class OptionsError(MaglevGymError, ValueError):
    """Reset options or env arguments are invalid."""


class InitialStateError(OptionsError):
    """An initial state is invalid: not a dict, an unknown key, a non-finite value or a bad gap."""


INITIAL_STATE_KEYS: tuple[str, ...] = ("gap", "current", "velocity")
"""Allowed initial-state keys: absolute gap [m], coil current [A], carriage velocity [m/s]."""

VELOCITY_MAX: float = 10.0
"""Largest plausible ``|velocity|`` [m/s] of an initial state: above the ~8 m/s the magnet
can give the carriage across the whole air-gap range at the amplifier's largest current
(and 13 times the free-fall speed across it); the env refuses anything faster."""


def check_initial_state(state: Any,
                        gap_limits: tuple[float, float] = (0.0, math.inf)) -> dict[str, float]:
    """The validated initial state (``None`` -> ``{}``), values as floats.

    Args:
        state: ``None`` or a dict with keys among :data:`INITIAL_STATE_KEYS`
            (any subset) and finite real values.
        gap_limits: ``(low, high)``: an initial gap must lie strictly inside
            (default ``(0, inf)``: any positive gap; the env passes its
            ``(gap_min, gap_max)``).

    Raises:
        InitialStateError: not a dict, an unknown key, a value that is not a
            finite real number, a ``|velocity|`` above :data:`VELOCITY_MAX` or a gap
            outside ``gap_limits`` (the message names the value and the allowed range).
    """
    if state is None:
        return {}
    if not isinstance(state, Mapping):
        raise InitialStateError(f"initial_state must be a dict or None, got "
                                f"{type(state).__name__}: {state!r}")
    unknown = sorted(set(state) - set(INITIAL_STATE_KEYS))
    if unknown:
        raise InitialStateError(f"unknown initial_state key(s) {unknown}; allowed: "
                                f"{list(INITIAL_STATE_KEYS)}")
    out = {}
    for key, value in state.items():
        if not is_real(value) or not math.isfinite(value):
            raise InitialStateError(f"initial_state[{key!r}] = {value!r} must be a finite number")
        out[key] = float(value)
    if "velocity" in out and abs(out["velocity"]) > VELOCITY_MAX:
        raise InitialStateError(f"initial_state['velocity'] = {out['velocity']!r} m/s is "
                                f"implausible; allowed: -{VELOCITY_MAX:g} .. {VELOCITY_MAX:g} m/s")
    low, high = gap_limits
    if "gap" in out and not low < out["gap"] < high:
        allowed = f"be > {low:g}" if math.isinf(high) else f"lie in ({low:g}, {high:g})"
        raise InitialStateError(f"initial_state['gap'] = {out['gap']!r} must {allowed} "
                                "(absolute gap in m)")
    return out


def check_initial_current(state: Mapping[str, float], R_eff: float,
                          voltage_range: tuple[float, float]) -> None:
    """Reject an initial current the coil amplifier could not have driven.

    With the voltage bounded by ``voltage_range`` the coil current settles within
    ``voltage_range / R_eff`` and can only decay towards it from outside, so a current
    outside that range is not a state the suspension reaches (-20 .. 40 A for the
    nominal plant and the env's +-300 V about u_o = 100 V).

    Raises:
        InitialStateError: ``state["current"]`` outside the range (named in the message).
    """
    if "current" not in state:
        return
    lo, hi = (float(v) / float(R_eff) for v in voltage_range)
    if not lo <= state["current"] <= hi:
        raise InitialStateError(
            f"initial_state['current'] = {state['current']!r} A is implausible; allowed: "
            f"{lo:.6g} .. {hi:.6g} A, the currents the amplifier's voltage range "
            f"[{voltage_range[0]:.6g}, {voltage_range[1]:.6g}] V holds in a coil of "
            f"R_eff = {R_eff:.6g} ohm")
