"""Scenario data: one benchmark scenario as plain, validated, JSON-serialisable data.

A :class:`Scenario` holds a track spec (:class:`~maglev_gym.track.TrackSpec`
dict), a tuple of fault specs (:func:`~maglev_gym.faults.make_fault` dicts),
optional parameter and sensor overrides, an optional initial state and an
episode duration. It is validated on construction; :meth:`Scenario.to_options`
gives the env's ``reset`` options. The named catalogue is
:mod:`maglev_gym.scenarios.catalogue`, the split-aware sampler
:mod:`maglev_gym.scenarios.sampler`.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from maglev_gym._spec import is_real
from maglev_gym.errors import MaglevGymError
from maglev_gym.faults import Fault, FaultError, IntermittentFault, check_faults, make_faults
from maglev_gym.options import INITIAL_STATE_KEYS, InitialStateError, check_initial_state
from maglev_gym.params import EMSParams, ParameterError
from maglev_gym.sensors import SensorError, SensorSpec
from maglev_gym.track import TrackError, TrackSpec

__all__ = [
    "ScenarioError",
    "Scenario",
    "FAULT_SENSORS",
    "INITIAL_STATE_KEYS",
    "EPISODE_DURATION",
]


class ScenarioError(MaglevGymError, ValueError):
    """A scenario is invalid, or an unknown scenario or split was requested."""


FAULT_SENSORS: tuple[str, ...] = ("gap", "flux", "current")
"""Sensors the catalogue and the sampler put faults on."""

EPISODE_DURATION = 5.0
"""Duration [s] of catalogue and sampled episodes."""

NOMINAL_MEAN_ON: float = IntermittentFault.__dataclass_fields__["mean_on"].default


@dataclass(frozen=True)
class Scenario:
    """One benchmark scenario (plain data, validated on construction).

    Attributes:
        name: Unique, non-empty name.
        version: Integer version (>= 1); bump when the content changes.
        description: Human-readable description.
        track: :class:`~maglev_gym.track.TrackSpec` dict (stored with all
            fields filled in).
        faults: Fault spec dicts (stored with defaults resolved).
        params: :class:`~maglev_gym.params.EMSParams` overrides.
        sensors: :class:`~maglev_gym.sensors.SensorSpec` overrides.
        initial_state: ``None`` (env default) or a dict with keys among
            :data:`~maglev_gym.options.INITIAL_STATE_KEYS` (absolute gap [m] > 0,
            current [A], velocity [m/s]; :func:`~maglev_gym.options.check_initial_state`).
        duration: Episode duration [s] (> 0), or ``None`` for the env default.

    Raises:
        ScenarioError: any invalid field (the message names the scenario,
            the field and the value).
    """

    name: str
    version: int
    description: str
    track: dict[str, Any]
    faults: tuple[dict[str, Any], ...]
    params: dict[str, Any] = field(default_factory=dict)
    sensors: dict[str, Any] = field(default_factory=dict)
    initial_state: dict[str, float] | None = None
    duration: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ScenarioError(f"scenario name must be a non-empty string, got {self.name!r}")
        where = f"scenario {self.name!r}"
        if not isinstance(self.version, (int, np.integer)) or isinstance(self.version, bool) \
                or self.version < 1:
            raise ScenarioError(f"{where}: version = {self.version!r} must be an integer >= 1")
        if not isinstance(self.description, str):
            raise ScenarioError(f"{where}: description must be a string, got "
                                f"{self.description!r}")
        set_ = object.__setattr__
        set_(self, "version", int(self.version))
        try:
            set_(self, "track", TrackSpec.from_dict(self.track).to_dict())
        except TrackError as err:
            raise ScenarioError(f"{where}: track: {err}") from err
        for key in ("params", "sensors"):
            if not isinstance(getattr(self, key), Mapping):
                raise ScenarioError(f"{where}: {key} must be a dict, got "
                                    f"{getattr(self, key)!r}")
        try:
            EMSParams.from_dict(self.params)
        except ParameterError as err:
            raise ScenarioError(f"{where}: params: {err}") from err
        set_(self, "params", copy.deepcopy(dict(self.params)))
        try:
            sensor_spec = SensorSpec.from_dict(dict(self.sensors))
        except (SensorError, TypeError, ValueError) as err:
            raise ScenarioError(f"{where}: sensors: {err}") from err
        set_(self, "sensors", {k: (list(v) if isinstance(v, tuple) else copy.deepcopy(v))
                               for k, v in self.sensors.items()})
        if isinstance(self.faults, (Mapping, str)) or not isinstance(self.faults, Sequence):
            raise ScenarioError(f"{where}: faults must be a list of dicts, got {self.faults!r}")
        try:
            built = check_faults(make_faults(list(self.faults)), sensor_spec.names)
        except FaultError as err:
            raise ScenarioError(f"{where}: faults: {err}") from err
        set_(self, "faults", tuple(f.to_dict() for f in built))
        set_(self, "_fault_objects", built)  # not a field: data stays the dicts above
        if self.initial_state is not None:
            try:
                set_(self, "initial_state", check_initial_state(self.initial_state))
            except InitialStateError as err:
                raise ScenarioError(f"{where}: {err}") from err
        if self.duration is not None:
            if not is_real(self.duration) or not (math.isfinite(self.duration)
                                                   and self.duration > 0):
                raise ScenarioError(f"{where}: duration = {self.duration!r} must be a finite "
                                    "number > 0 or None")
            set_(self, "duration", float(self.duration))

    def fault_objects(self) -> tuple[Fault, ...]:
        """The validated fault objects of :attr:`faults`, built once on construction.

        The env's configuration uses them instead of building the specs again.
        They are shared, read-only prototypes: do not step them (copy them with
        :func:`~maglev_gym.faults.make_faults` to get fresh ones).
        """
        built = self.__dict__.get("_fault_objects")
        if built is None:  # e.g. unpickled from a version without it
            built = tuple(make_faults(list(self.faults)))
            object.__setattr__(self, "_fault_objects", built)
        return built

    # ----------------------------------------------------------- conversions
    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict of all fields (deep copy)."""
        return {
            "name": self.name,
            "version": self.version,
            "description": self.description,
            "track": dict(self.track),
            "faults": [dict(f) for f in self.faults],
            "params": copy.deepcopy(self.params),
            "sensors": copy.deepcopy(self.sensors),
            "initial_state": None if self.initial_state is None else dict(self.initial_state),
            "duration": self.duration,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Scenario:
        """Build from a dict as written by :meth:`to_dict`.

        Raises:
            ScenarioError: not a dict, unknown or missing keys, or invalid content.
        """
        if not isinstance(data, Mapping):
            raise ScenarioError(f"scenario must be a dict, got {type(data).__name__}")
        fields_ = list(dataclasses.fields(cls))
        allowed = [f.name for f in fields_]
        unknown = sorted(set(data) - set(allowed))
        if unknown:
            raise ScenarioError(f"unknown scenario key(s) {unknown}; allowed: {allowed}")
        missing_ = dataclasses.MISSING
        required = [f.name for f in fields_
                    if f.default is missing_ and f.default_factory is missing_]
        missing = [k for k in required if k not in data]
        if missing:
            raise ScenarioError(f"scenario {data.get('name')!r} lacks key(s) {missing}; "
                                f"required: {required}")
        kwargs = dict(data)
        if isinstance(kwargs.get("faults"), list):
            kwargs["faults"] = tuple(kwargs["faults"])
        return cls(**kwargs)

    def to_json(self, **kwargs: Any) -> str:
        """JSON text of :meth:`to_dict` (keyword arguments go to :func:`json.dumps`)."""
        return json.dumps(self.to_dict(), **kwargs)

    @classmethod
    def from_json(cls, text: str) -> Scenario:
        """Build from JSON text.

        Raises:
            ScenarioError: invalid JSON or content.
        """
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise ScenarioError(f"scenario JSON is invalid: {err}") from err
        return cls.from_dict(data)

    def replace(self, **changes: Any) -> Scenario:
        """Copy with some fields changed (validated).

        Raises:
            ScenarioError: unknown field or invalid content.
        """
        return Scenario.from_dict({**self.to_dict(), **changes})

    def to_options(self) -> dict[str, Any]:
        """Options for the env's ``reset(options=...)``.

        Returns:
            ``{"track": dict, "faults": [dict, ...], "params": dict,
            "sensors": dict, "initial_state": dict | None}`` (fresh copies).
        """
        d = self.to_dict()
        return {k: d[k] for k in ("track", "faults", "params", "sensors", "initial_state")}
