"""What the benchmark asks of a method: a policy, and optionally a diagnosis and its signals.

* :class:`Policy`: ``predict(observation, state, episode_start, deterministic)
  -> (action, state)`` exactly as a stable-baselines3 model's, so an SB3 model
  satisfies it unchanged; ``reset()`` is optional (called before an episode
  batch when present).
* :class:`Diagnoser`: ``diagnosis(state) -> Diagnosis(alarm, isolated,
  fault_type)`` per env, from the state ``predict`` just returned: ``alarm``
  bool ``(n_envs,)`` (a fault is currently signalled), ``isolated`` int
  ``(n_envs,)`` (index of the isolated sensor in observation order, 0 gap,
  1 flux, 2 current; :data:`NONE` = -1 for none) and ``fault_type`` int
  ``(n_envs,)``: the diagnosed fault type as the env's ``info["fault_label"]``
  codes (:func:`maglev_gym.faults.fault_type_name`; 0 healthy), or
  :data:`UNKNOWN_TYPE` = -1 where the method detects a fault but cannot tell
  its type. A method that returns only ``(alarm, isolated)`` is read as
  ``fault_type = -1`` wherever it alarms (:func:`as_diagnosis`). A method
  that can isolate several sensors at once adds ``isolated_mask`` bool
  ``(n_envs, n_sensors)`` (optional, default ``None``); the metrics then score
  that set against the set of faulty sensors.
* :class:`SignalProvider`: ``signals(state) -> {name: (n_envs,) array}``,
  every internal signal worth recording: for the classical FDI the gap
  estimates and all residuals, including the coil-circuit residual that tells
  flux from current faults.
* **Provenance** (optional, any policy): an attribute ``trained_by`` (str) saying what
  produced the policy's parameters, e.g. ``"NSGA-II tuning in the source (published
  gains)"``, ``"behaviour cloning of paper"``, ``"PPO, 1,000,128 env steps"``; read with
  :func:`trained_by` (:data:`NOT_STATED` without one) and shown in the leaderboard's
  "trained by" column. A learned policy takes it from its model card.
* :class:`PrivilegedPolicy`: a **reference** policy that reads the ground truth
  (``privileged = True`` and ``observe_truth(truth: GroundTruth)``), e.g. the
  oracle bound ``oracle-ftc`` (the published FTC told the faulty sensors by the
  ground truth). The benchmark's rollouts (:mod:`maglev_gym.evaluation.rollout`)
  call ``observe_truth`` with the :class:`GroundTruth` of sample ``k`` (the
  env's per-sensor ``fault_active``, ``fault_label`` and ``fault_onset``)
  right before ``predict`` of the same sample, and do so for privileged
  policies only: every other policy sees the observation alone. Only a policy
  registered as a reference may be privileged
  (:func:`~maglev_gym.evaluation.registry.register_policy` with
  ``reference=True``; :func:`~maglev_gym.evaluation.registry.make_policy`
  refuses anything else). Where no ground truth comes (a plain env loop, an SB3
  evaluation), a privileged policy's ``predict`` raises
  :class:`PrivilegedPolicyError` instead of acting on stale labels.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from maglev_gym.errors import MaglevGymError

__all__ = ["DiagnosisError", "Policy", "Diagnoser", "SignalProvider", "Diagnosis",
           "as_diagnosis", "NONE", "UNKNOWN_TYPE", "NOT_STATED", "trained_by",
           "ObservationError", "as_observation", "GroundTruth", "PrivilegedPolicy",
           "PrivilegedPolicyError", "is_privileged"]

NONE = -1
"""``isolated`` value: no sensor isolated."""
UNKNOWN_TYPE = -1
"""``fault_type`` value: a fault is signalled but its type is not diagnosed."""
NOT_STATED = "not stated"
"""What :func:`trained_by` gives for a policy that does not say what produced it."""


class ObservationError(MaglevGymError, ValueError):
    """An observation given to a policy's ``predict`` is not an array of real numbers."""


_NUMERIC_KINDS = frozenset("biuf")  # bool, signed / unsigned integer, floating point


def as_observation(observation: Any) -> np.ndarray:
    """``observation`` as a float64 array (any shape), the check every policy's ``predict``
    makes before reading an observation.

    Raises:
        ObservationError: strings, object arrays, complex numbers or anything else that is
            not real numbers (the message names the dtype and what is allowed).
    """
    if isinstance(observation, np.ndarray) and observation.dtype == np.float64:
        return observation
    try:
        arr = np.asarray(observation)
    except (TypeError, ValueError) as exc:  # ragged nesting
        raise ObservationError(f"observation {observation!r:.80} is not an array of real "
                               f"numbers ({exc}); allowed: a float array (obs_dim,) or "
                               "(n_envs, obs_dim)") from exc
    if arr.dtype.kind not in _NUMERIC_KINDS:
        raise ObservationError(f"observation of dtype {arr.dtype} ({observation!r:.80}) is not "
                               "an array of real numbers; allowed: bool, integer or float "
                               "arrays, shape (obs_dim,) or (n_envs, obs_dim)")
    return arr.astype(np.float64, copy=False)


def trained_by(policy: Any) -> str:
    """What produced ``policy``'s parameters: its ``trained_by`` attribute when that is a
    non-empty string, else :data:`NOT_STATED` (module docstring, "Provenance")."""
    text = getattr(policy, "trained_by", None)
    return text.strip() if isinstance(text, str) and text.strip() else NOT_STATED


class DiagnosisError(MaglevGymError, TypeError):
    """A policy's ``diagnosis()`` returned something that is not a diagnosis."""


@runtime_checkable
class Policy(Protocol):
    """A controller usable in place of a stable-baselines3 model.

    ``predict`` takes an observation of shape ``(obs_dim,)`` or
    ``(n_envs, obs_dim)`` and returns the action (shape ``(1,)`` or
    ``(n_envs, 1)``, in ``[-1, 1]``) and the new recurrent state.
    """

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Action for ``observation``; see the class docstring."""
        ...


class Diagnosis(NamedTuple):
    """Per-env diagnosis (module docstring).

    ``isolated_mask`` (optional, default ``None``): ``(n_envs, n_sensors)`` bool,
    the set of isolated sensors of a diagnoser that can isolate several at once;
    when given, the metrics score it instead of ``isolated``
    (:func:`maglev_gym.evaluation.metrics.isolation_correct`).
    """

    alarm: np.ndarray
    isolated: np.ndarray
    fault_type: np.ndarray
    isolated_mask: np.ndarray | None = None


@runtime_checkable
class Diagnoser(Protocol):
    """A policy that reports fault detection, isolation and type (module docstring)."""

    def diagnosis(self, state: Any) -> Diagnosis:
        """:class:`Diagnosis` for ``state``."""
        ...


@runtime_checkable
class SignalProvider(Protocol):
    """A policy that exposes internal signals to record (module docstring)."""

    def signals(self, state: Any) -> dict[str, np.ndarray]:
        """``{name: array (n_envs,)}`` for ``state``."""
        ...


def as_diagnosis(value: Any, n: int) -> Diagnosis:
    """A :class:`Diagnosis` of ``n`` envs from what ``diagnosis()`` returned.

    Accepts a 4-tuple ``(alarm, isolated, fault_type, isolated_mask)`` (or
    :class:`Diagnosis`; ``isolated_mask`` may be ``None``), a 3-tuple or a 2-tuple
    ``(alarm, isolated)`` (fault type then unknown wherever it alarms).

    Raises:
        DiagnosisError: anything else, or arrays of the wrong size (``isolated_mask``
            must have ``n`` rows).
    """
    if not isinstance(value, tuple) or len(value) not in (2, 3, 4):
        raise DiagnosisError(f"diagnosis() must return (alarm, isolated[, fault_type"
                             f"[, isolated_mask]]), got {value!r}")
    alarm = np.asarray(value[0], dtype=bool).reshape(-1)
    isolated = np.asarray(value[1], dtype=np.int64).reshape(-1)
    if len(value) >= 3:
        ftype = np.asarray(value[2], dtype=np.int64).reshape(-1)
    else:
        ftype = np.where(alarm, UNKNOWN_TYPE, 0).astype(np.int64)
    for name, a in (("alarm", alarm), ("isolated", isolated), ("fault_type", ftype)):
        if a.size != n:
            raise DiagnosisError(f"diagnosis() {name} has {a.size} entries for {n} env(s)")
    mask = value[3] if len(value) == 4 else None
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.ndim == 1 and n == 1:
            mask = mask[None, :]
        if mask.ndim != 2 or mask.shape[0] != n:
            raise DiagnosisError(f"diagnosis() isolated_mask has shape {mask.shape}; expected "
                                 f"({n}, n_sensors)")
    return Diagnosis(alarm, isolated, ftype, mask)


class PrivilegedPolicyError(MaglevGymError, RuntimeError):
    """A privileged (reference) policy asked to act without the ground truth, or a
    policy claiming privilege that is not registered as a reference."""


class GroundTruth(NamedTuple):
    """What a privileged policy is told at sample ``k`` (arrays over the batch's envs).

    Attributes:
        k: Sample index (``t_k = k dt``).
        time: ``(n_envs,)`` sample time [s] of each env's episode.
        fault_active: ``(n_envs, n_sensors)`` bool, the env's ``info["fault_active"]``.
        fault_label: ``(n_envs, n_sensors)`` int, fault type codes (0 healthy).
        fault_onset: ``(n_envs, n_sensors)`` earliest fault onset per sensor [s]
            (``inf``: none).
    """

    k: int
    time: np.ndarray
    fault_active: np.ndarray
    fault_label: np.ndarray
    fault_onset: np.ndarray

    @classmethod
    def from_info(cls, k: int, info: dict[str, Any]) -> GroundTruth:
        """From an env's info with a leading env axis (vector env, or a single env's
        info batched to one row)."""
        active = np.asarray(info["fault_active"], dtype=bool)
        return cls(int(k), np.asarray(info["time"], dtype=np.float64).reshape(-1),
                   np.atleast_2d(active),
                   np.atleast_2d(np.asarray(info["fault_label"], dtype=np.int64)),
                   np.atleast_2d(np.asarray(info["fault_onset"], dtype=np.float64)))


@runtime_checkable
class PrivilegedPolicy(Protocol):
    """A reference policy that reads the ground truth (module docstring)."""

    privileged: bool

    def observe_truth(self, truth: GroundTruth) -> None:
        """Take the ground truth of the sample whose observation ``predict`` gets next."""
        ...


def is_privileged(policy: Any) -> bool:
    """Whether ``policy`` declares itself privileged (``privileged is True`` and an
    ``observe_truth`` method)."""
    return getattr(policy, "privileged", False) is True and callable(
        getattr(policy, "observe_truth", None))
