"""The versioned scenario catalogue: named, fixed scenarios (version 1, episodes of 5 s).

The table of the catalogue is in the docstring of :mod:`maglev_gym.scenarios`.
A scenario's ``version`` is bumped whenever its content changes, so results
quoted for ``(name, version)`` stay comparable.
"""

from __future__ import annotations

import copy
import difflib

from maglev_gym.faults import DEFAULT_MAGNITUDES, FAULT_TYPES
from maglev_gym.scenarios.scenario import (
    EPISODE_DURATION,
    FAULT_SENSORS,
    NOMINAL_MEAN_ON,
    Scenario,
    ScenarioError,
)

__all__ = ["CATALOGUE", "get_scenario", "list_scenarios"]


def _fault_phrase(ftype: str, sensor: str) -> str:
    m = DEFAULT_MAGNITUDES[ftype][sensor]
    unit = {"gap": "m", "flux": "T", "current": "A"}[sensor]
    return {
        "bias": f"offset +{m:g} {unit}",
        "drift": f"drift +{m:g} {unit}/s",
        "gain": f"gain x{m:g}",
        "stuck": "frozen at the last pre-onset reading",
        "noise": f"extra white noise, std {m:g} {unit}",
        "dropout": "reads 0",
        "intermittent": f"drops to 0 for ~{NOMINAL_MEAN_ON:g} s at random (two-state Markov)",
        "coloured_zero": f"coloured noise around 0 {unit}, std {m:g} {unit}, 20 Hz",
    }[ftype]


def _build_catalogue() -> dict[str, Scenario]:
    det = {"mode": "deterministic"}
    rough = {"mode": "stochastic"}
    both = {"mode": "both"}
    paper_fault = {"type": "coloured_zero", "sensor": "gap", "onset": 1.0, "duration": None,
                   "magnitude": 1e-3, "level": 0.0, "cutoff_hz": 20.0}
    items = [
        Scenario("nominal-gradient", 1, "Fault-free; 5 % gradient transition at 15 m/s "
                 "(jerk-limited S-curve from 0.5 s).", det, (), duration=EPISODE_DURATION),
        Scenario("nominal-rough", 1, "Fault-free; rough track A_r = 1e-7 m at 15 m/s.", rough,
                 (), duration=EPISODE_DURATION),
        Scenario("paper-gap-failure-gradient", 1, "Source's fault (docs/model.md §8.4): at t = 1 s "
                 "the gap sensor reads coloured noise around 0 m (std 1 mm, 20 Hz); gradient "
                 "track.", det, (paper_fault,), duration=EPISODE_DURATION),
        Scenario("paper-gap-failure-rough", 1, "Source's fault (docs/model.md §8.4): at t = 1 s "
                 "the gap sensor reads coloured noise around 0 m (std 1 mm, 20 Hz); rough "
                 "track.", rough, (paper_fault,), duration=EPISODE_DURATION),
    ]
    for ftype in FAULT_TYPES:
        for sensor in FAULT_SENSORS:
            spec = {"type": ftype, "sensor": sensor, "onset": 1.0, "duration": None,
                    "magnitude": DEFAULT_MAGNITUDES[ftype][sensor]}
            items.append(Scenario(
                f"{ftype}-{sensor}", 1,
                f"{sensor} sensor {ftype} fault at t = 1 s, permanent: "
                f"{_fault_phrase(ftype, sensor)}; gradient + rough track.",
                both, (spec,), duration=EPISODE_DURATION,
            ))
    return {s.name: s for s in items}


CATALOGUE: dict[str, Scenario] = _build_catalogue()
"""Named scenarios (see the docstring of :mod:`maglev_gym.scenarios`)."""


def list_scenarios() -> list[str]:
    """Names of the catalogue scenarios, in catalogue order."""
    return list(CATALOGUE)


def get_scenario(name: str) -> Scenario:
    """Catalogue scenario by name (a deep copy: mutating it leaves the catalogue intact).

    Raises:
        ScenarioError: unknown name (the message lists close names and the whole catalogue).
    """
    try:
        return copy.deepcopy(CATALOGUE[name])
    except (KeyError, TypeError):
        pass
    close = difflib.get_close_matches(str(name), list(CATALOGUE), n=5, cutoff=0.5)
    hint = f"did you mean {close}? " if close else ""
    raise ScenarioError(f"unknown scenario {name!r}; {hint}available: {list(CATALOGUE)} "
                        "(maglev_gym.scenarios.list_scenarios())")
