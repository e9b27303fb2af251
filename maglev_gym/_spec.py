"""Shared construction of the frozen spec dataclasses from plain dicts, and their checks."""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")


def is_real(value: Any) -> bool:
    """Whether ``value`` is a real number: a Python or NumPy int or float, not a bool."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def spec_from_dict(cls: type[T], data: Any, error: type[Exception], what: str) -> T:
    """Build the dataclass ``cls`` from ``data`` (a dict, an instance, or None for defaults).

    Args:
        cls: A dataclass whose ``__post_init__`` validates the values.
        data: ``None`` (defaults), an instance of ``cls`` (returned as is) or a dict
            of field values.
        error: Exception type raised for a non-dict or unknown keys.
        what: Name of the spec in messages (e.g. ``"track"``).

    Raises:
        error: ``data`` is not a dict, or has keys that are not fields of ``cls``
            (the message lists the allowed ones).
    """
    if data is None:
        return cls()
    if isinstance(data, cls):
        return data
    allowed = [f.name for f in dataclasses.fields(cls) if not f.name.startswith("_")]
    if not isinstance(data, dict):
        raise error(f"{what} spec must be a dict of {allowed} (or None), got "
                    f"{type(data).__name__} {data!r:.80}")
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise error(f"unknown {what} key(s) {unknown}; allowed: {allowed}")
    return cls(**data)
