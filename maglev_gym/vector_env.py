"""Native batched ``MaglevEMS-v0``: N quarter-cars stepped in one compiled kernel."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit

from maglev_gym.config import OptionsError
from maglev_gym.engine import BatchEngine, fault_type_names
from maglev_gym.env import (
    ActionError,
    as_action,
    build_base_config,
    check_dt,
    check_seed,
    episode_config,
)
from maglev_gym.functional import (
    AUX_FIELDS,
    INFO_BLOCK_FIELDS,
    STATE_FIELDS,
    TERMINATION_REASONS,
    info_block,
)
from maglev_gym.info import INFO_KEYS, STATE_ROWS, build_info
from maglev_gym.params import PARAM_INDEX
from maglev_gym.reward import RewardSpec

__all__ = ["MaglevEMSVectorEnv"]


# object arrays with None where a sub-env has no value, as Gymnasium's Sync/Async vector
# envs batch the single env's str infos (so gymnasium's data_equivalence compares them)
_REASONS = np.array([None, *TERMINATION_REASONS[1:]], dtype=object)


class _TupleRows:
    """``(n,)`` object arrays of per-sensor name tuples from ``(n, S)`` integer codes: what
    Gymnasium's vector envs make of the single env's tuple infos (``fault_type``), without a
    Python loop over sub-envs: each row's codes index one table of every tuple (filled on
    first use)."""

    def __init__(self) -> None:
        self.names: np.ndarray | None = None
        self.table = np.empty(0, dtype=object)
        self.filled = np.zeros(0, dtype=bool)
        self.radix = np.zeros(0, dtype=np.int64)

    def __call__(self, names: np.ndarray, codes: np.ndarray) -> np.ndarray:
        n_names, n_cols = len(names), codes.shape[1]
        if self.names is not names or self.radix.size != n_cols:
            self.names = names
            self.radix = n_names ** np.arange(n_cols, dtype=np.int64)
            self.table = np.empty(n_names ** n_cols, dtype=object)
            self.filled = np.zeros(self.table.size, dtype=bool)
        key = codes @ self.radix
        if not self.filled[key].all():
            for k in np.unique(key[~self.filled[key]]).tolist():  # new combinations only
                self.table[k] = tuple(str(names[(k // r) % n_names]) for r in self.radix)
                self.filled[k] = True
        return self.table[key]


def _tuple_column(value: tuple, n: int) -> np.ndarray:
    """A read-only ``(n,)`` object array holding ``value`` in every row."""
    out = np.empty(n, dtype=object)
    out[:] = [value] * n
    out.flags.writeable = False
    return out
_U = AUX_FIELDS.index("u")
_B = AUX_FIELDS.index("flux")
_I = STATE_FIELDS.index("current")
_GAP = STATE_FIELDS.index("gap")


@njit(cache=True)
def _clip_actions(a, out):
    """Clip actions into ``out``; return the first non-finite index or -1."""
    for i in range(a.shape[0]):
        v = a[i]
        if not math.isfinite(v):
            return i
        out[i] = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
    return -1


_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)


def _autoreset_mode(mode: Any) -> AutoresetMode:
    """The :class:`AutoresetMode` for ``mode``: an ``AutoresetMode``, its value
    (``"NextStep"``, ``"SameStep"``) or its name (``"next_step"``, ``"same_step"``,
    any case).

    Raises:
        OptionsError: anything else, or ``DISABLED`` (not supported).
    """
    if isinstance(mode, AutoresetMode) and mode in _MODES:
        return mode
    if isinstance(mode, str) and not isinstance(mode, AutoresetMode):
        for m in _MODES:
            if mode == m.value or mode.lower() == m.name.lower():
                return m
    raise OptionsError(f"autoreset_mode = {mode!r} unsupported; allowed: "
                       f"{[m.name.lower() for m in _MODES]} or AutoresetMode.NEXT_STEP/"
                       "SAME_STEP")


class MaglevEMSVectorEnv(VectorEnv):
    """``num_envs`` independent :class:`~maglev_gym.env.MaglevEMSEnv` in one batch.

    The same physics kernel, sensors, faults, reward and termination as the
    single env (both run on :class:`~maglev_gym.engine.BatchEngine`): sub-env
    ``i`` seeded with ``seed + i`` reproduces, step for step, a single env
    seeded with ``seed + i`` that is reset (without a seed) whenever its
    episode ends.

    Autoreset: Gymnasium's ``NEXT_STEP`` mode by default. The step after a
    sub-env terminates or is truncated resets it (its action is ignored) and
    returns its first observation with reward 0 and both flags False. With
    ``autoreset_mode="same_step"`` (or :class:`gymnasium.vector.AutoresetMode`
    ``SAME_STEP``, chosen at construction; ``metadata["autoreset_mode"]`` of the
    instance says which) the step that ends a sub-env's episode also resets it:
    it returns the ended step's reward and flags, the new episode's first
    observation and info, and the ended step's observation and info in
    ``info["final_obs"]`` (object array, ``None`` for the other sub-envs) and
    ``info["final_info"]`` (the batched info of that step), with the masks
    ``info["_final_obs"]`` / ``info["_final_info"]``, as Gymnasium's
    ``SyncVectorEnv`` does. Both modes give the same episodes, seed for seed
    (tested). The time limit
    (``max_episode_steps``, 5000 by default, as registered) is applied here,
    with :class:`gymnasium.wrappers.TimeLimit` semantics, and so is each
    episode's scenario duration, as in the single env: a sub-env is truncated
    at the first of ``max_episode_steps`` and ``round(duration / dt)``.

    Inputs are validated as in the single env: actions of any integer or
    float dtype are converted to float64, non-real ones (string, complex,
    bool, object arrays) raise :class:`~maglev_gym.env.ActionError`; seeds are
    integers of any type (not bools); a failed ``reset`` leaves the env
    unusable until a reset succeeds.

    Per-env configuration: the constructor arguments are those of the single
    env, except that ``scenario`` may be a list with one entry per sub-env.
    ``reset(options=...)`` takes the single env's option dict (applied to every
    sub-env) or ``{"per_env": [options_0, ..., options_{n-1}]}``. Options hold
    for that episode only; autoresets use the constructor's configuration (or
    draw from ``scenario_sampler``), as ``reset()`` without options does in the
    single env.

    ``info`` is a dict of arrays of length ``num_envs`` with the single env's
    keys, built by the same :func:`maglev_gym.info.build_info` (``state`` is
    (n, 3); numeric per-sensor entries are (n, n_sensors)), and Gymnasium's boolean
    ``_key`` masks. Its arrays are those Gymnasium's ``SyncVectorEnv`` makes of the
    single envs' infos, so ``gymnasium.utils.env_checker.data_equivalence`` compares
    the two (tested): the single env's str and tuple entries are ``(n,)`` object
    arrays (``sensor_names`` and ``fault_type`` hold one tuple per sub-env,
    ``termination_reason`` ``None`` where a sub-env did not terminate), and in
    ``same_step`` mode ``final_info`` holds the ended sub-envs' values only (0 or
    ``None`` elsewhere, as its masks say).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    SETTABLE_ATTRIBUTES: tuple[str, ...] = ("max_episode_steps", "render_mode",
                                            "scenario_sampler")
    """Attributes read again after construction, so setting one takes effect (at the next
    reset; ``render_mode`` at the next ``render``). Every other setting (``dt``, ``u_span``,
    ``reward``, the spaces, ...) is compiled into the engine when the env is built: build a
    new env to change it (adapters such as SB3's ``set_attr`` refuse it)."""

    def __init__(
        self,
        num_envs: int,
        render_mode: str | None = None,
        *,
        max_episode_steps: int | None = 5000,
        dt: float = 1e-3,
        n_substeps: int = 1,
        params=None,
        sensors=None,
        track=None,
        faults=None,
        scenario: Any = None,
        scenario_sampler: Callable[[np.random.Generator], Any] | None = None,
        initial_state=None,
        reward=None,
        u_span: float = 300.0,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
    ) -> None:
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        # per instance: the class attribute keeps the default for gym.make_vec's checks
        self.metadata = dict(type(self).metadata, autoreset_mode=self.autoreset_mode)
        self._same_step = self.autoreset_mode is AutoresetMode.SAME_STEP
        if (isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer))
                or num_envs < 1):
            raise OptionsError(f"num_envs = {num_envs!r} must be an integer >= 1")
        self.max_episode_steps = max_episode_steps  # validated by the property
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise OptionsError(
                f"render_mode {render_mode!r} unsupported; allowed: {self.metadata['render_modes']}"
            )
        check_dt(dt, n_substeps, u_span)
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.dt = float(dt)
        self.n_substeps = int(n_substeps)
        self.u_span = float(u_span)
        self.reward_spec = RewardSpec.from_dict(reward)
        self.gap_limits = (self.reward_spec.gap_min, self.reward_spec.gap_max)
        scenarios = scenario if isinstance(scenario, (list, tuple)) else [scenario] * self.num_envs
        if len(scenarios) != self.num_envs:
            raise OptionsError(
                f"scenario list has {len(scenarios)} entries, expected num_envs = {self.num_envs}"
            )
        built: dict[int, Any] = {}  # one config object per distinct entry: cheap resets
        self.base_configs = []
        for sc in scenarios:
            key = id(sc)
            if key not in built:
                built[key] = build_base_config(params, sensors, track, faults, initial_state, sc,
                                               self.gap_limits, self.u_span)
            self.base_configs.append(built[key])
        self.scenario_sampler = scenario_sampler
        s = self.base_configs[0].sensors
        self.sensor_names = s.names
        self.single_observation_space = gym.spaces.Box(s.low, s.high, dtype=np.float64)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        n = self.num_envs
        self._engine = BatchEngine(n, self.dt, self.n_substeps, self.u_span, self.reward_spec,
                                   s.low, s.high)
        self._healthy = (
            np.zeros((n, s.n), dtype=bool),
            np.zeros((n, s.n), dtype=np.int64),
            np.full((n, s.n), np.inf),
            _tuple_column(("none",) * s.n, n),
        )
        for arr in self._healthy:
            arr.flags.writeable = False
        self._sensor_names = _tuple_column(tuple(self.sensor_names), n)
        self._fault_type_rows = _TupleRows()
        self._scenario_names = np.array([c.scenario for c in self.base_configs], dtype=object)
        self._scenario_names.flags.writeable = False
        mask = np.ones(n, dtype=bool)
        mask.flags.writeable = False
        self._masks = {"_" + k: mask for k in INFO_KEYS}
        self._rngs: list[np.random.Generator] | None = None
        self._steps = np.zeros(n, dtype=np.int64)
        self._limits = np.full(n, -1, dtype=np.int64)  # per-env step limit (-1: none)
        self._autoreset = np.zeros(n, dtype=bool)
        self._n_autoreset = 0
        self._n_terminated = 0
        self._needs_reset = True
        self._action = np.zeros(n)
        self.configs = list(self.base_configs)
        self._one_base = all(c is self.base_configs[0] for c in self.base_configs)
        self._true = np.ones(n, dtype=bool)

    @property
    def max_episode_steps(self) -> int | None:
        """Time limit of an episode in steps (``None``: the scenario's duration only);
        settable, from the next reset (:attr:`SETTABLE_ATTRIBUTES`)."""
        return self._max_episode_steps

    @max_episode_steps.setter
    def max_episode_steps(self, value: int | None) -> None:
        if value is not None and (isinstance(value, bool)
                                  or not isinstance(value, (int, np.integer)) or value < 1):
            raise OptionsError(f"max_episode_steps = {value!r} must be None or an integer >= 1")
        self._max_episode_steps = None if value is None else int(value)

    @property
    def engine(self) -> BatchEngine:
        """The batch engine whose arrays the sub-envs live in (for a compiled loop that
        steps them with the env's own kernels, e.g. :mod:`training.fdi.fused`)."""
        return self._engine

    @property
    def episode_limits(self) -> np.ndarray:
        """Each sub-env's step limit of its current episode, ``(num_envs,)`` (-1: none):
        the first of the time limit and its scenario's end (read-only)."""
        v = self._limits.view()
        v.flags.writeable = False
        return v

    # ----------------------------------------------------------------- reset
    def _episode_config(self, i: int, options: dict | None):
        """Sub-env ``i``'s next configuration (nothing is changed here)."""
        if options is None and self.scenario_sampler is not None:
            options = {"scenario": self.scenario_sampler(self._rngs[i])}
        if options is None:
            return self.base_configs[i]
        return episode_config(self.base_configs[i], options, self.gap_limits, self.u_span)

    def _commit(self, i: int, cfg) -> None:
        """Make ``cfg`` sub-env ``i``'s configuration (its label in the infos)."""
        self.configs[i] = cfg
        if self._scenario_names[i] != cfg.scenario:  # copy on write: infos keep theirs
            self._scenario_names = self._scenario_names.copy()
            self._scenario_names[i] = cfg.scenario
            self._scenario_names.flags.writeable = False

    def _reset_envs(self, rows: np.ndarray, per_env: list[dict | None] | None = None) -> None:
        """Reset ``rows`` with one option dict each (``per_env=None``: none, an autoreset)."""
        # Every configuration is built (and validated) before any sub-env changes:
        # a bad one leaves configs and labels as they were.
        idx = rows.tolist()
        if per_env is None and self.scenario_sampler is None:  # their constructor's configs
            base = self.base_configs
            first = base[idx[0]]
            configs = self.configs
            if (self._one_base and not first.faults and not self._engine.any_faulty
                    and all(configs[i] is first for i in idx)):
                # an autoreset that changes no configuration, generator (only reset()
                # seeds, and it passes per_env) or fault: the engine's one-call path
                self._engine.reset_rows_kept(rows, first)
                self._steps[rows] = 0
                self._limits[rows] = self._limit(first)
                return
            cfgs = [base[i] for i in idx]
        else:
            cfgs = [self._episode_config(i, o)
                    for i, o in zip(idx, per_env or [None] * len(idx), strict=True)]
        configs = self.configs
        for i, cfg in zip(idx, cfgs, strict=True):
            if cfg is not configs[i]:
                self._commit(i, cfg)
        rngs = self._rngs
        self._engine.reset_rows(rows, cfgs, [rngs[i] for i in idx])
        self._steps[rows] = 0
        first = cfgs[0]
        if all(c is first for c in cfgs):  # the common case: one configuration
            self._limits[rows] = self._limit(first)
        else:
            self._limits[rows] = [self._limit(c) for c in cfgs]

    def _limit(self, cfg) -> int:
        """Step limit of an episode: the first of the time limit and the scenario's end."""
        limits = [k for k in (self.max_episode_steps, cfg.max_steps(self.dt)) if k is not None]
        return min(limits) if limits else -1

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None):
        """Reset every sub-env; ``seed`` is an int (env ``i`` gets ``seed + i``) or a list.

        Seeds are integers of any type >= 0 (not bools). A failed reset (a bad
        seed or option) leaves the env unusable: ``step()`` raises
        ``ResetNeeded`` until a reset succeeds.
        """
        self._needs_reset = True
        n = self.num_envs
        if isinstance(seed, (list, tuple)):
            if len(seed) != n:
                raise OptionsError(f"seed must be None, an int or a list of {n} ints, got a "
                                   f"list of {len(seed)}: {seed!r}")
            seeds: list[int | None] = [check_seed(s) for s in seed]
        elif seed is None:
            seeds = [None] * n
        else:
            first = check_seed(seed)
            seeds = [first + i for i in range(n)]
        # The base class seeds the vector env's own np_random (unused by the sub-envs).
        super().reset(seed=seeds[0])
        if self._rngs is None:
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        else:
            for i, s in enumerate(seeds):
                if s is not None:
                    self._rngs[i] = seeding.np_random(s)[0]
        if options is not None and not isinstance(options, dict):
            raise OptionsError(f"options must be a dict or None, got {type(options).__name__}")
        if options is not None and "per_env" in options:
            per_env = options["per_env"]
            if set(options) != {"per_env"}:
                raise OptionsError("'per_env' cannot be combined with other option keys")
            if not isinstance(per_env, (list, tuple)) or len(per_env) != n:
                raise OptionsError(f"options['per_env'] must be a list of {n} option dicts")
        else:
            per_env = [options] * n
        self._reset_envs(np.arange(n), list(per_env))
        self._autoreset = np.zeros(n, dtype=bool)
        self._n_autoreset = 0
        self._n_terminated = 0
        self._needs_reset = False
        return self._engine.observation(), self._info(None)

    # ------------------------------------------------------------------ step
    def step(self, actions):
        """Step every sub-env (autoreset per ``autoreset_mode``); returns the batched 5-tuple."""
        n = self.num_envs
        a = as_action(actions)
        if a.shape not in ((n, 1), (n,)):
            raise ActionError(f"actions must have shape ({n}, 1), got {a.shape}")
        # as in the single env: the action is checked first, then whether a reset is due
        # (a rejected call may leave _action half written: every step rewrites it whole)
        bad = _clip_actions(a.reshape(n), self._action)
        if bad >= 0:
            raise ActionError(
                f"action of env {bad} is {a.reshape(n)[bad]!r}; allowed range [-1, 1]"
            )
        if self._needs_reset:
            raise gym.error.ResetNeeded("call reset() before step()")
        eng = self._engine
        resetting = self._autoreset
        if self._n_autoreset:
            rows = resetting.nonzero()[0]
            self._reset_envs(rows)
            active = ~resetting
        else:
            active = self._true
        (obs, rewards, terminated, truncated, self._autoreset, block, self._n_terminated,
         self._n_autoreset) = eng.step_vector(self._action, active, self._steps, self._limits)
        if self._same_step and self._n_autoreset:
            return self._same_step_reset(obs, rewards, terminated, truncated, block)
        return obs, rewards, terminated, truncated, self._info(terminated, block)

    def _same_step_reset(self, obs, rewards, terminated, truncated, block):
        """SAME_STEP: reset the ended sub-envs now; their final obs and info go in ``info``."""
        ended = self._autoreset
        final_info = self._info(terminated, block)
        keep = ~ended
        for k in INFO_KEYS:  # as Gymnasium's: only the ended sub-envs' values (0 / None else)
            v = final_info[k]
            final_info[k] = v = v.copy()
            v[keep] = None if v.dtype == object else 0
            final_info["_" + k] = ended
        if "termination_reason" in final_info:
            final_info["termination_reason"] = r = final_info["termination_reason"].copy()
            r[keep] = None
            final_info["_termination_reason"] = final_info["_termination_reason"] & ended
        rows = np.flatnonzero(ended)
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in rows.tolist():
            final_obs[i] = obs[i].copy()
        self._reset_envs(rows)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._n_autoreset = 0
        self._n_terminated = 0
        info = self._info(None)
        obs = obs.copy()
        obs[rows] = self._engine.observation()[rows]
        info["final_obs"] = final_obs
        info["_final_obs"] = ended.copy()
        info["final_info"] = final_info
        info["_final_info"] = ended.copy()
        return obs, rewards, terminated, truncated, info

    def _info(self, terminated: np.ndarray | None, block: np.ndarray | None = None
              ) -> dict[str, Any]:
        eng = self._engine
        if block is None:  # one fresh copy of the engine's columns; info arrays view it
            block = info_block(eng.t, eng.X, eng.AUX, eng.P,
                               np.empty((len(INFO_BLOCK_FIELDS), self.num_envs)))
        if eng.any_faulty:
            fault_active = eng.fault_active.copy()
            fault_label = eng.fault_label.copy()
            fault_onset = eng.fault_onset.copy()
            fault_type = self._fault_type_rows(fault_type_names(), fault_label)
        else:  # read-only constants: nothing can change them
            fault_active, fault_label, fault_onset, fault_type = self._healthy
        info = build_info(block, block[STATE_ROWS].T, fault_active, fault_label, fault_type,
                          fault_onset, self._sensor_names, self._scenario_names)
        info.update(self._masks)
        if terminated is not None and self._n_terminated:
            # None where a sub-env did not terminate (code 0: alive, or reset this step)
            reasons = np.empty(self.num_envs, dtype=object)
            term = eng.term
            for i in terminated.nonzero()[0].tolist():
                reasons[i] = _REASONS[term[i]]
            info["termination_reason"] = reasons
            info["_termination_reason"] = terminated.copy()
        return info

    def render(self):
        """A tuple of RGB frames, one per sub-env (use a small ``num_envs``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; pass render_mode='rgb_array'")
            return None
        from maglev_gym.render import render_frame

        eng = self._engine
        frames = []
        for i in range(self.num_envs):
            frames.append(render_frame(
                time=float(eng.t[i]), gap=float(eng.X[_GAP, i]),
                G_o=float(eng.P[PARAM_INDEX["G_o"], i]),
                rail_z=0.0, flux=float(eng.AUX[_B, i]),
                current=float(eng.X[_I, i]), voltage=float(eng.AUX[_U, i]),
                sensor_names=self.sensor_names, fault_types=eng.fault_types(i), history=(),
                terminated=bool(eng.term[i] != 0), gap_limits=self.gap_limits))
        return tuple(frames)

