"""Episode configuration: what a reset sets up, and the validation of reset options.

An :class:`EpisodeConfig` gathers everything that defines one episode: plant
parameters, sensor noise, track input, sensor faults and initial state. The
env's constructor gives the default configuration; ``reset(options=...)``
derives the episode's configuration from it:

=================  ==========================================================
option key         meaning
=================  ==========================================================
``scenario``       a catalogue name (``maglev_gym.scenarios``), a
                   :class:`~maglev_gym.scenarios.Scenario` or its dict; sets
                   all pieces below (each may still be overridden) and the
                   episode's duration (the envs truncate at its end)
``track``          dict of :class:`~maglev_gym.track.TrackSpec` fields, e.g.
                   ``{"mode": "stochastic", "roughness": 2e-7}`` (merged onto
                   the default track)
``faults``         list of fault specs (``maglev_gym.faults``), replaces faults
``params``         dict of :class:`~maglev_gym.params.EMSParams` overrides
``sensors``        dict of :class:`~maglev_gym.sensors.SensorSpec` overrides
                   (the accelerometer flag and the ranges are fixed by the
                   constructor: they define the observation space)
``initial_state``  ``{"gap": m, "current": A, "velocity": m/s}``, any subset;
                   missing entries default to the equilibrium
=================  ==========================================================

Unknown keys or bad values raise :class:`OptionsError` (or the typed error of
the piece: ``ParameterError``, ``TrackError``, ``SensorError``, ``FaultError``,
``ScenarioError``, and :class:`~maglev_gym.options.InitialStateError`, an
``OptionsError``), all subclasses of ``ValueError``.

**Labels.** ``info["scenario"]`` (:attr:`EpisodeConfig.scenario`) always
describes what runs: a scenario's name when the episode is that scenario; when
an option (``track``, ``faults``, ``params``, ``sensors`` or ``initial_state``,
given at reset or to the constructor beside ``scenario``) overrides a
scenario's piece, ``"<name>+options"`` (e.g. ``{"scenario": "bias-gap",
"faults": []}`` runs as ``bias-gap+options``); reset options on an env built
without a scenario give ``"custom"``; ``""`` is the constructor's own
configuration without a scenario.

**Physical plausibility** (:func:`check_plausible`, run by both envs on every
plant they are given): the nominal gap ``G_o`` must lie inside the env's gap
limits and the gap sensor's range, the load ``(M + payload) g - f_ext`` within
:data:`LOAD_RATIO_RANGE` times ``F_o``, an equilibrium must exist (``B_sat``
above the flux the load needs) with its current and flux inside the current
and flux sensors' ranges and its voltage ``R_eff I_eq`` inside what the
amplifier can apply (``u_o +- u_span`` within ``[u_min, u_max]``); else a
:class:`~maglev_gym.params.ParameterError` names the value and the range.

Each piece is validated once on its way to the engine: a scenario when it is
built (:class:`~maglev_gym.scenarios.Scenario`), its faults included; fault
specs given as an option when they are built
(:func:`~maglev_gym.faults.make_faults`); an :class:`EpisodeConfig` then only
checks that its faults are on observed sensors
(:func:`~maglev_gym.faults.check_faults`), and the engine steps the config's
fault objects without building them again.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from maglev_gym._spec import is_real
from maglev_gym.faults import Fault, check_faults, make_faults
from maglev_gym.options import INITIAL_STATE_KEYS, OptionsError, check_initial_state
from maglev_gym.params import EMSParams, ParameterError
from maglev_gym.physics import equilibrium_current
from maglev_gym.scenarios import Scenario, get_scenario
from maglev_gym.sensors import SensorError, SensorSpec
from maglev_gym.track import TrackSpec

__all__ = ["EpisodeConfig", "OptionsError", "OPTION_KEYS", "INITIAL_STATE_KEYS",
           "OVERRIDE_KEYS", "LOAD_RATIO_RANGE", "resolve_options", "config_from_scenario",
           "check_plausible", "relabel"]

OPTION_KEYS = ("scenario", "track", "faults", "params", "sensors", "initial_state")
OVERRIDE_KEYS = ("track", "faults", "params", "sensors", "initial_state")
"""Option keys that override a piece of the episode (they change its label)."""

LOAD_RATIO_RANGE: tuple[float, float] = (0.01, 100.0)
"""Plausible range of the load ``(M + payload) g - f_ext`` as a multiple of
``F_o``, the magnet's force at ``(I_o, G_o)`` (the equilibrium current is then
within 0.1 .. 10 ``I_o`` for the ideal magnet). A carriage of 1e-9 kg, or a
payload that cancels the mass, is not a suspension the model describes."""


def relabel(label: str) -> str:
    """The label of an episode whose pieces options override (module docstring)."""
    if not label:
        return "custom"
    if label == "custom" or label.endswith("+options"):
        return label
    return f"{label}+options"


def _plausible(params: EMSParams, gap_lo: float, gap_hi: float, flux_range: tuple,
               current_range: tuple, u_span: float) -> None:
    p = params
    if not gap_lo < p.G_o < gap_hi:
        raise ParameterError(
            f"EMSParams.G_o = {p.G_o!r} m must lie in ({gap_lo:g}, {gap_hi:g}) m: inside the "
            "env's gap limits (gap_min, gap_max) and the gap sensor's range")
    load = p.total_mass * p.g - p.f_ext
    lo, hi = LOAD_RATIO_RANGE
    if not lo * p.F_o <= load <= hi * p.F_o:
        raise ParameterError(
            f"the load (mass + payload) g - f_ext = {load:.6g} N (mass = {p.mass!r} kg, "
            f"payload = {p.payload!r} kg, f_ext = {p.f_ext!r} N) must lie in "
            f"[{lo * p.F_o:.6g}, {hi * p.F_o:.6g}] N, {lo:g} .. {hi:g} x F_o = {p.F_o:.6g} N")
    b_eq = p.B_o * math.sqrt(load / p.F_o)
    if not b_eq < p.B_sat:
        raise ParameterError(
            f"EMSParams.B_sat = {p.B_sat!r} T must be > {b_eq:.6g} T, the flux the load needs "
            "at G_o (saturation would cap the lift below the load: no equilibrium)")
    f_lo, f_hi = flux_range
    if not f_lo < b_eq < f_hi:
        raise ParameterError(
            f"the equilibrium flux {b_eq:.6g} T (B_o = {p.B_o!r} T) must lie inside the flux "
            f"sensor's range ({f_lo:g}, {f_hi:g}) T")
    i_eq = equilibrium_current(p)
    c_lo, c_hi = current_range
    if not c_lo < i_eq < c_hi:
        raise ParameterError(
            f"the equilibrium current {i_eq:.6g} A (I_o = {p.I_o!r} A) must lie inside the "
            f"current sensor's range ({c_lo:g}, {c_hi:g}) A")
    u_eq = p.R_eff * i_eq
    u_lo, u_hi = max(p.u_min, p.u_o - u_span), min(p.u_max, p.u_o + u_span)
    if not u_lo <= u_eq <= u_hi:
        raise ParameterError(
            f"the equilibrium voltage R_eff I_eq = {u_eq:.6g} V (R = {p.R!r} ohm, R_factor = "
            f"{p.R_factor!r}) must lie in [{u_lo:.6g}, {u_hi:.6g}] V, what the amplifier can "
            "apply (u_o +- u_span within [u_min, u_max])")


@functools.lru_cache(maxsize=256)
def _plausible_cached(*args: Any) -> None:
    _plausible(*args)


def check_plausible(params: EMSParams, sensors: SensorSpec, gap_limits: tuple[float, float],
                    u_span: float) -> None:
    """Check that ``params`` describe a suspension the env can hold (module docstring).

    Raises:
        ParameterError: the value at fault and its allowed range.
    """
    gap_lo = max(float(gap_limits[0]), sensors.gap_range[0])
    gap_hi = min(float(gap_limits[1]), sensors.gap_range[1])
    _plausible_cached(params, gap_lo, gap_hi, sensors.flux_range, sensors.current_range,
                      float(u_span))


@dataclass(frozen=True)
class EpisodeConfig:
    """Everything that defines one episode.

    Attributes:
        params: Plant parameters.
        sensors: Sensor noise and ranges.
        track: Track input.
        faults: The sensor faults, as validated :class:`~maglev_gym.faults.Fault`
            objects (spec dicts given here are built on construction). They are
            shared, read-only prototypes: the engine reads the built-in types'
            parameters and steps copies of any other type.
        initial_state: Optional overrides of the initial state.
        scenario: Name of the scenario this config came from ("" if none).
        duration: The scenario's episode duration [s], or ``None``: the envs
            truncate the episode at step :meth:`max_steps` (besides any time limit).

    Raises:
        FaultError: an invalid fault spec, or a fault on a sensor that
            ``sensors`` does not observe.
        OptionsError: a duration that is not ``None`` or a finite number > 0.
    """

    params: EMSParams = field(default_factory=EMSParams)
    sensors: SensorSpec = field(default_factory=SensorSpec)
    track: TrackSpec = field(default_factory=TrackSpec)
    faults: tuple[Fault, ...] = ()
    initial_state: dict[str, float] = field(default_factory=dict)
    scenario: str = ""
    duration: float | None = None

    def __post_init__(self) -> None:
        if self.faults:
            object.__setattr__(self, "faults", check_faults(self.faults, self.sensors.names))
        else:
            object.__setattr__(self, "faults", ())
        if self.duration is not None:
            if not is_real(self.duration) or not (math.isfinite(self.duration)
                                                  and self.duration > 0):
                raise OptionsError(f"duration = {self.duration!r} s must be a finite number > 0 "
                                   "or None")
            object.__setattr__(self, "duration", float(self.duration))

    def max_steps(self, dt: float) -> int | None:
        """Steps of the episode's duration at control period ``dt``: ``round(duration / dt)``
        (at least 1), or ``None`` without a duration."""
        if self.duration is None:
            return None
        return max(1, int(round(self.duration / dt)))

    def initial_vector(self) -> np.ndarray:
        """Initial true state ``[I, zdot, G]``.

        Defaults: the gap ``G_o``, zero velocity and the current that balances
        the load at the initial gap.
        """
        gap = float(self.initial_state.get("gap", self.params.G_o))
        if "current" in self.initial_state:
            current = float(self.initial_state["current"])
        else:
            current = equilibrium_current(self.params, gap)
        return np.array([current, float(self.initial_state.get("velocity", 0.0)), gap])


def _build_faults(faults: Any) -> tuple[Fault, ...]:
    """Fault objects of a ``faults`` option (built from the specs: their validation)."""
    if faults is None:
        return ()
    if not isinstance(faults, (list, tuple)):
        raise OptionsError(f"faults must be a list of fault specs, got {type(faults).__name__}")
    return tuple(make_faults(list(faults)))


def resolve_options(
    base: EpisodeConfig,
    options: dict[str, Any] | None,
    gap_limits: tuple[float, float],
    label: bool = True,
) -> EpisodeConfig:
    """Apply reset ``options`` on top of ``base`` and validate the result.

    Args:
        base: The env's default configuration.
        options: Reset options (see the module docstring) or ``None``.
        gap_limits: ``(gap_min, gap_max)`` of the env, to validate an initial gap.
        label: Relabel the result when an option overrides a piece (module
            docstring; :func:`relabel`).

    Raises:
        OptionsError: unknown key or bad value (or a subclass-specific error).
    """
    if options is None:
        return base
    if not isinstance(options, dict):
        raise OptionsError(f"options must be a dict or None, got {type(options).__name__}")
    unknown = sorted(set(options) - set(OPTION_KEYS))
    if unknown:
        raise OptionsError(f"unknown reset option(s) {unknown}; allowed: {list(OPTION_KEYS)}")
    cfg = base
    if options.get("scenario") is not None:
        cfg = config_from_scenario(base, options["scenario"], gap_limits)
    if "params" in options:
        p = options["params"]
        if isinstance(p, EMSParams):
            cfg = replace(cfg, params=p)
        elif isinstance(p, dict):
            cfg = replace(cfg, params=cfg.params.replace(**p))
        else:
            raise ParameterError(f"params must be a dict or EMSParams, got {type(p).__name__}")
    if "sensors" in options:
        s = options["sensors"]
        if not (s is None or isinstance(s, (dict, SensorSpec))):
            allowed = [f.name for f in dataclasses.fields(SensorSpec)]
            raise SensorError(f"sensors must be a dict of SensorSpec fields {allowed}, a "
                              f"SensorSpec or None, got {type(s).__name__} {s!r}")
        spec = (
            s if isinstance(s, SensorSpec)
            else SensorSpec.from_dict({**cfg.sensors.to_dict(), **(s or {})})
        )
        for name in ("accelerometer", "gap_range", "flux_range", "current_range",
                     "accel_range"):
            if getattr(spec, name) != getattr(base.sensors, name):
                raise OptionsError(
                    f"sensors.{name} is fixed by the env's constructor "
                    f"({getattr(base.sensors, name)!r}); it defines the observation space"
                )
        cfg = replace(cfg, sensors=spec)
    if "track" in options:
        t = options["track"]
        spec = t if isinstance(t, TrackSpec) else TrackSpec.from_dict(
            {**cfg.track.to_dict(), **(t if isinstance(t, dict) else {"mode": t})}
        )
        cfg = replace(cfg, track=spec)
    if "faults" in options:
        cfg = replace(cfg, faults=_build_faults(options["faults"]))
    if "initial_state" in options:
        cfg = replace(cfg, initial_state=check_initial_state(options["initial_state"],
                                                             gap_limits))
    if label and any(k in options for k in OVERRIDE_KEYS):
        cfg = replace(cfg, scenario=relabel(cfg.scenario))
    return cfg


def config_from_scenario(base: EpisodeConfig, scenario: Any,
                         gap_limits: tuple[float, float]) -> EpisodeConfig:
    """Episode configuration of a scenario (name, Scenario or dict) over ``base``.

    The scenario's parameter and sensor overrides apply on top of the env's
    own; its track, faults, initial state and duration replace the env's. The scenario
    was validated when it was built; here its faults are checked against the
    env's observed sensors and its initial gap against the env's gap limits.
    """
    if isinstance(scenario, str):
        sc = get_scenario(scenario)
    elif isinstance(scenario, Scenario):
        sc = scenario
    elif isinstance(scenario, dict):
        sc = Scenario.from_dict(scenario)
    else:
        raise OptionsError(
            f"scenario must be a name, Scenario or dict, got {type(scenario).__name__}"
        )
    params = base.params.replace(**sc.params) if sc.params else base.params
    sensors = SensorSpec.from_dict(
        {**base.sensors.to_dict(), **(sc.sensors or {}),
         "accelerometer": base.sensors.accelerometer}
    )
    return EpisodeConfig(
        params=params,
        sensors=sensors,
        track=TrackSpec.from_dict(sc.track),
        faults=sc.fault_objects(),
        initial_state=check_initial_state(sc.initial_state, gap_limits),
        scenario=sc.name,
        duration=sc.duration,
    )
