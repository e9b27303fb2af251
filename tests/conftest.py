"""Fixtures shared by several test modules."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import pytest

from maglev_gym.faults import Fault, register_fault, unregister_fault


@pytest.fixture
def user_fault_type():
    """A user fault type (a square-wave offset, stepped in Python by the env) registered for
    one test and unregistered afterwards; the env's label ids grow by one meanwhile."""

    @register_fault
    @dataclass(kw_only=True)
    class SquareOffset(Fault):
        type_name: ClassVar[str] = "square_offset"

        def apply(self, t, value, rng):
            if not self.window_active(t):
                return value
            return value + self.magnitude * ((int(t * 100) % 2) * 2 - 1)

    yield SquareOffset.type_name
    unregister_fault(SquareOffset.type_name)
