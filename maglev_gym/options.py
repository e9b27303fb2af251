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

__all__ = ["OptionsError", "InitialStateError", "INITIAL_STATE_KEYS", "check_initial_state"]


class OptionsError(MaglevGymError, ValueError):
    """Reset options or env arguments are invalid."""


class InitialStateError(OptionsError):
    """An initial state is invalid: not a dict, an unknown key, a non-finite value or a bad gap."""


INITIAL_STATE_KEYS: tuple[str, ...] = ("gap", "current", "velocity")
"""Allowed initial-state keys: absolute gap [m], coil current [A], carriage velocity [m/s]."""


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
            finite real number, or a gap outside ``gap_limits`` (the message
            names the value and the allowed range).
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
    low, high = gap_limits
    if "gap" in out and not low < out["gap"] < high:
        allowed = f"be > {low:g}" if math.isinf(high) else f"lie in ({low:g}, {high:g})"
        raise InitialStateError(f"initial_state['gap'] = {out['gap']!r} must {allowed} "
                                "(absolute gap in m)")
    return out
