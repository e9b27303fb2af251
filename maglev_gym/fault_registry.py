"""The fault types' names, integer labels and classes (:func:`register_fault`).

The registry half of :mod:`maglev_gym.faults`, which re-exports every name here; a
user's own :class:`~maglev_gym.faults.Fault` subclass is added with
:func:`register_fault` and removed with :func:`unregister_fault`.
"""

from __future__ import annotations

from typing import TypeVar

from maglev_gym.errors import MaglevGymError

__all__ = ["FaultError", "FAULT_TYPES", "FAULT_REGISTRY", "FAULT_TYPE_IDS", "fault_type_id",
           "fault_type_name", "register_fault", "unregister_fault"]


class FaultError(MaglevGymError, ValueError):
    """A fault specification is invalid, or a fault is used wrongly."""


FAULT_TYPES: tuple[str, ...] = (
    "bias",
    "drift",
    "gain",
    "stuck",
    "noise",
    "dropout",
    "intermittent",
    "coloured_zero",
)
"""Built-in fault types in their stable order; label id = position + 1 (0 = healthy)."""

FAULT_REGISTRY: dict[str, type] = {}
"""Fault classes (:class:`~maglev_gym.faults.Fault` subclasses) by ``type_name``
(filled by :func:`register_fault`)."""

FAULT_TYPE_IDS: dict[str, int] = {"none": 0, **{n: i + 1 for i, n in enumerate(FAULT_TYPES)}}
"""Integer label per fault type; types registered later get the next free ids."""

_ID_NAMES: dict[int, str] = {i: n for n, i in FAULT_TYPE_IDS.items()}


def fault_type_id(name: str) -> int:
    """Integer label of a fault type name (``"none"`` -> 0).

    Raises:
        FaultError: unknown name.
    """
    try:
        return FAULT_TYPE_IDS[name]
    except KeyError:
        raise FaultError(
            f"unknown fault type {name!r}; allowed: {sorted(FAULT_TYPE_IDS)}"
        ) from None


def fault_type_name(type_id: int) -> str:
    """Fault type name of an integer label (0 -> ``"none"``).

    Raises:
        FaultError: unknown id.
    """
    try:
        return _ID_NAMES[int(type_id)]
    except (KeyError, TypeError, ValueError):
        raise FaultError(
            f"unknown fault type id {type_id!r}; allowed: 0..{max(_ID_NAMES)}"
        ) from None


_F = TypeVar("_F", bound=type)  # a Fault subclass (faults.py imports this module)


def register_fault(cls: _F) -> _F:
    """Class decorator adding a :class:`Fault` subclass to :data:`FAULT_REGISTRY`.

    A type not among the built-in :data:`FAULT_TYPES` gets the next free label id.

    Raises:
        FaultError: the class has no ``type_name`` or the name is taken by another class.
    """
    name = getattr(cls, "type_name", "")
    if not isinstance(name, str) or not name or name == "none":
        raise FaultError(f"fault class {cls.__name__} needs a type_name other than 'none'")
    if name in FAULT_REGISTRY and FAULT_REGISTRY[name] is not cls:
        raise FaultError(
            f"fault type {name!r} already registered by {FAULT_REGISTRY[name].__name__}"
        )
    FAULT_REGISTRY[name] = cls
    if name not in FAULT_TYPE_IDS:
        FAULT_TYPE_IDS[name] = max(FAULT_TYPE_IDS.values()) + 1
        _ID_NAMES[FAULT_TYPE_IDS[name]] = name
    return cls


def unregister_fault(name: str) -> None:
    """Remove a type :func:`register_fault` added (its class and its label id).

    Raises:
        FaultError: ``name`` is a built-in type (:data:`FAULT_TYPES`) or not registered.
    """
    if name in FAULT_TYPES:
        raise FaultError(f"fault type {name!r} is built in and cannot be unregistered")
    if name not in FAULT_REGISTRY:
        raise FaultError(f"fault type {name!r} is not registered; registered: "
                         f"{sorted(FAULT_REGISTRY)}")
    del FAULT_REGISTRY[name]
    _ID_NAMES.pop(FAULT_TYPE_IDS.pop(name), None)
