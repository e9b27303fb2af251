"""One evaluation loop for every policy: run an episode, record it, score it.

:func:`rollout` runs one episode of ``MaglevEMS-v0`` (``gym.make``) for a
policy, scenario and seed; :func:`rollout_vector` runs several seeds at once
on the native vector env (``gym.make_vec(..., vectorization_mode=
"vector_entry_point")``), each sub-env stopped at its first episode end.
Sub-env ``i`` reset with seed ``seeds[i]`` reproduces a single env reset with
that seed, so both give the same :class:`EpisodeRecord` (and metrics) for the
same seed, provided the policy treats the envs of a batch independently.

**Loop.** ``obs_0 = reset(seed, options={"scenario": scenario})``; then for
``k = 0, 1, ...``: ``action_k, state = policy.predict(obs_k[None], state=state,
episode_start=[k == 0])``, record sample ``k``, stop if the episode has ended,
else ``obs_{k+1} = step(action_k)``. The policy therefore also sees the final
observation (its action there is recorded but never applied), so its
diagnosis at the end of the episode is recorded too. The time limit is
``round(scenario.duration / dt)`` steps when the scenario has a duration,
else the registered 5000.

**Recorded samples** (``T + 1`` for an episode of ``T`` steps, index ``k`` at
``t_k = k dt``; see :mod:`maglev_gym.evaluation.metrics`): ``t``, true ``gap`` [m],
``zddot`` [m/s^2], ``current`` [A], ``voltage`` (applied, [V]); with
``record_signals``: ``obs`` (measured, ``(T + 1, n_sensors)``), ``flux`` [T],
``fault_active`` (per sensor), ``action``, and the policy's ``signals``
(:class:`~maglev_gym.evaluation.registry.SignalProvider`). If the policy is a
:class:`~maglev_gym.evaluation.registry.Diagnoser`: ``alarm`` (bool) and ``isolated``
(sensor index, ``-1`` none), always recorded. ``reward``: the env's reward of the
step that ended at ``t_k`` (0 at ``k = 0``), always recorded; its sum is the
``episode_return`` metric.

**Privileged (reference) policies**
(:class:`~maglev_gym.evaluation.interfaces.PrivilegedPolicy`): before ``predict`` of
sample ``k`` the loop calls ``policy.observe_truth(GroundTruth.from_info(k, info_k))``
with the env's per-sensor fault flags, labels and onsets at ``t_k``; no other policy
is handed them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import maglev_gym  # noqa: F401  (registers MaglevEMS-v0)
from maglev_gym.config import EpisodeConfig
from maglev_gym.errors import MaglevGymError
from maglev_gym.evaluation.interfaces import (
    Diagnoser,
    GroundTruth,
    Policy,
    SignalProvider,
    as_diagnosis,
    is_privileged,
)
from maglev_gym.evaluation.metrics import episode_metrics
from maglev_gym.scenarios import Scenario, get_scenario

__all__ = ["RolloutError", "EpisodeRecord", "EpisodeSummary", "StepSample", "rollout",
           "rollout_vector", "rollout_stream", "run_vector", "start_vector", "resolve_scenario"]

ENV_ID = "MaglevEMS-v0"


class RolloutError(MaglevGymError, ValueError):
    """Bad rollout argument (seeds, scenario, env kwargs) or a misbehaving policy."""


@dataclass
class EpisodeRecord:
    """One recorded episode (arrays indexed by sample ``k``, module docstring).

    Attributes:
        scenario: Scenario name.
        seed: Reset seed.
        t: Sample times [s], ``(n,)``.
        gap: True air gap ``G`` [m].
        zddot: True carriage acceleration [m/s^2].
        current: True coil current [A].
        voltage: Applied coil voltage [V].
        obs: Measured observations ``(n, n_sensors)`` (``None`` if not recorded).
        flux: True flux density [T] (``None`` if not recorded).
        fault_active: Per-sensor fault flags ``(n, n_sensors)`` (or ``None``).
        fault_label: Per-sensor fault type codes ``(n, n_sensors)`` (``info["fault_label"]``,
            0 healthy; or ``None``).
        action: Policy action ``(n,)`` (the last one is not applied; or ``None``).
        reward: The env's reward of the step ending at each sample ``(n,)`` (0 at
            ``k = 0``; ``None`` if not recorded).
        alarm: Diagnoser alarm ``(n,)`` bool, ``None`` without a diagnoser.
        isolated: Diagnoser's isolated sensor ``(n,)`` int (-1 none), or ``None``.
        isolated_mask: Diagnoser's isolated sensors ``(n, n_sensors)`` bool, when its
            :class:`~maglev_gym.evaluation.interfaces.Diagnosis` gives one; else ``None``.
        fault_type: Diagnoser's diagnosed fault type code ``(n,)`` (-1 unknown), or ``None``.
        signals: The policy's exposed signals, name -> ``(n,)``.
        terminated: The episode ended by termination.
        truncated: The episode reached its time limit.
        termination_reason: ``"contact"``, ``"lift_lost"``, ``"non_finite"`` or ``""``.
        G_o: Nominal gap of the episode's plant [m].
        I_eq: Equilibrium current of the episode's plant at ``G_o`` [A].
        u_o: Nominal voltage ``R I_o`` [V].
        I_o: Nominal current of the plant [A].
        B_o: Nominal flux density of the plant [T].
        dt: Control period [s].
        gradient_start: Start of the gradient transition [s] when the track is
            the gradient alone (mode ``deterministic``); ``None`` otherwise (no
            gradient, or roughness too: no settling time then).
        fault_onset: Earliest fault onset of the scenario [s] (``inf``: no fault).
        fault_sensors: Indices of the sensors the scenario's faults act on.
        fault_sensor_onsets: Earliest fault onset [s] of each entry of ``fault_sensors``.
        sensor_names: Observation's sensor names.
    """

    scenario: str
    seed: int
    t: np.ndarray
    gap: np.ndarray
    zddot: np.ndarray
    current: np.ndarray
    voltage: np.ndarray
    terminated: bool
    truncated: bool
    termination_reason: str
    G_o: float
    I_eq: float
    u_o: float
    I_o: float
    B_o: float
    dt: float
    gradient_start: float | None
    fault_onset: float
    fault_sensors: tuple[int, ...]
    sensor_names: tuple[str, ...]
    obs: np.ndarray | None = None
    flux: np.ndarray | None = None
    fault_active: np.ndarray | None = None
    fault_label: np.ndarray | None = None
    action: np.ndarray | None = None
    alarm: np.ndarray | None = None
    isolated: np.ndarray | None = None
    fault_type: np.ndarray | None = None
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    isolated_mask: np.ndarray | None = None
    fault_sensor_onsets: tuple[float, ...] | None = None
    reward: np.ndarray | None = None

    @property
    def gap_deviation(self) -> np.ndarray:
        """``G - G_o`` [m]."""
        return self.gap - self.G_o

    @property
    def measured_gap(self) -> np.ndarray | None:
        """Gap sensor reading [m] (``obs[:, 0]``), or ``None`` if obs were not recorded."""
        return None if self.obs is None else self.obs[:, 0]

    @property
    def calculated_gap(self) -> np.ndarray | None:
        """Gap from the measured current and flux, ``G_o B_o I / (I_o B)`` [m] (spec sec. 9).

        ``None`` if obs were not recorded; NaN where the measured flux is 0.
        """
        if self.obs is None or self.obs.shape[1] < 3:
            return None
        b = self.obs[:, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            g = self.G_o * self.B_o * self.obs[:, 2] / (self.I_o * b)
        return np.where(b != 0, g, np.nan)

    def metrics(self, **kwargs: Any) -> dict[str, Any]:
        """:func:`~maglev_gym.evaluation.metrics.episode_metrics` of this episode (kwargs on)."""
        return episode_metrics(self, **kwargs)


@dataclass(frozen=True)
class StepSample:
    """What a step observer receives at sample ``k`` (arrays over the batch's envs).

    Attributes:
        k: Sample index (``t_k = k dt``).
        obs: Observation ``(n_envs, n_sensors)``.
        info: The env's info (single env: values with a leading env axis of 1).
        action: The policy's action ``(n_envs, 1)``.
        diagnosis: The policy's :class:`~maglev_gym.evaluation.interfaces.Diagnosis`,
            or ``None`` without a diagnoser.
        signals: The policy's signals (empty without a signal provider).
        reward: The env's reward ``(n_envs,)`` of the step that led to sample ``k``
            (0 at ``k = 0``; ``None`` where the loop does not pass it).
    """

    k: int
    obs: np.ndarray
    info: dict[str, Any]
    action: np.ndarray
    diagnosis: Any
    signals: dict[str, np.ndarray]
    reward: np.ndarray | None = None


# ----------------------------------------------------------------- helpers
def resolve_scenario(scenario: str | Scenario) -> Scenario:
    """A :class:`Scenario` from a catalogue name or a Scenario.

    Raises:
        maglev_gym.scenarios.ScenarioError: unknown name.
        RolloutError: neither a name nor a Scenario.
    """
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, str):
        return get_scenario(scenario)
    raise RolloutError(f"scenario must be a name or a Scenario, got {type(scenario).__name__}")


def _max_steps(scenario: Scenario, dt: float) -> int | None:
    if scenario.duration is None:
        return None
    return max(1, int(round(scenario.duration / dt)))


def _env_kwargs(env_kwargs: dict[str, Any] | None) -> dict[str, Any]:
    kw = dict(env_kwargs or {})
    for bad in ("scenario", "num_envs", "vectorization_mode"):
        if bad in kw:
            raise RolloutError(f"env_kwargs may not set {bad!r} (rollout sets it)")
    return kw


def _fault_info(scenario: Scenario, sensor_names: Sequence[str]
                ) -> tuple[float, tuple[int, ...], tuple[float, ...]]:
    """Earliest onset, faulty sensor indices and the earliest onset of each."""
    onset = math.inf
    sensors: list[int] = []
    onsets: list[float] = []
    for f in scenario.faults:
        on = float(f.get("onset", 0.0))
        onset = min(onset, on)
        name = f.get("sensor")
        if name in sensor_names:
            idx = list(sensor_names).index(name)
            if idx not in sensors:
                sensors.append(idx)
                onsets.append(on)
            else:
                j = sensors.index(idx)
                onsets[j] = min(onsets[j], on)
    return onset, tuple(sensors), tuple(onsets)


def _check_seed(seed: Any) -> int:
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise RolloutError(f"seed = {seed!r} must be an integer >= 0")
    return int(seed)


class _Recorder:
    """Preallocated per-env buffers ``(n_envs, capacity)``; grows if needed."""

    def __init__(self, n: int, capacity: int, n_sensors: int, full: bool,
                 diagnoser: bool, signaller: bool) -> None:
        self.n = n
        self.cap = capacity
        self.full = full
        self.diag = diagnoser
        self.sig = signaller and full
        names = ["t", "gap", "zddot", "current", "voltage", "reward"]
        if full:
            names += ["flux", "action"]
        self.buf: dict[str, np.ndarray] = {k: np.empty((n, capacity)) for k in names}
        if full:
            self.buf["obs"] = np.empty((n, capacity, n_sensors))
            self.buf["fault_active"] = np.zeros((n, capacity, n_sensors), dtype=bool)
            self.buf["fault_label"] = np.zeros((n, capacity, n_sensors), dtype=np.int64)
        if diagnoser:
            self.buf["alarm"] = np.zeros((n, capacity), dtype=bool)
            self.buf["isolated"] = np.full((n, capacity), -1, dtype=np.int64)
            self.buf["fault_type"] = np.zeros((n, capacity), dtype=np.int64)
        self.signals: dict[str, np.ndarray] = {}

    def _grow(self) -> None:
        for k, v in list(self.buf.items()):
            pad = np.zeros((v.shape[0], self.cap) + v.shape[2:], dtype=v.dtype)
            self.buf[k] = np.concatenate([v, pad], axis=1)
        for k, v in list(self.signals.items()):
            self.signals[k] = np.concatenate([v, np.full_like(v, np.nan)], axis=1)
        self.cap *= 2

    def add(self, k: int, obs: np.ndarray, info: dict[str, Any], action: np.ndarray,
            policy: Any, state: Any, observers: Sequence[Any] = (),
            reward: Any = 0.0) -> None:
        if k >= self.cap:
            self._grow()
        b = self.buf
        b["reward"][:, k] = reward
        b["t"][:, k] = info["time"]
        b["gap"][:, k] = info["true_gap"]
        b["zddot"][:, k] = info["zddot"]
        b["current"][:, k] = info["current"]
        b["voltage"][:, k] = info["voltage"]
        if self.full:
            b["flux"][:, k] = info["flux"]
            b["action"][:, k] = np.asarray(action, dtype=np.float64).reshape(self.n, -1)[:, 0]
            b["obs"][:, k] = obs
            b["fault_active"][:, k] = info["fault_active"]
            b["fault_label"][:, k] = info["fault_label"]
        diag = sig = None
        if self.diag:
            diag = as_diagnosis(policy.diagnosis(state), self.n)
            b["alarm"][:, k] = diag.alarm
            b["isolated"][:, k] = diag.isolated
            b["fault_type"][:, k] = diag.fault_type
            if diag.isolated_mask is not None:
                m = diag.isolated_mask
                if "isolated_mask" not in b:
                    b["isolated_mask"] = np.zeros((self.n, self.cap, m.shape[1]), dtype=bool)
                b["isolated_mask"][:, k] = m
        if self.sig or (observers and isinstance(policy, SignalProvider)):
            sig = policy.signals(state)
        if self.sig:
            for name, val in sig.items():
                if name not in self.signals:
                    self.signals[name] = np.full((self.n, self.cap), np.nan)
                self.signals[name][:, k] = np.asarray(val, dtype=np.float64).reshape(self.n)
        if observers:
            rew = np.broadcast_to(np.asarray(reward, dtype=np.float64), (self.n,))
            for obs_fn in observers:
                obs_fn(StepSample(k, obs, info, action, diag, sig or {}, rew))

    def record(self, i: int, length: int, **meta: Any) -> EpisodeRecord:
        b = self.buf
        get = {k: v[i, :length].copy() for k, v in b.items()}
        return EpisodeRecord(
            t=get["t"], gap=get["gap"], zddot=get["zddot"], current=get["current"],
            voltage=get["voltage"], obs=get.get("obs"), flux=get.get("flux"),
            fault_active=get.get("fault_active"), action=get.get("action"),
            alarm=get.get("alarm"), isolated=get.get("isolated"),
            fault_label=get.get("fault_label"), fault_type=get.get("fault_type"),
            isolated_mask=get.get("isolated_mask"), reward=get["reward"],
            signals={k: v[i, :length].copy() for k, v in self.signals.items()},
            **meta,
        )


def _meta(scenario: Scenario, cfg: EpisodeConfig, seed: int, dt: float,
          sensor_names: Sequence[str]) -> dict[str, Any]:
    p = cfg.params
    tr = cfg.track
    onset, sensors, sensor_onsets = _fault_info(scenario, sensor_names)
    # settling is only defined for the gradient alone (a rough response never settles)
    has_gradient = tr.deterministic and not tr.stochastic and tr.final_velocity != 0.0
    return {
        "scenario": scenario.name, "seed": seed, "G_o": p.G_o, "I_eq": float(p.I_eq),
        "u_o": p.u_o, "I_o": p.I_o, "B_o": p.B_o, "dt": dt,
        "gradient_start": float(tr.start_time) if has_gradient else None,
        "fault_onset": onset, "fault_sensors": sensors, "sensor_names": tuple(sensor_names),
        "fault_sensor_onsets": sensor_onsets,
    }


def _batch(info: dict[str, Any]) -> dict[str, Any]:
    keys = ("time", "true_gap", "zddot", "current", "voltage", "flux")
    out = {k: np.array([info[k]], dtype=np.float64) for k in keys}
    out["fault_active"] = np.asarray(info["fault_active"], dtype=bool)[None, :]
    out["fault_label"] = np.asarray(info["fault_label"], dtype=np.int64)[None, :]
    out["fault_onset"] = np.asarray(info["fault_onset"], dtype=np.float64)[None, :]
    return out


def _predict(policy: Policy, obs: np.ndarray, state: Any, start: np.ndarray):
    action, state = policy.predict(obs, state=state, episode_start=start, deterministic=True)
    action = np.asarray(action, dtype=np.float64)
    if action.size != obs.shape[0]:
        raise RolloutError(
            f"policy returned an action of shape {action.shape} for {obs.shape[0]} env(s); "
            f"expected ({obs.shape[0]}, 1)"
        )
    return action.reshape(obs.shape[0], 1), state


def _reset_vector(venv: Any, seeds: list[int], options: dict[str, Any]):
    """Reset with per-env seeds: an int when they are consecutive, else the list."""
    if seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return venv.reset(seed=seeds[0], options=options)
    try:
        return venv.reset(seed=list(seeds), options=options)
    except gym.error.Error as exc:
        raise RolloutError(
            f"the vector env cannot take the seed list {seeds} ({exc}); use consecutive "
            "seeds or rollout() per seed"
        ) from exc


# ----------------------------------------------------------------- rollouts
def _make_kwargs(sc: Any, env_kwargs: dict[str, Any] | None) -> tuple[dict[str, Any], float]:
    """``(gym.make kwargs, dt)`` for a scenario: the episode length from its duration."""
    kw = _env_kwargs(env_kwargs)
    dt = float(kw.get("dt", 1e-3))
    steps = _max_steps(sc, dt)
    if steps is not None:
        kw["max_episode_steps"] = steps
    return kw, dt


def rollout(
    policy: Policy,
    scenario: str | Scenario,
    seed: int,
    env_kwargs: dict[str, Any] | None = None,
    record_signals: bool = True,
    observers: Sequence[Any] = (),
) -> EpisodeRecord:
    """Run one episode of ``MaglevEMS-v0`` with ``policy`` and record it.

    Args:
        policy: Any :class:`~maglev_gym.evaluation.interfaces.Policy` (optionally a
            ``Diagnoser`` / ``SignalProvider``, :mod:`maglev_gym.evaluation.interfaces`).
        scenario: Catalogue name or :class:`~maglev_gym.scenarios.Scenario`.
        seed: Reset seed (integer >= 0).
        env_kwargs: Extra ``gym.make`` keyword arguments (``dt``, ``sensors``, ...).
        record_signals: Also record observations, flux, fault flags and labels,
            actions and policy signals (the control metrics need none of them; the
            classification metrics need the fault flags and labels).
        observers: Callables ``observer(sample: StepSample)`` called at every
            recorded sample with the batch's observation, info, action, the
            policy's diagnosis and signals (e.g. to calibrate thresholds on
            residuals without writing another loop).

    Returns:
        The :class:`EpisodeRecord`.

    Raises:
        RolloutError: bad seed, scenario or env kwargs, or a wrong action shape.
        maglev_gym.scenarios.ScenarioError: unknown scenario name.
    """
    seed = _check_seed(seed)
    sc = resolve_scenario(scenario)
    kw, dt = _make_kwargs(sc, env_kwargs)
    kw.setdefault("disable_env_checker", True)
    env = gym.make(ENV_ID, **kw)
    try:
        base = env.unwrapped
        limit = kw.get("max_episode_steps") or env.spec.max_episode_steps
        obs, info = env.reset(seed=seed, options={"scenario": sc})
        rec = _Recorder(1, (limit or 5000) + 1, len(base.sensor_names), record_signals,
                        isinstance(policy, Diagnoser), isinstance(policy, SignalProvider))
        if hasattr(policy, "reset"):
            policy.reset()
        privileged = is_privileged(policy)
        state = None
        start = np.ones(1, dtype=bool)
        not_start = np.zeros(1, dtype=bool)
        k = 0
        terminated = truncated = False
        reason = ""
        reward = 0.0
        while True:
            obs2 = np.asarray(obs, dtype=np.float64)[None, :]
            binfo = _batch(info)
            if privileged:
                policy.observe_truth(GroundTruth.from_info(k, binfo))
            action, state = _predict(policy, obs2, state, start if k == 0 else not_start)
            rec.add(k, obs2, binfo, action, policy, state, observers, reward)
            if terminated or truncated:
                break
            obs, reward, terminated, truncated, info = env.step(action[0].astype(np.float32))
            reward = float(reward)
            if terminated:
                reason = str(info.get("termination_reason", ""))
            k += 1
        meta = _meta(sc, base.config, seed, base.dt, base.sensor_names)
        return rec.record(0, k + 1, terminated=bool(terminated), truncated=bool(truncated),
                          termination_reason=reason, **meta)
    finally:
        env.close()


def _resolve_many(scenario: Any, n: int) -> list[Scenario]:
    """One Scenario per sub-env from a scenario or a sequence of ``n`` of them."""
    if isinstance(scenario, (str, Scenario)):
        return [resolve_scenario(scenario)] * n
    if isinstance(scenario, Sequence):
        scs = [resolve_scenario(s) for s in scenario]
        if len(scs) != n:
            raise RolloutError(f"{len(scs)} scenarios for {n} seeds: give one per seed")
        return scs
    raise RolloutError(f"scenario must be a name, a Scenario or a list of them, got "
                       f"{type(scenario).__name__}")


def _vector_kwargs(scs: list[Scenario], env_kwargs: dict[str, Any] | None) -> dict[str, Any]:
    """``gym.make_vec`` kwargs: the time limit covers every scenario's duration (the env
    truncates each sub-env at its own)."""
    kw = _env_kwargs(env_kwargs)
    kw.pop("disable_env_checker", None)
    dt = float(kw.get("dt", 1e-3))
    steps = [_max_steps(sc, dt) for sc in scs]
    if all(s is not None for s in steps):
        kw["max_episode_steps"] = max(steps)
    elif any(s is not None and s > 5000 for s in steps):
        raise RolloutError("scenarios without a duration (5000 steps) cannot share a vector "
                           "run with ones longer than that; run them separately")
    return kw


class _VectorRun:
    """The vector loop shared by :func:`rollout_vector` and :func:`rollout_stream`.

    Sub-env ``i`` is reset with ``seeds[i]`` and ``scenarios[i]`` and followed to its
    first episode end; ``on_sample(k, obs, info, action, state, valid, reward)`` is called
    at every sample ``k`` (``valid``: sub-envs whose episode the sample belongs to;
    ``reward``: ``(n,)`` the step's rewards, zeros at ``k = 0``).
    """

    def __init__(self, policy: Policy, scenario: Any, seeds: Sequence[int],
                 env_kwargs: dict[str, Any] | None) -> None:
        self.seeds = [_check_seed(s) for s in seeds]
        if not self.seeds:
            raise RolloutError("seeds must be a non-empty sequence of integers >= 0")
        self.n = len(self.seeds)
        self.scenarios = _resolve_many(scenario, self.n)
        self.kw = _vector_kwargs(self.scenarios, env_kwargs)
        self.policy = policy

    def start(self) -> tuple[Any, Any, dict[str, Any]]:
        """The vector env reset for the run: ``(venv, obs, info)`` (the caller closes it)."""
        venv = gym.make_vec(ENV_ID, num_envs=self.n, vectorization_mode="vector_entry_point",
                            **self.kw)
        try:
            self.base = venv.unwrapped
            first = self.scenarios[0]
            options = ({"scenario": first} if all(s is first for s in self.scenarios)
                       else {"per_env": [{"scenario": s} for s in self.scenarios]})
            obs, info = _reset_vector(venv, self.seeds, options)
            self.configs = list(self.base.configs)
        except BaseException:
            venv.close()
            raise
        return venv, obs, info

    def run(self, on_sample) -> None:
        n, policy = self.n, self.policy
        venv, obs, info = self.start()
        try:
            if hasattr(policy, "reset"):
                policy.reset()
            privileged = is_privileged(policy)
            reward = np.zeros(n)
            state = None
            start = np.ones(n, dtype=bool)
            not_start = np.zeros(n, dtype=bool)
            alive = np.ones(n, dtype=bool)
            valid = np.ones(n, dtype=bool)
            self.ends = np.full(n, -1, dtype=np.int64)
            self.term = np.zeros(n, dtype=bool)
            self.trunc = np.zeros(n, dtype=bool)
            self.reasons = [""] * n
            k = 0
            while True:
                obs2 = np.asarray(obs, dtype=np.float64)
                if privileged:
                    policy.observe_truth(GroundTruth.from_info(k, info))
                action, state = _predict(policy, obs2, state, start if k == 0 else not_start)
                on_sample(k, obs2, info, action, state, valid, reward)
                if not alive.any():
                    break
                obs, reward, te, tr, info = venv.step(action.astype(np.float32))
                reward = np.asarray(reward, dtype=np.float64)
                k += 1
                valid = alive.copy()  # the sample after the last step still belongs
                ended = alive & (np.asarray(te) | np.asarray(tr))
                for i in np.flatnonzero(ended):
                    self.ends[i] = k
                    self.term[i] = bool(te[i])
                    self.trunc[i] = bool(tr[i])
                    if self.term[i]:
                        self.reasons[i] = str(info["termination_reason"][i])
                alive &= ~ended
        finally:
            venv.close()

    def meta(self, i: int) -> dict[str, Any]:
        return _meta(self.scenarios[i], self.configs[i], self.seeds[i], self.base.dt,
                     self.base.sensor_names)

    def outcome(self, i: int) -> dict[str, Any]:
        return {"terminated": bool(self.term[i]), "truncated": bool(self.trunc[i]),
                "termination_reason": self.reasons[i]}


def rollout_vector(
    policy: Policy,
    scenario: str | Scenario | Sequence[str | Scenario],
    seeds: Sequence[int],
    env_kwargs: dict[str, Any] | None = None,
    record_signals: bool = True,
    observers: Sequence[Any] = (),
) -> list[EpisodeRecord]:
    """Run one episode per seed at once on the native vector env.

    Same loop, recording and result as :func:`rollout` for each seed (sub-env
    ``i`` is reset with ``seeds[i]`` and stopped at its first episode end; the
    steps it takes afterwards, autoreset, are discarded). The policy gets the
    whole batch ``(n_envs, obs_dim)`` at once and must treat its rows
    independently for the records to equal :func:`rollout`'s.

    Args:
        policy: See :func:`rollout`.
        scenario: Catalogue name or Scenario for every seed, or a list with one
            per seed (e.g. :func:`maglev_gym.scenarios.fixed_split`): sub-env
            ``i`` then runs ``scenario[i]``, each truncated at its own duration.
        seeds: Integer seeds >= 0 (one sub-env each).
        env_kwargs: Extra ``gym.make_vec`` keyword arguments.
        record_signals: See :func:`rollout`.
        observers: See :func:`rollout` (arrays there are ``(n_envs, ...)``;
            a sub-env's samples after its episode end belong to its autoreset).

    Returns:
        One :class:`EpisodeRecord` per seed, in ``seeds`` order.

    Raises:
        RolloutError: no seeds or bad ones, bad scenarios or env kwargs, wrong
            action shape.
    """
    run = _VectorRun(policy, scenario, seeds, env_kwargs)
    limit = run.kw.get("max_episode_steps") or 5000
    holder: dict[str, _Recorder] = {}

    def on_sample(k, obs, info, action, state, valid, reward):
        if "rec" not in holder:
            holder["rec"] = _Recorder(run.n, limit + 1, obs.shape[1], record_signals,
                                      isinstance(policy, Diagnoser),
                                      isinstance(policy, SignalProvider))
        holder["rec"].add(k, obs, info, action, policy, state, observers, reward)

    run.run(on_sample)
    rec = holder["rec"]
    return [rec.record(i, int(run.ends[i]) + 1, **run.outcome(i), **run.meta(i))
            for i in range(run.n)]


def run_vector(policy: Policy, scenario: str | Scenario | Sequence[str | Scenario],
               seeds: Sequence[int], on_sample: Any,
               env_kwargs: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """:func:`rollout_vector`'s loop alone, recording nothing: the caller's ``on_sample``.

    ``on_sample(k, obs, info, action, state, valid, reward)`` is called at every sample
    ``k`` with the batch's ``(n_envs, obs_dim)`` float64 observation, the env's info, the
    policy's ``(n_envs, 1)`` action and state, ``valid`` (bool ``(n_envs,)``: the
    sub-envs whose episode the sample belongs to) and the ``(n_envs,)`` reward of the
    step that led to the sample (0 at ``k = 0``); it may change the policy's state
    in place (e.g. an external isolation).

    Returns:
        Per seed ``{"length": samples, "terminated", "truncated", "termination_reason"}``
        (``length``: as ``len(record.t)`` of :func:`rollout_vector`).
    """
    run = _VectorRun(policy, scenario, seeds, env_kwargs)
    run.run(on_sample)
    return [{"length": int(run.ends[i]) + 1, **run.outcome(i)} for i in range(run.n)]


def start_vector(scenario: str | Scenario | Sequence[str | Scenario], seeds: Sequence[int],
                 env_kwargs: dict[str, Any] | None = None) -> tuple[Any, Any, dict[str, Any]]:
    """The native vector env built and reset exactly as :func:`run_vector` starts its loop.

    For a loop that steps the env's arrays itself (:mod:`training.fdi.fused`); the
    caller closes the env.

    Returns:
        ``(venv, obs, info)``: the env, its first observation and info.

    Raises:
        RolloutError: as :func:`run_vector`.
    """
    return _VectorRun(None, scenario, seeds, env_kwargs).start()


@dataclass
class EpisodeSummary:
    """One streamed episode: its metrics, without traces (:func:`rollout_stream`).

    Attributes:
        scenario, seed: As :class:`EpisodeRecord`.
        metrics: :func:`~maglev_gym.evaluation.metrics.episode_metrics`' dict.
        terminated, truncated, termination_reason: As :class:`EpisodeRecord`.
    """

    scenario: str
    seed: int
    metrics: dict[str, Any]
    terminated: bool
    truncated: bool
    termination_reason: str


def rollout_stream(
    policy: Policy,
    scenario: str | Scenario | Sequence[str | Scenario],
    seeds: Sequence[int],
    env_kwargs: dict[str, Any] | None = None,
    observers: Sequence[Any] = (),
    transient: float | None = None,
) -> tuple[list[EpisodeSummary], Any]:
    """:func:`rollout_vector` that keeps no traces: memory does not grow with episode length.

    The metrics are accumulated sample by sample
    (:class:`~maglev_gym.evaluation.metrics.StreamingMetrics`, the same definitions)
    and, for a diagnoser, the per-step classification counts
    (:class:`~maglev_gym.evaluation.classification.ClassificationCounts`) over all
    episodes. Observers still see every sample.

    Returns:
        ``(one EpisodeSummary per seed, ClassificationCounts or None)``.
    """
    from maglev_gym.evaluation.classification import ClassificationCounts
    from maglev_gym.evaluation.metrics import StreamingMetrics

    run = _VectorRun(policy, scenario, seeds, env_kwargs)
    diag = isinstance(policy, Diagnoser)
    sig = isinstance(policy, SignalProvider)
    acc: dict[str, Any] = {}

    def on_sample(k, obs, info, action, state, valid, reward):
        if "m" not in acc:
            acc["m"] = StreamingMetrics([run.meta(i) for i in range(run.n)], diag,
                                        transient)
            acc["c"] = ClassificationCounts(run.base.sensor_names) if diag else None
        d = as_diagnosis(policy.diagnosis(state), run.n) if diag else None
        acc["m"].add(valid, info["time"], info["true_gap"], info["zddot"], info["current"],
                     info["voltage"], None if d is None else d.alarm,
                     None if d is None else d.isolated,
                     None if d is None else d.isolated_mask, reward=reward)
        if d is not None and valid.any():
            acc["c"].add_steps(np.asarray(info["fault_active"])[valid],
                               np.asarray(info["fault_label"])[valid], d.alarm[valid],
                               d.isolated[valid], d.fault_type[valid])
        if observers:
            sample = StepSample(k, obs, info, action, d, policy.signals(state) if sig else {},
                                reward)
            for fn in observers:
                fn(sample)

    run.run(on_sample)
    m, counts = acc["m"], acc["c"]
    out = []
    for i in range(run.n):
        oc = run.outcome(i)
        res = m.result(i, oc["terminated"], oc["truncated"])
        out.append(EpisodeSummary(run.scenarios[i].name, run.seeds[i], res, **oc))
        if counts is not None:
            onset = float(m.onset[i])
            if math.isfinite(onset) and onset <= float(m.t_last[i]):
                counts.add_delay(res["detection_delay"])
    return out, counts
