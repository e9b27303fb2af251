"""``clf-ftc`` / ``clf-i-ftc``: a fault-tolerant controller with a learned isolation.

``clf-ftc`` is ``paper-ftc`` with the learned isolation, ``clf-i-ftc`` the
integral design's ``paper-i-ftc`` with it (the same FDI and the same detector;
``controller="paper-i"``).

:class:`ClassifierFTC` is the cascade of ``paper-ftc`` (the same Kalman
estimate, calculated gap, vote and reconfiguration,
:class:`baselines.fdi.FTCController`), its FDI run with
``external_isolation=True``: the residual tests do not isolate; at every
sample the learned detector (:class:`~training.fdi.inference.StreamingDetector`)
reads the FDI's signals (:func:`training.fdi.features.feature_matrix`), its
decision rule (:class:`~training.fdi.decision.DecisionRule`, tuned on val)
isolates sensors, and the FDI reconfigures from the next sample on (one
sample of latency). An invalid reading still isolates its sensor at once
(rule 0), as in ``paper-ftc``; from then on the detector isolates nothing more in
that episode (its inputs hold an invalid reading, which it was never trained on:
measured before this rule, NaN or saturated flux/current readings made it
isolate a second sensor and lost all 10 seeds of those robustness cases).

It is a :class:`~maglev_gym.evaluation.Policy`, ``Diagnoser`` (the
FDI's alarm and isolated set, and the learned fault type of the first
isolated sensor; -1 where rule 0 isolated it) and ``SignalProvider`` (the FDI's
signals and ``p_fault_<sensor>``, the detector's fault probabilities).

The detector's model state (GRU hidden state, lag buffer) is kept in the
object for the batch of envs it last saw; the ``state`` that ``predict``
returns holds the controller's rows and the rule's run lengths, types and evidence
statistics.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from baselines.controllers import STATE_FIELDS as CTRL_FIELDS
from baselines.controllers import observation_batch
from baselines.fdi import paper_ftc
from baselines.integral import INTEGRAL_STATE_FIELDS, integral_ftc_controller
from maglev_gym.evaluation import UNKNOWN_TYPE, Diagnosis
from maglev_gym.params import EMSParams
from training.fdi.compiled import CompiledMLPDetector
from training.fdi.decision import fault_logit
from training.fdi.features import SENSORS, feature_matrix
from training.fdi.inference import SHIPPED, DetectorBundle, StreamingDetector, load_detector
from training.fdi.models import MLPDetector, ModelError

__all__ = ["ClassifierFTC", "clf_ftc", "clf_i_ftc", "CONTROLLERS"]

_U_PREV = CTRL_FIELDS.index("u_prev")
assert INTEGRAL_STATE_FIELDS.index("u_prev") == _U_PREV
CONTROLLERS: dict[str, int] = {"paper": len(CTRL_FIELDS), "paper-i": len(INTEGRAL_STATE_FIELDS)}
"""Controllers the learned isolation drives, with the column where their FDI's rows
start (after the controller's own)."""
_S = len(SENSORS)


class ClassifierFTC:
    """Fault-tolerant control with learned isolation (module docstring).

    Args:
        detector: A :class:`DetectorBundle` or a model folder (default: the shipped one).
        params: Plant parameters the controller and the FDI assume.
        dt: Control period [s].
        threads: torch CPU threads to set (default 1: a network this small runs
            fastest on one thread, and several spin-waiting threads slow down
            badly on a loaded machine); ``None`` leaves torch's setting alone.
        compiled: Run an MLP detector's sample (features, network, rule, isolation)
            in one compiled step (:class:`~training.fdi.compiled.CompiledMLPDetector`,
            default True; the same decisions as the torch path, tested); False, or
            another family: the torch path (:class:`StreamingDetector`).
        controller: ``"paper"`` (``paper-ftc``'s cascade, default) or ``"paper-i"``
            (the integral design of ``paper-i-ftc``).
    """

    def __init__(self, detector: DetectorBundle | str | Path | None = None,
                 params: EMSParams | None = None, dt: float = 1e-3,
                 threads: int | None = 1, compiled: bool = True,
                 controller: str = "paper") -> None:
        if controller not in CONTROLLERS:
            raise ModelError(f"controller = {controller!r}; allowed: {tuple(CONTROLLERS)}")
        if threads is not None:
            import torch

            torch.set_num_threads(int(threads))
        self.bundle = detector if isinstance(detector, DetectorBundle) else \
            load_detector(detector if detector is not None else SHIPPED)
        self.ctrl = (paper_ftc(params, dt, external_isolation=True) if controller == "paper"
                     else integral_ftc_controller("paper-i", params=params, dt=dt,
                                                  external_isolation=True))
        self._g0 = CONTROLLERS[controller]  # the FDI's rows follow the controller's own
        self.trained_by = (f"supervised training of the {self.bundle.kind} fault detector "
                           f"(training.fdi; decision rule on val); cascade: "
                           f"{self.ctrl.trained_by}")
        self.fdi = self.ctrl.fdi
        self.params = self.ctrl.params
        self.detector = StreamingDetector(self.bundle)
        self.rule = self.bundle.rule
        base = "paper-ftc" if controller == "paper" else "paper-i-ftc"
        self.card = {"policy": f"{base} with the learned detector's isolation",
                     **{k: v for k, v in (self.bundle.card or {}).items()
                        if k in ("name", "kind", "train_command", "seed", "versions",
                                 "dataset_manifest", "train_wall_s")}}
        self._nc = self.ctrl.n_states
        self.n_states = self._nc + 3 * _S  # controller rows, run lengths, types, evidence
        self._state: np.ndarray | None = None
        self._last_p: np.ndarray | None = None
        self._no_start = np.zeros(0, dtype=bool)
        self.compiled: CompiledMLPDetector | None = None
        if compiled and isinstance(self.bundle.model, MLPDetector):
            self.compiled = CompiledMLPDetector(self.bundle.model, self.bundle.norm.mean,
                                                self.bundle.norm.std, self.rule, self.params,
                                                self.bundle.class_codes,
                                                self.bundle.noise_ref)
            self.compiled.layout(_U_PREV, self._g0, self._nc)

    def reset(self) -> None:
        """Forget the stored state."""
        self._state = None
        self.ctrl.reset()
        self.detector.state = None
        if self.compiled is not None:
            self.compiled.n = 0

    def predict(self, observation: np.ndarray, state: np.ndarray | None = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True
                ) -> tuple[np.ndarray, np.ndarray]:
        """Action ``(n, 1)`` (or ``(1,)``) and the new state (see :class:`Policy`)."""
        obs2, single = observation_batch(observation, 3, "[gap, flux, current]")
        n = obs2.shape[0]
        st = self._state if state is None else np.asarray(state, dtype=np.float64)
        if st is None or st.shape[0] != n:
            st = np.zeros((n, self.n_states))
            st[:, : self._nc] = self.ctrl.initial_state(n)
            start = np.ones(n, dtype=bool)
        elif episode_start is None:
            start = self._no_start
            if start.shape[0] != n:  # no episode starts: one array per batch size, which
                start = self._no_start = np.zeros(n, dtype=bool)  # nothing writes
        else:
            start = np.asarray(episode_start, dtype=bool).reshape(-1)
        if self.compiled is not None:
            return self._predict_compiled(obs2, single, st, start)
        if self.detector.state is None or self.detector.n != n:
            self.detector.reset(n)
            start = np.ones(n, dtype=bool)
        elif start.any():
            self.detector.reset(n, start)
        u_prev = np.where(start, self.params.u_o, st[:, _U_PREV])
        action, cs = self.ctrl.predict(obs2, st[:, : self._nc], start)
        new = np.empty((n, self.n_states))
        new[:, : self._nc] = cs
        run = np.where(start[:, None], 0.0, st[:, self._nc:self._nc + _S])
        types = np.where(start[:, None], 0.0, st[:, self._nc + _S:self._nc + 2 * _S])
        gs = new[:, self._g0: self._nc]  # the FDI's rows (a view)
        sig = self.fdi.signals(gs)
        sig["flux_reading"] = obs2[:, 1]
        sig["current_reading"] = obs2[:, 2]
        sig["u_prev"] = u_prev
        probs = self.detector.step(feature_matrix(sig, self.params))
        self._last_p = 1.0 - probs[..., 0]
        run = np.where(self._last_p > self.rule.threshold, run + 1.0, 0.0)
        g = np.where(start[:, None], 0.0, st[:, self._nc + 2 * _S:])
        g = np.maximum(0.0, g + fault_logit(self._last_p) - self.rule.evidence_offset)
        mask = self.fdi.isolated_mask(gs)
        # a sensor isolated by rule 0 (an invalid reading) and not by the detector: the
        # detector's inputs are outside anything it was trained on; it stops isolating
        rule0 = (mask & (types <= 0)).any(axis=1)
        fire = ((run >= self.rule.persistence) | (self._last_p > self.rule.fast_threshold)
                | (g > self.rule.evidence_threshold)) & ~mask & ~rule0[:, None]
        if not self.rule.second_isolation:  # the first isolation is final
            fire &= ~mask.any(axis=1)[:, None]
        if fire.any():
            best = self.bundle.class_codes[probs[..., 1:].argmax(axis=-1) + 1]
            types = np.where(fire, best, types)
            self.fdi.isolate(gs, fire)
        new[:, self._nc:self._nc + _S] = run
        new[:, self._nc + _S:self._nc + 2 * _S] = types
        new[:, self._nc + 2 * _S:] = g
        self._state = new
        return (action[0] if single else action), new

    def _predict_compiled(self, obs2: np.ndarray, single: bool, st: np.ndarray,
                          start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`predict`'s torch path's sample with the detector compiled (equal, tested)."""
        cd = self.compiled
        n = obs2.shape[0]
        if cd.n != n:
            cd.reset(n)
            start = np.ones(n, dtype=bool)
        # no episode starts: the controller's own check of the flags is skipped
        action, cs = self.ctrl.predict(obs2, st[:, : self._nc],
                                       None if start is self._no_start else start)
        new = np.empty((n, self.n_states))
        new[:, : self._nc] = cs
        p = self._last_p
        if p is None or p.shape[0] != n or p.dtype != np.float32:
            p = np.empty((n, _S), dtype=np.float32)
        if not obs2.flags.c_contiguous:
            obs2 = np.ascontiguousarray(obs2)
        cd.step(obs2, st, start, new, p)
        self._last_p = p
        self._state = new
        return (action[0] if single else action), new

    def gap_source_state(self, state: np.ndarray | None = None) -> np.ndarray:
        """The FDI's rows of ``state`` (default: the last returned), a view."""
        return self._rows(state)[:, self._g0: self._nc]

    def _rows(self, state: np.ndarray | None) -> np.ndarray:
        st = self._state if state is None else np.atleast_2d(np.asarray(state, dtype=float))
        if st is None:
            raise ModelError("no state yet: call predict() first or pass state")
        return st

    def diagnosis(self, state: np.ndarray | None = None) -> Diagnosis:
        """Alarm, first isolated sensor, its learned type (-1: isolated by rule 0), set."""
        st = self._rows(state)
        d = self.fdi.diagnosis(st[:, self._g0: self._nc])
        types = st[:, self._nc + _S:self._nc + 2 * _S].astype(np.int64)
        iso = d.isolated
        ft = np.where(iso >= 0, types[np.arange(len(iso)), np.maximum(iso, 0)], 0)
        ft = np.where(d.alarm & (ft <= 0), UNKNOWN_TYPE, ft)
        return Diagnosis(d.alarm, iso, ft, d.isolated_mask)

    def signals(self, state: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The FDI's signals and ``p_fault_<sensor>`` of the last sample."""
        st = self._rows(state)
        out = self.fdi.signals(st[:, self._g0: self._nc])
        p = self._last_p if self._last_p is not None and len(self._last_p) == len(st) \
            else np.full((len(st), _S), np.nan)
        for j, s in enumerate(SENSORS):
            out[f"p_fault_{s}"] = p[:, j].copy()
        return out


def clf_ftc(env_params: Any = None, dt: float = 1e-3, detector: Any = None) -> ClassifierFTC:
    """The registry's ``clf-ftc`` (the shipped detector) or ``clf-ftc:<model folder>``."""
    return ClassifierFTC(detector, env_params, dt)


def clf_i_ftc(env_params: Any = None, dt: float = 1e-3, detector: Any = None
              ) -> ClassifierFTC:
    """The registry's ``clf-i-ftc`` (``paper-i-ftc`` with the shipped detector's isolation)
    or ``clf-i-ftc:<model folder>``."""
    return ClassifierFTC(detector, env_params, dt, controller="paper-i")
