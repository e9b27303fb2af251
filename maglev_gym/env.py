"""``MaglevEMS-v0``: Gymnasium environment of the nonlinear EMS maglev quarter-car."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from maglev_gym.config import (
    EpisodeConfig,
    OptionsError,
    check_plausible,
    config_from_scenario,
    resolve_options,
)
from maglev_gym.engine import BatchEngine
from maglev_gym.errors import MaglevGymError
from maglev_gym.functional import AUX_FIELDS, INFO_BLOCK_FIELDS, STATE_FIELDS
from maglev_gym.info import STATE_ROWS, build_info
from maglev_gym.options import check_initial_current
from maglev_gym.params import EMSParams, ParameterError
from maglev_gym.reward import RewardSpec
from maglev_gym.sensors import SensorSpec
from maglev_gym.track import TrackSpec

__all__ = ["MaglevEMSEnv", "ActionError", "build_base_config", "DEFAULT_TRACK", "as_action",
           "check_seed"]

DEFAULT_TRACK = TrackSpec(mode="stochastic")
"""The env's track when neither ``track`` nor ``scenario`` is given: the rough
high-quality track of docs/model.md §5 (A_r = 1e-7 m, V_v = 15 m/s)."""


_ZT = AUX_FIELDS.index("zt_dot")
_GAP = STATE_FIELDS.index("gap")


class ActionError(MaglevGymError, ValueError):
    """An action has the wrong shape, a non-real type or a non-finite value."""


_REAL_KINDS = frozenset("iuf")  # signed/unsigned integers and floats (float16 .. longdouble)


def as_action(action: Any) -> np.ndarray:
    """``action`` as a float64 array, if it holds real numbers.

    Accepted: Python ints and floats, and arrays / sequences / NumPy scalars of
    any integer or floating dtype (int8 .. uint64, float16 .. longdouble),
    converted to float64. Rejected with :class:`ActionError`: anything whose
    values are not real numbers: strings (``'0.5'``), complex numbers,
    booleans (a flag is not a voltage command), dicts, ``None`` and other
    objects.
    """
    if isinstance(action, np.ndarray):
        a = action
    elif isinstance(action, (str, bytes, dict)) or action is None:
        raise ActionError(f"action must be real numbers, got {type(action).__name__} "
                          f"{action!r:.80}")
    else:
        try:
            a = np.asarray(action)
        except (TypeError, ValueError) as err:
            raise ActionError(f"action must be real numbers, got {type(action).__name__} "
                              f"{action!r:.80}: {err}") from err
    if a.dtype.kind not in _REAL_KINDS:
        what = (f"an array of shape {a.shape}" if isinstance(action, np.ndarray)
                else f"{type(action).__name__} {action!r:.80}")
        raise ActionError(f"action must be real numbers (an integer or float dtype), got "
                          f"dtype {a.dtype} ({what}); bool, complex, string and object "
                          "actions are rejected")
    return a if a.dtype == np.float64 else a.astype(np.float64)


def check_seed(seed: Any) -> int | None:
    """``seed`` as an ``int`` (``None`` stays ``None``).

    Integers of any type (Python ``int``, every NumPy integer) >= 0 are
    accepted; bools, floats, strings and negative values raise :class:`OptionsError`.
    """
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) \
            or seed < 0:
        raise OptionsError(f"seed = {seed!r} ({type(seed).__name__}) must be None or an "
                           "integer >= 0 (any integer type; not a bool)")
    return int(seed)


def build_base_config(
    params: EMSParams | dict | None,
    sensors: SensorSpec | dict | None,
    track: TrackSpec | dict | str | None,
    faults: list[dict] | None,
    initial_state: dict | None,
    scenario: Any,
    gap_limits: tuple[float, float],
    u_span: float = 300.0,
) -> EpisodeConfig:
    """The env's default episode configuration from its constructor arguments.

    Raises:
        ParameterError: ``params`` not a dict / EMSParams, or an implausible
            plant (:func:`~maglev_gym.config.check_plausible`).
        SensorError: ``sensors`` not a dict / SensorSpec (allowed keys listed).
    """
    if not (params is None or isinstance(params, (EMSParams, dict))):
        raise ParameterError(f"params must be a dict of EMSParams fields, an EMSParams or "
                             f"None, got {type(params).__name__} {params!r}")
    base = EpisodeConfig(
        params=params if isinstance(params, EMSParams) else EMSParams.from_dict(params or {}),
        sensors=SensorSpec.from_dict(sensors),
        track=DEFAULT_TRACK,
    )
    if scenario is not None:
        base = config_from_scenario(base, scenario, gap_limits)
    opts: dict[str, Any] = {}
    if track is not None:
        opts["track"] = track
    if faults is not None:
        opts["faults"] = faults
    if initial_state is not None:
        opts["initial_state"] = initial_state
    cfg = resolve_options(base, opts, gap_limits, label=scenario is not None)
    check_plausible(cfg.params, cfg.sensors, gap_limits, u_span)
    _check_initial_current(cfg, u_span)
    return cfg


def _check_initial_current(cfg: EpisodeConfig, u_span: float) -> None:
    if cfg.initial_state and "current" in cfg.initial_state:
        p = cfg.params
        check_initial_current(cfg.initial_state, p.R_eff,
                              (max(p.u_min, p.u_o - u_span), min(p.u_max, p.u_o + u_span)))


def episode_config(base: EpisodeConfig, options: dict[str, Any] | None,
                   gap_limits: tuple[float, float], u_span: float) -> EpisodeConfig:
    """:func:`~maglev_gym.config.resolve_options`, plus the plausibility check of
    a plant other than ``base``'s (checked on construction)."""
    cfg = resolve_options(base, options, gap_limits)
    if cfg.params is not base.params:
        check_plausible(cfg.params, cfg.sensors, gap_limits, u_span)
    if cfg.initial_state is not base.initial_state or cfg.params is not base.params:
        _check_initial_current(cfg, u_span)
    return cfg


def check_dt(dt: float, n_substeps: int, u_span: float) -> None:
    """Validate the timing and actuator arguments shared by both env classes."""
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not 1e-5 <= dt <= 0.02:
        raise OptionsError(f"dt = {dt!r} s must be a number in [1e-5, 0.02] s")
    if isinstance(n_substeps, bool) or not isinstance(n_substeps, (int, np.integer)) or not (
        1 <= n_substeps <= 1000
    ):
        raise OptionsError(f"n_substeps = {n_substeps!r} must be an integer in [1, 1000]")
    if isinstance(u_span, bool) or not isinstance(u_span, (int, float)) or not (
        math.isfinite(u_span) and u_span > 0
    ):
        raise OptionsError(f"u_span = {u_span!r} V must be a finite number > 0")


class MaglevEMSEnv(gym.Env):
    r"""Nonlinear electromagnetic-suspension (EMS) maglev quarter-car.

    ## Description
    A carriage of mass ``M`` hangs under a steel rail, attracted up to it by an
    electromagnet. The agent sets the coil voltage; the coil current, the flux
    density and the air gap follow the nonlinear model of Michail, Zolotas,
    Goodall and Pearson, "Fault Tolerant Control for EMS Systems with Sensor
    Failure" (docs/model.md §1-§5, §8.4). Positions are positive
    upward; the air gap is ``G = G_o + (z_t - z)``. The open loop is unstable:
    with the voltage held at ``u_o`` the magnet either drops or snaps to the
    rail. The rail moves: random roughness and/or a jerk-limited transition
    onto a gradient. Sensors are noisy and can be made faulty.

    ## Action Space
    ``Box(-1, 1, (1,), float32)``: normalised coil-voltage command.

    | Num | Action | Min | Max | Unit |
    |-----|--------|-----|-----|------|
    | 0 | ``a``: coil voltage ``u = u_o + u_span a`` | -1 | 1 | - |

    ``u_o = R I_o`` = 100 V, ``u_span`` = 300 V: ``a = -1 .. 1`` is -200 V .. 400 V.

    Values outside [-1, 1] are clipped (the amplifier's command input
    saturates); the applied voltage is further limited to
    ``[params.u_min, params.u_max]`` (unlimited by default). Any integer or
    float type is accepted (float16 .. longdouble, int; converted to float64);
    non-real values (strings such as ``'0.5'``, complex numbers, bools, dicts,
    objects), non-finite values or a wrong shape raise :class:`ActionError`
    (:func:`as_action`).

    ## Observation Space
    ``Box(float64)``: sensor readings in SI units, noisy, possibly faulty,
    clipped to each sensor's measuring range (:mod:`maglev_gym.sensors`).

    | Num | Observation | Min | Max | Unit | Nominal |
    |-----|-------------|-----|-----|------|---------|
    | 0 | air gap ``G`` (absolute) | -0.01 | 0.06 | m | 0.015 |
    | 1 | flux density ``B`` | -3 | 3 | T | 1.0 |
    | 2 | coil current ``I`` | -100 | 100 | A | 10 |
    | 3 | vertical acceleration (accelerometer on) | -100 | 100 | m/s^2 | 0 |

    The accelerometer is off by default: ``sensors={"accelerometer": True}``.

    Default white noise: 1.5e-4 m, 0.01 T, 0.1 A, 0.01 m/s^2 (1 % of the
    nominal values; see :mod:`maglev_gym.sensors`). A ``dropout`` fault with
    ``value="nan"`` makes readings NaN on purpose (outside the space).

    ## Rewards
    Dense, from the true state: ``exp(-(dG/5 mm)^2 - (zddot/0.5)^2 - 0.1 (dI/10 A)^2)`` per
    alive step, in (0, 1]; ``-termination_penalty`` (0) on the terminal step.
    Ending early never pays more than surviving. See :mod:`maglev_gym.reward`.

    ## Starting State
    Equilibrium at the nominal gap: ``G = G_o``, ``zdot = 0`` and the current
    that balances the load (``I_o`` for the nominal plant), unless
    ``initial_state`` says otherwise. The first observation is a (noisy)
    reading of it at ``t = 0``.

    ## Episode End
    * Termination: the magnet touches the rail (``G <= gap_min = 1 mm``), lift
      is lost (``G >= gap_max = 30 mm``: the carriage sits on its skids), or
      the state is non-finite. ``info["termination_reason"]`` is
      ``"contact"``, ``"lift_lost"`` or ``"non_finite"``.
    * Truncation: the registered time limit, 5000 steps = 5 s at the default
      ``dt``; and the episode's scenario duration, if it has one (from
      ``scenario``, ``scenario_sampler`` or the ``scenario`` reset option):
      the env itself returns ``truncated=True`` from step
      ``round(duration / dt)`` on (as :class:`gymnasium.wrappers.TimeLimit`
      would).

    ## Information
    ``info`` holds the ground truth every step: ``time`` (s), ``true_gap`` (m),
    ``gap_deviation`` (m), ``zddot`` (m/s^2), ``flux`` (T), ``current`` (A),
    ``velocity`` (m/s), ``state`` (``[I, zdot, G]``), ``voltage`` (applied, V;
    at reset the steady voltage ``R I`` of the initial state),
    ``voltage_command`` (V), ``rail_velocity`` (m/s), ``fault_active``,
    ``fault_label`` (int type id, 0 healthy), ``fault_type`` (str) and
    ``fault_onset`` (s, ``inf`` if none), each per sensor in observation order,
    ``sensor_names``, ``scenario`` and, when terminated,
    ``termination_reason``.

    ## Arguments
    * ``render_mode``: ``None`` or ``"rgb_array"``.
    * ``dt``: control period [s] (1e-3). ``n_substeps``: RK4 substeps per period (1).
    * ``params``: :class:`~maglev_gym.params.EMSParams` or a dict of overrides.
    * ``sensors``: dict of :class:`~maglev_gym.sensors.SensorSpec` fields.
    * ``track``: dict of :class:`~maglev_gym.track.TrackSpec` fields or a mode name
      (default: the rough track, mode ``"stochastic"``).
    * ``faults``: list of fault specs (:mod:`maglev_gym.faults`).
    * ``scenario``: a catalogue scenario name (:mod:`maglev_gym.scenarios`) or Scenario.
    * ``scenario_sampler``: callable ``rng -> Scenario`` used at every reset
      without options (e.g. ``ScenarioSampler("train").sample``).
    * ``initial_state``: dict ``{"gap", "current", "velocity"}``.
    * ``reward``: dict of :class:`~maglev_gym.reward.RewardSpec` fields.
    * ``u_span``: volts per unit action (300).

    ``reset(options=...)`` takes ``scenario``, ``track``, ``faults``,
    ``params``, ``sensors`` and ``initial_state`` for that episode
    (:mod:`maglev_gym.config`; an option that overrides a scenario's piece
    labels the episode ``"<scenario>+options"``). ``reset(seed=...)`` takes an
    integer of any type (not a bool). Plant parameters must be physically
    plausible (:func:`maglev_gym.config.check_plausible`). A failed reset leaves
    the env unusable until a reset succeeds.

    ## Version History
    * v0: first version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        dt: float = 1e-3,
        n_substeps: int = 1,
        params: EMSParams | dict | None = None,
        sensors: SensorSpec | dict | None = None,
        track: TrackSpec | dict | str | None = None,
        faults: list[dict] | None = None,
        scenario: Any = None,
        scenario_sampler: Callable[[np.random.Generator], Any] | None = None,
        initial_state: dict | None = None,
        reward: RewardSpec | dict | None = None,
        u_span: float = 300.0,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise OptionsError(
                f"render_mode {render_mode!r} unsupported; allowed: {self.metadata['render_modes']}"
            )
        check_dt(dt, n_substeps, u_span)
        if scenario_sampler is not None and not callable(scenario_sampler):
            raise OptionsError("scenario_sampler must be callable rng -> Scenario")
        self.render_mode = render_mode
        self.dt = float(dt)
        self.n_substeps = int(n_substeps)
        self.u_span = float(u_span)
        self.reward_spec = RewardSpec.from_dict(reward)
        self.gap_limits = (self.reward_spec.gap_min, self.reward_spec.gap_max)
        self.base_config = build_base_config(params, sensors, track, faults, initial_state,
                                             scenario, self.gap_limits, self.u_span)
        self.scenario_sampler = scenario_sampler
        s = self.base_config.sensors
        self.sensor_names = s.names
        self.observation_space = spaces.Box(s.low, s.high, dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._engine = BatchEngine(1, self.dt, self.n_substeps, self.u_span, self.reward_spec,
                                   s.low, s.high)
        self._action = np.zeros(1)
        self._obs = np.zeros((1, s.n))  # the step kernel's outputs (copied out each step)
        self._block = np.zeros((len(INFO_BLOCK_FIELDS), 1))
        n = self._engine.n_sensors  # a healthy step's fault fields (copied into each info)
        self._healthy = (np.zeros(n, dtype=bool), np.zeros(n, dtype=np.int64),
                         np.full(n, np.inf), ("none",) * n)
        self._done = True
        self._steps = 0
        self._max_steps: int | None = None
        self.config: EpisodeConfig = self.base_config
        self._history: list[tuple[float, ...]] = []
        self._rail_z = 0.0

    # ------------------------------------------------------------------ API
    @property
    def params(self) -> EMSParams:
        """Plant parameters of the current episode."""
        return self.config.params

    @property
    def state(self) -> np.ndarray:
        """True state ``[I (A), zdot (m/s), G (m)]`` (a copy)."""
        return self._engine.X[:, 0].copy()

    @property
    def time(self) -> float:
        """Time since the episode started [s]."""
        return float(self._engine.t[0])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode; see the class docstring for ``options``.

        A failed reset (a bad seed or option) leaves the env unusable: ``step()``
        raises ``ResetNeeded`` until a reset succeeds.
        """
        self._done = True
        super().reset(seed=check_seed(seed))
        if options is None and self.scenario_sampler is not None:
            options = {"scenario": self.scenario_sampler(self.np_random)}
        cfg = episode_config(self.base_config, options, self.gap_limits, self.u_span)
        self._engine.reset_row(0, cfg, self.np_random)
        self.config = cfg
        self._done = False
        self._steps = 0
        self._max_steps = self.config.max_steps(self.dt)
        self._rail_z = 0.0
        self._history.clear()
        obs = self._engine.observation()[0]
        info = self._info()
        if self.render_mode is not None:
            self._record(obs)
        return obs, info

    def step(self, action):
        """Apply one control period of coil voltage; returns the Gymnasium 5-tuple."""
        if type(action) is np.ndarray and action.shape == (1,) and action.dtype.kind == "f":
            v = float(action[0])  # the common case, without a float64 copy
        else:
            a = as_action(action)
            if a.size != 1 or a.ndim > 1:
                raise ActionError(
                    f"action must have shape (1,) (or be a scalar), got shape {a.shape}"
                )
            v = float(a.reshape(()))
        if not math.isfinite(v):
            raise ActionError(f"action {v!r} is not finite; allowed range [-1, 1]")
        if self._done:
            raise gym.error.ResetNeeded("step() called on a finished episode; call reset()")
        self._action[0] = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
        eng = self._engine
        eng.step_all(self._action, self._obs, self._block)
        obs = self._obs[0].copy()
        terminated = eng.term.item(0) != 0
        self._done = terminated
        self._steps += 1
        truncated = self._max_steps is not None and self._steps >= self._max_steps
        info = self._build_info()
        if terminated:
            info["termination_reason"] = eng.termination_reason(0)
        if self.render_mode is not None:
            self._rail_z += eng.AUX[_ZT, 0] * self.dt
            self._record(obs)
        return obs, eng.reward.item(0), terminated, truncated, info

    def _info(self) -> dict[str, Any]:
        """The info of the engine's current state (at a reset, for a frame)."""
        self._engine.info_block(self._block)
        return self._build_info()

    def _build_info(self) -> dict[str, Any]:
        """The info from the info block the last step (or :meth:`_info`) wrote."""
        eng = self._engine
        if not eng.any_faulty:  # the one row's episode has no faults
            active, label, onset, types = self._healthy
            active, label, onset = active.copy(), label.copy(), onset.copy()
        else:
            active = eng.fault_active[0].copy()
            label = eng.fault_label[0].copy()
            onset = eng.fault_onset[0].copy()
            types = eng.fault_types(0)
        block = self._block[:, 0]
        return build_info(block.tolist(), block[STATE_ROWS].copy(), active, label, types, onset,
                          self.sensor_names, self.config.scenario)

    # -------------------------------------------------------------- render
    def _record(self, obs: np.ndarray) -> None:
        eng = self._engine
        self._history.append((float(eng.t[0]), float(eng.X[_GAP, 0]), float(obs[0])))
        if len(self._history) > 2000:
            del self._history[:1000]

    def render(self):
        """An RGB frame (H, W, 3) of rail, magnet, gap trace and active faults."""
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; pass render_mode='rgb_array'")
            return None
        from maglev_gym.render import render_frame

        eng = self._engine
        info = self._info()
        return render_frame(
            time=info["time"],
            gap=info["true_gap"],
            G_o=self.config.params.G_o,
            rail_z=self._rail_z,
            flux=info["flux"],
            current=info["current"],
            voltage=info["voltage"],
            sensor_names=self.sensor_names,
            fault_types=eng.fault_types(0),
            history=self._history,
            terminated=self._done and eng.term[0] != 0,
            gap_limits=self.gap_limits,
        )
