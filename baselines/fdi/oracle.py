"""Reference bounds: the published FTC told the faulty sensors by the ground truth.

``oracle-ftc`` (and ``oracle-i-ftc`` for the integral design) is the fault-tolerant
controller of :mod:`baselines.fdi` whose FDI runs with ``external_isolation``
(:class:`~baselines.fdi.FaultTolerantGap`: Kalman estimate, calculated gap, vote and
reconfiguration unchanged; the residual isolation rules off) and whose isolated set
is the **ground truth**: each faulty sensor is isolated ``delay`` after its fault's
onset, at the first sample at which its fault is active (an intermittent fault that
is off then is isolated when it is next on), and stays isolated until the episode
ends. A sensor whose reading leaves its measuring range is still isolated at once by
the FDI's own rule 0.

It is a *privileged* policy (:class:`~maglev_gym.evaluation.interfaces.PrivilegedPolicy`):
the benchmark's rollouts hand it the per-sensor fault flags and onsets of each sample
before its ``predict``; anywhere else ``predict`` raises
:class:`~maglev_gym.evaluation.interfaces.PrivilegedPolicyError`. It is what a perfect
detector with that latency would give the published reconfiguration: the bound a
learned or classical detector feeding the same controller can reach, not a method.

Timing: the isolation due at sample ``k`` (``t_k >= onset + delay`` with the fault
active) is applied to the FDI state before the FDI step of sample ``k``, so with
``delay = 0`` the first faulty reading is already outvoted (a fault with onset 0 is
isolated from sample 1: the reset at sample 0 starts from a healthy state).
The data loop of :mod:`training.fdi.data` uses the same rule
(:func:`due_isolation`), applied after the step.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from baselines.fdi.kernel import SENSORS
from maglev_gym.evaluation.interfaces import (
    Diagnosis,
    GroundTruth,
    PrivilegedPolicyError,
    as_observation,
)

__all__ = ["OracleFTC", "due_isolation", "oracle_ftc", "oracle_i_ftc", "parse_delay_ms"]


def due_isolation(time: Any, fault_active: Any, fault_onset: Any, delay: Any) -> np.ndarray:
    """Sensors the ground truth isolates now: ``active & (t >= onset + delay)``.

    Args:
        time: ``(n,)`` current time of each env [s].
        fault_active: ``(n, >= len(SENSORS))`` bool, per sensor in observation order.
        fault_onset: ``(n, >= len(SENSORS))`` earliest onset per sensor [s] (``inf``: none).
        delay: Isolation delay [s], a scalar or ``(n,)`` / ``(n, 1)``.

    Returns:
        ``(n, len(SENSORS))`` bool (column ``j``: :data:`~baselines.fdi.kernel.SENSORS` ``[j]``).
    """
    m = len(SENSORS)
    active = np.asarray(fault_active, dtype=bool)[:, :m]
    onset = np.asarray(fault_onset, dtype=np.float64)[:, :m]
    t = np.asarray(time, dtype=np.float64).reshape(-1, 1)
    d = np.asarray(delay, dtype=np.float64)
    if d.ndim == 1:
        d = d[:, None]
    return active & (t >= onset + d)


def parse_delay_ms(text: Any, name: str = "oracle-ftc") -> float:
    """Isolation delay [s] from ``"<delay ms>"`` (a finite number >= 0).

    Raises:
        PolicyError: not a number, not finite, or negative (the message names it).
    """
    from maglev_gym.evaluation.registry import PolicyError

    try:
        ms = float(str(text).strip())
    except ValueError:
        ms = math.nan
    if not math.isfinite(ms) or ms < 0:
        raise PolicyError(f"policy '{name}:{text}': the isolation delay {text!r} must be a "
                          "finite number of milliseconds >= 0, e.g. "
                          f"'{name}:150'")
    return ms * 1e-3


class OracleFTC:
    """A fault-tolerant controller whose isolated set is the ground truth (module docstring).

    Args:
        controller: An :class:`~baselines.fdi.FTCController` (or its integral
            variant) whose FDI has ``external_isolation=True``.
        delay: Isolation delay after each faulty sensor's onset [s] (>= 0).
        name: Display name (in errors).
    """

    privileged = True
    """Reads the ground truth (:class:`~maglev_gym.evaluation.interfaces.PrivilegedPolicy`)."""

    def __init__(self, controller: Any, delay: float = 0.0, name: str = "oracle-ftc") -> None:
        if not getattr(controller.fdi, "external_isolation", False):
            raise PrivilegedPolicyError(f"{name}: the controller's FDI must run with "
                                        "external_isolation=True")
        if not (isinstance(delay, (int, float)) and math.isfinite(delay) and delay >= 0):
            raise PrivilegedPolicyError(f"{name}: delay = {delay!r} s must be a finite "
                                        "number >= 0")
        self.ctrl = controller
        self.fdi = controller.fdi
        self.delay = float(delay)
        self.name = name
        self.params = controller.params
        design = str(getattr(controller, "trained_by", "")).split("; ")[0]
        self.trained_by = (f"{design}; isolation from the ground truth "
                           f"{self.delay * 1e3:g} ms after each onset (a reference, no training)")
        self._truth: GroundTruth | None = None

    def observe_truth(self, truth: GroundTruth) -> None:
        """The ground truth of the sample whose observation :meth:`predict` gets next."""
        self._truth = truth

    def reset(self) -> None:
        """Forget the controller's state and any ground truth."""
        self.ctrl.reset()
        self._truth = None

    def _isolate(self, state: Any, due: np.ndarray) -> None:
        if due.any():
            self.fdi.isolate(self.ctrl.gap_source_state(state), due)

    def predict(self, observation: np.ndarray, state: Any = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True
                ) -> tuple[np.ndarray, Any]:
        """The FTC's action, with the ground truth's isolations due at this sample.

        Raises:
            ObservationError: the observation is not real numbers.
            PrivilegedPolicyError: no ground truth was given for this sample (the policy
                runs only inside the benchmark's rollouts), or it is for another
                number of envs.
        """
        obs = as_observation(observation)
        truth, self._truth = self._truth, None
        if truth is None:
            raise PrivilegedPolicyError(
                f"{self.name} is a reference policy that reads the ground truth: it runs "
                "only in the benchmark's rollouts (maglev_gym.evaluation.rollout, "
                "python -m maglev_gym.evaluate / leaderboard), which hand it the fault "
                "labels before every predict(); none was given for this call")
        n = 1 if obs.ndim == 1 else obs.shape[0]
        if truth.fault_active.shape[0] != n:
            raise PrivilegedPolicyError(
                f"{self.name}: ground truth for {truth.fault_active.shape[0]} env(s), "
                f"observation for {n}")
        due = due_isolation(truth.time, truth.fault_active, truth.fault_onset, self.delay)
        start = (np.zeros(n, dtype=bool) if episode_start is None
                 else np.asarray(episode_start, dtype=bool).reshape(n))
        if not start.all():  # rows that go on: isolate before this sample's FDI step
            self._isolate(state, due & ~start[:, None])
        action, new = self.ctrl.predict(observation, state, episode_start, deterministic)
        self._isolate(new, due)
        return action, new

    def diagnosis(self, state: Any = None) -> Diagnosis:
        """The FTC's diagnosis (the isolated set is the ground truth's)."""
        return self.ctrl.diagnosis(state)

    def signals(self, state: Any = None) -> dict[str, np.ndarray]:
        """The FTC's internal signals."""
        return self.ctrl.signals(state)

    def __repr__(self) -> str:
        return f"OracleFTC({self.name!r}, delay={self.delay * 1e3:g} ms)"


def oracle_ftc(params: Any = None, dt: float = 1e-3, delay: float = 0.0) -> OracleFTC:
    """``oracle-ftc``: :func:`~baselines.fdi.paper_ftc` with ground-truth isolation."""
    from baselines.fdi.ftc import paper_ftc

    name = "oracle-ftc" if delay == 0 else f"oracle-ftc:{delay * 1e3:g}"
    return OracleFTC(paper_ftc(params, dt, external_isolation=True), delay, name)


def oracle_i_ftc(params: Any = None, dt: float = 1e-3, delay: float = 0.0) -> OracleFTC:
    """``oracle-i-ftc``: the integral design's FTC (``paper-i-ftc``) with ground-truth
    isolation."""
    from baselines.integral import integral_ftc_controller

    name = "oracle-i-ftc" if delay == 0 else f"oracle-i-ftc:{delay * 1e3:g}"
    ctrl = integral_ftc_controller("paper-i", params=params, dt=dt, external_isolation=True)
    return OracleFTC(ctrl, delay, name)
