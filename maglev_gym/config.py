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
                   all pieces below (each may still be overridden)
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
``ScenarioError``), all subclasses of ``ValueError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from maglev_gym.params import EMSParams, ParameterError
from maglev_gym.physics import equilibrium_current
from maglev_gym.sensors import SensorSpec
from maglev_gym.track import TrackSpec

__all__ = ["EpisodeConfig", "OptionsError", "OPTION_KEYS", "resolve_options"]

OPTION_KEYS = ("scenario", "track", "faults", "params", "sensors", "initial_state")
INITIAL_STATE_KEYS = ("gap", "current", "velocity")


class OptionsError(ValueError):
    """Reset options or env arguments are invalid."""


@dataclass(frozen=True)
class EpisodeConfig:
    """Everything that defines one episode.

    Attributes:
        params: Plant parameters.
        sensors: Sensor noise and ranges.
        track: Track input.
        faults: Fault specs (plain dicts; built into objects at reset).
        initial_state: Optional overrides of the initial state.
        scenario: Name of the scenario this config came from ("" if none).
    """

    params: EMSParams = field(default_factory=EMSParams)
    sensors: SensorSpec = field(default_factory=SensorSpec)
    track: TrackSpec = field(default_factory=TrackSpec)
    faults: tuple[dict, ...] = ()
    initial_state: dict[str, float] = field(default_factory=dict)
    scenario: str = ""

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


def _check_initial_state(state: Any, gap_min: float, gap_max: float) -> dict[str, float]:
    if state is None:
        return {}
    if not isinstance(state, dict):
        raise OptionsError(f"initial_state must be a dict, got {type(state).__name__}")
    unknown = sorted(set(state) - set(INITIAL_STATE_KEYS))
    if unknown:
        raise OptionsError(
            f"unknown initial_state key(s) {unknown}; allowed: {list(INITIAL_STATE_KEYS)}"
        )
    out = {}
    for k, v in state.items():
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
            raise OptionsError(f"initial_state[{k!r}] must be a number, got {v!r}")
        if not math.isfinite(v):
            raise OptionsError(f"initial_state[{k!r}] = {v!r} must be finite")
        out[k] = float(v)
    if "gap" in out and not gap_min < out["gap"] < gap_max:
        raise OptionsError(
            f"initial_state['gap'] = {out['gap']!r} m must lie in ({gap_min}, {gap_max}) m"
        )
    return out


def _check_faults(faults: Any, sensor_names: tuple[str, ...]) -> tuple[dict, ...]:
    from maglev_gym.faults import FaultSet, make_faults

    if faults is None:
        return ()
    if not isinstance(faults, (list, tuple)):
        raise OptionsError(f"faults must be a list of fault specs, got {type(faults).__name__}")
    # Build once to validate (types, keys, values, sensors present).
    FaultSet(make_faults(list(faults)), sensor_names)
    return tuple(dict(f) for f in faults)


def resolve_options(
    base: EpisodeConfig,
    options: dict[str, Any] | None,
    gap_limits: tuple[float, float],
) -> EpisodeConfig:
    """Apply reset ``options`` on top of ``base`` and validate the result.

    Args:
        base: The env's default configuration.
        options: Reset options (see the module docstring) or ``None``.
        gap_limits: ``(gap_min, gap_max)`` of the env, to validate an initial gap.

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
        cfg = replace(cfg, faults=_check_faults(options["faults"], cfg.sensors.names))
    if "initial_state" in options:
        cfg = replace(cfg, initial_state=_check_initial_state(options["initial_state"],
                                                              *gap_limits))
    if cfg.faults:
        _check_faults(cfg.faults, cfg.sensors.names)
    return cfg


def config_from_scenario(base: EpisodeConfig, scenario: Any,
                         gap_limits: tuple[float, float]) -> EpisodeConfig:
    """Episode configuration of a scenario (name, Scenario or dict) over ``base``.

    The scenario's parameter and sensor overrides apply on top of the env's
    own; its track, faults and initial state replace the env's.
    """
    from maglev_gym.scenarios import Scenario, get_scenario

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
        faults=_check_faults(list(sc.faults), sensors.names),
        initial_state=_check_initial_state(sc.initial_state, *gap_limits),
        scenario=sc.name,
    )
