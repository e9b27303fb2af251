"""A learned policy's own observation pipeline and action map (numpy, per-env state).

The env's observation stays ``[gap, flux, current]`` (raw, noisy, faulty). What a
network sees is built here, the same in training (:mod:`training.rl.wrappers`) and
in the shipped policy's ``predict()`` (:mod:`training.rl.policy`):

* **scaled deviations** from the nominal operating point: gap ``(G - G_o)/5 mm``,
  flux ``(B - B_o)/0.1 T``, current ``(I - I_o)/1 A``, each clipped to +-5.
  With a residual on a fault-tolerant baseline (``paper-ftc``) the gap and flux
  are the FDI's ``gap_used``/``flux_used`` (the fused, fault-isolated signals),
  so the network sees what the baseline trusts, not a failed sensor;
* a **frame stack** of the last ``frame_stack`` such triples (velocity and
  acceleration are differences of them), oldest first;
* a **leaky integral of the gap error**, ``z' = e - z/tau``, scaled by
  ``1/(tau 5 mm)`` (the env gives no integral action and gamma 0.99 sees only
  ~100 ms: end-to-end PPO with a plain frame stack drifts 10 mm in ~1 s,
  ``docs/rl.md``);
* the **previous learned action**;
* with a residual: the **baseline's action** and its **FDI alarm** (0/1).

Action: the network's output ``a_n`` in [-1, 1]. End-to-end: the env action is
``a_n``. Residual: ``clip(a_b + (authority / u_span) a_n, -1, 1)`` with ``a_b``
the baseline's action (``authority`` in volts, 90 V by default), so a zero
output is exactly the baseline. The baseline's FDI models the coil circuit from
the applied voltage, so its ``u_prev`` state column is set to the voltage
actually applied (the residual included); otherwise the residual would look
like a fault to it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from maglev_gym.errors import MaglevGymError
from maglev_gym.params import EMSParams

__all__ = ["PipelineConfig", "Pipeline", "PipelineError", "GAP_SCALE", "FLUX_SCALE",
           "CURRENT_SCALE"]

GAP_SCALE = 5e-3
"""Gap deviation per unit feature [m]."""
FLUX_SCALE = 0.1
"""Flux deviation per unit feature [T]."""
CURRENT_SCALE = 1.0
"""Current deviation per unit feature [A]."""
_CLIP = 5.0
_U_PREV = 2  # the classical controller's state column of the applied voltage


class PipelineError(MaglevGymError, ValueError):
    """Bad pipeline configuration or input (the message names the value and the range)."""


@dataclass(frozen=True)
class PipelineConfig:
    """What a policy's observation pipeline does (saved as ``pipeline.json``).

    Attributes:
        residual: Registered name of the baseline the policy corrects
            (``"paper-ftc"``), or ``None`` for an end-to-end policy.
        authority: Voltage span of the learned part [V] (residual: the
            correction's; end-to-end: must equal ``u_span``).
        frame_stack: Number of stacked frames (>= 1).
        integral_tau: Time constant of the leaky gap-error integral [s] (> 0).
        u_span: The env's volts per unit action.
        dt: Control period [s].
    """

    residual: str | None = "paper-ftc"
    authority: float = 90.0
    frame_stack: int = 4
    integral_tau: float = 1.0
    u_span: float = 300.0
    dt: float = 1e-3

    def __post_init__(self) -> None:
        if self.residual is not None and (not isinstance(self.residual, str)
                                          or not self.residual.strip()):
            raise PipelineError(f"residual = {self.residual!r} must be None or a policy name")
        for name, lo in (("authority", 0.0), ("integral_tau", 0.0), ("u_span", 0.0),
                         ("dt", 0.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and v > lo):
                raise PipelineError(f"{name} = {v!r} must be a finite number > {lo}")
        if not 0 < self.authority <= self.u_span:
            raise PipelineError(f"authority = {self.authority!r} V must be in (0, u_span = "
                                f"{self.u_span!r}]")
        if self.residual is None and self.authority != self.u_span:
            raise PipelineError(f"end-to-end: authority = {self.authority!r} V must equal "
                                f"u_span = {self.u_span!r}")
        fs = self.frame_stack
        if isinstance(fs, bool) or not isinstance(fs, (int, np.integer)) or not 1 <= fs <= 64:
            raise PipelineError(f"frame_stack = {fs!r} must be an integer in [1, 64]")

    @property
    def n_features(self) -> int:
        """Length of the feature vector."""
        return 3 * self.frame_stack + 2 + (2 if self.residual is not None else 0)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PipelineConfig:
        """Inverse of :meth:`to_dict`.

        Raises:
            PipelineError: unknown keys or bad values.
        """
        known = {f.name for f in fields(cls)}
        bad = sorted(set(d) - known)
        if bad:
            raise PipelineError(f"unknown pipeline keys {bad}; allowed: {sorted(known)}")
        return cls(**d)


class Pipeline:
    """Features and env actions for a batch of envs, with per-env state.

    Args:
        config: The :class:`PipelineConfig`.
        params: Plant parameters the baseline is built for (``None``: nominal).
            The features are always scaled around the *nominal* operating point:
            the policy is not told the plant it runs on.
    """

    def __init__(self, config: PipelineConfig, params: EMSParams | None = None) -> None:
        self.config = config
        nom = EMSParams()
        self._op = np.array([nom.G_o, nom.B_o, nom.I_o])
        self._scale = np.array([GAP_SCALE, FLUX_SCALE, CURRENT_SCALE])
        p = params or nom
        self._u_o, self._u_min, self._u_max = float(p.u_o), float(p.u_min), float(p.u_max)
        self.baseline = None
        if config.residual is not None:
            from maglev_gym.evaluation.registry import make_policy

            self.baseline = make_policy(config.residual, params, config.dt)
            if not (hasattr(self.baseline, "initial_state")
                    and self.baseline.initial_state(1).shape[1] > _U_PREV):
                raise PipelineError(
                    f"residual = {config.residual!r}: the baseline must be a classical "
                    "controller (state rows [x_a, x_i, u_prev, ...], baselines.controllers)")
        self._has_signals = hasattr(self.baseline, "signals")
        self._has_diag = hasattr(self.baseline, "diagnosis")
        self._gain = config.authority / config.u_span
        self.n = 0

    # --------------------------------------------------------------- state
    def reset(self, n: int) -> None:
        """Allocate fresh state for ``n`` envs."""
        k = self.config.frame_stack
        self.n = int(n)
        self.frames = np.zeros((n, k, 3))
        self.integral = np.zeros(n)
        self.prev = np.zeros(n)
        self.base_action = np.zeros(n)
        self.alarm = np.zeros(n)
        self.base_state = None if self.baseline is None else self.baseline.initial_state(n)

    def _check(self, obs: np.ndarray, episode_start: Any) -> tuple[np.ndarray, np.ndarray]:
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] < 3:
            raise PipelineError(f"observation must be (n_envs, >= 3) [gap, flux, current], "
                                f"got shape {obs.shape}")
        n = obs.shape[0]
        if episode_start is None:
            es = np.zeros(n, dtype=bool)
        else:
            es = np.asarray(episode_start).reshape(-1)
            if es.size != n or es.dtype.kind not in "biuf":
                raise PipelineError(f"episode_start must be None or {n} flags, got "
                                    f"{es.size} of dtype {es.dtype}")
            es = es.astype(bool)
        if n != self.n:
            self.reset(n)
            es = np.ones(n, dtype=bool)
        return obs, es

    # ------------------------------------------------------------ features
    def observe(self, obs: np.ndarray, episode_start: Any = None,
                rows: np.ndarray | None = None) -> np.ndarray:
        """Features ``(len(rows), n_features)`` for the raw observations of ``rows``.

        Args:
            obs: Raw env observations ``(len(rows), n_sensors)`` (all envs if
                ``rows`` is None).
            episode_start: Flags per row; true rows start a new episode (their
                state is reset first).
            rows: Env indices ``obs`` belongs to (default: all, ``0..n-1``; a
                batch of a new size resets every env).

        Raises:
            PipelineError: wrong shapes.
        """
        if rows is None:
            obs, es = self._check(obs, episode_start)
            rows = np.arange(obs.shape[0])
        else:
            rows = np.asarray(rows, dtype=np.int64)
            obs = np.asarray(obs, dtype=np.float64).reshape(len(rows), -1)
            es = (np.zeros(len(rows), dtype=bool) if episode_start is None
                  else np.asarray(episode_start, dtype=bool).reshape(-1))
        cfg = self.config
        if es.any():
            r = rows[es]
            self.frames[r] = 0.0
            self.integral[r] = 0.0
            self.prev[r] = 0.0
            self.alarm[r] = 0.0
        gap, flux = obs[:, 0], obs[:, 1]
        if self.baseline is not None:
            st = self.base_state[rows]
            a, st = self.baseline.predict(obs, state=st, episode_start=es)
            self.base_state[rows] = st
            self.base_action[rows] = np.asarray(a, dtype=np.float64).reshape(-1)
            if self._has_signals:
                sig = self.baseline.signals(st)
                gap, flux = sig["gap_used"], sig["flux_used"]
            if self._has_diag:
                self.alarm[rows] = np.asarray(self.baseline.diagnosis(st)[0], dtype=np.float64)
        frame = np.stack([gap, flux, obs[:, 2]], axis=1)
        frame = np.clip(np.nan_to_num((frame - self._op) / self._scale, nan=0.0), -_CLIP, _CLIP)
        fr = self.frames[rows]
        fr[es] = frame[es, None, :]  # a new episode's history starts filled with its first frame
        fr = np.concatenate([fr[:, 1:], frame[:, None, :]], axis=1)
        self.frames[rows] = fr
        tau = cfg.integral_tau
        self.integral[rows] += cfg.dt * (frame[:, 0] - self.integral[rows] / tau)
        parts = [fr.reshape(len(rows), -1),
                 np.clip(self.integral[rows] / tau, -_CLIP, _CLIP)[:, None],
                 self.prev[rows][:, None]]
        if self.baseline is not None:
            parts += [self.base_action[rows][:, None], self.alarm[rows][:, None]]
        return np.concatenate(parts, axis=1)

    # -------------------------------------------------------------- action
    def act(self, net_action: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """Env actions ``(len(rows), 1)`` from the network's outputs (clipped to [-1, 1]).

        Records the previous action, and for a residual writes the applied voltage
        into the baseline's state (module docstring).
        """
        if rows is None:
            rows = np.arange(self.n)
        a_n = np.asarray(net_action, dtype=np.float64).reshape(-1)
        if a_n.size != len(rows):
            raise PipelineError(f"net action has {a_n.size} entries for {len(rows)} env(s)")
        a_n = np.clip(np.nan_to_num(a_n, nan=0.0), -1.0, 1.0)
        self.prev[rows] = a_n
        if self.baseline is None:
            return a_n[:, None]
        a = np.clip(self.base_action[rows] + self._gain * a_n, -1.0, 1.0)
        u = np.clip(self._u_o + self.config.u_span * a, self._u_min, self._u_max)
        self.base_state[rows, _U_PREV] = u
        return a[:, None]
