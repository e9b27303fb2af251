"""Where the classical controller's outer-loop gap comes from: the gap-source protocols.

A :class:`GapSource` gives the gap for the outer loop of
:class:`~baselines.controllers.ClassicalController` (which re-exports every name
here); :class:`MeasuredGap` (the gap sensor) is the default,
:class:`~baselines.kalman.SteadyStateKalman` is one. A :class:`FluxGapSource` also
feeds the inner loop's flux and advances its state rows in place
(``ClassicalController(..., source_flux=True)``); the fault-tolerant gap of
:mod:`baselines.fdi` is one.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["GapSource", "FluxGapSource", "MeasuredGap"]


@runtime_checkable
class GapSource(Protocol):
    """Where the outer loop's gap signal comes from.

    A gap source is stateless itself: its per-env state lives in a slice of the
    controller's ``state`` array, so that one object serves batched envs.

    Attributes:
        n_states: Number of state entries per env.
    """

    n_states: int

    def initial_state(self, n_envs: int) -> np.ndarray:
        """Initial state, shape ``(n_envs, n_states)``."""
        ...

    def __call__(
        self, obs: np.ndarray, u_prev: np.ndarray, state: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Gap estimate for each env.

        Args:
            obs: Observations, shape ``(n_envs, obs_dim)`` (absolute units).
            u_prev: Absolute coil voltage [V] applied over the period that ended
                with ``obs`` (shape ``(n_envs,)``; ``u_o`` after a reset).
            state: This source's state rows, shape ``(n_envs, n_states)``.

        Returns:
            ``(gap, new_state)``: absolute gap [m], shape ``(n_envs,)``, and the
            updated state of the same shape as ``state``.
        """
        ...


@runtime_checkable
class FluxGapSource(GapSource, Protocol):
    """A :class:`GapSource` that also feeds the inner loop's flux, stepping in place.

    ``ClassicalController(..., source_flux=True)`` calls :meth:`step_into` in
    place of ``__call__``: it writes the controller's input ``[gap, flux]``, the
    outer loop's gap and the inner loop's flux (e.g. a virtual flux once the
    flux sensor is found failed, in place of the flux reading ``obs[:, 1]``).

    Attributes:
        n_states: Number of state entries per env.
        obs_columns: Names of the observation columns it reads, in order; the
            controller requires at least that many.
    """

    obs_columns: tuple[str, ...]

    def step_into(self, obs: np.ndarray, u_prev: np.ndarray, state: np.ndarray,
                  out: np.ndarray) -> None:
        """One step for each env, in place.

        Args:
            obs: ``(n_envs, obs_dim >= len(obs_columns))`` float64 absolute readings.
            u_prev: ``(n_envs,)`` absolute voltage [V] applied over the last period
                (may be a strided view).
            state: This source's rows of the controller state, ``(n_envs, n_states)``
                (a view into it): advanced in place.
            out: ``(n_envs, 2)`` float64: receives, per env, the absolute gap [m]
                for the outer loop and the flux [T] for the inner loop.
        """
        ...


class MeasuredGap:
    """Default gap source: the gap sensor reading ``obs[..., 0]`` (no state)."""

    n_states = 0

    def initial_state(self, n_envs: int) -> np.ndarray:
        """Empty state ``(n_envs, 0)``."""
        return np.zeros((n_envs, 0))

    def __call__(
        self, obs: np.ndarray, u_prev: np.ndarray, state: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Return the measured gap."""
        return obs[:, 0], state
