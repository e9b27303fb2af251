"""Policy registry and the optional diagnosis interfaces a policy may expose.

:func:`make_policy` builds a :class:`~baselines.controllers.Policy` by name or
from a controller JSON file. Built-in name: ``"paper"`` (the source's
classical controller, :func:`baselines.controllers.load_controller`). Other
modules add names with :func:`register_policy`: the fault-tolerant controller
``"paper-ftc"`` comes from :mod:`baselines.fdi`, which :func:`make_policy`
imports lazily (if it exists) before looking a name up; learned policies
register themselves the same way.

Optional interfaces, checked by :mod:`baselines.rollout` with ``isinstance``:

* :class:`Diagnoser`: ``diagnosis(state) -> (alarm, isolated)``, per env,
  computed from the state ``predict`` just returned: ``alarm`` bool
  ``(n_envs,)`` (a fault is currently signalled), ``isolated`` int
  ``(n_envs,)`` (index of the isolated sensor in observation order:
  0 gap, 1 flux, 2 current; ``-1`` for none).
* :class:`SignalProvider`: ``signals(state) -> {name: (n_envs,) array}``,
  internal signals to record, e.g. ``"gap_estimated"`` (Kalman estimate),
  ``"gap_calculated"`` (from current and flux, spec section 9) and
  ``"gap_used"`` (the gap fed to the controller), all absolute gaps [m].
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from baselines.controllers import Policy, load_controller
from maglev_gym.params import EMSParams

__all__ = [
    "PolicyError",
    "Diagnoser",
    "SignalProvider",
    "PolicyFactory",
    "register_policy",
    "registered_policies",
    "make_policy",
    "policy_label",
]

PolicyFactory = Callable[..., Policy]
"""``factory(env_params: EMSParams | None, dt: float) -> Policy``."""

_LAZY_MODULES: tuple[str, ...] = ("baselines.fdi",)
"""Modules imported (if present) before a name lookup; they call :func:`register_policy`."""

_REGISTRY: dict[str, PolicyFactory] = {}


class PolicyError(ValueError):
    """Unknown policy name, unreadable policy file or a bad registration."""


@runtime_checkable
class Diagnoser(Protocol):
    """A policy that reports fault detection and isolation (module docstring)."""

    def diagnosis(self, state: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(alarm bool (n_envs,), isolated int (n_envs,), -1 = none)`` for ``state``."""
        ...


@runtime_checkable
class SignalProvider(Protocol):
    """A policy that exposes internal signals to record (module docstring)."""

    def signals(self, state: Any) -> dict[str, np.ndarray]:
        """``{name: array (n_envs,)}`` for ``state``."""
        ...


def register_policy(name: str, factory: PolicyFactory, *, overwrite: bool = False) -> None:
    """Add a policy name.

    Args:
        name: Registry name (non-empty, not a path to an existing file).
        factory: ``factory(env_params, dt) -> Policy``.
        overwrite: Replace an existing registration (otherwise an error,
            except re-registering the very same factory, which is a no-op).

    Raises:
        PolicyError: bad name or factory, or a clash.
    """
    if not isinstance(name, str) or not name.strip():
        raise PolicyError(f"policy name must be a non-empty string, got {name!r}")
    if not callable(factory):
        raise PolicyError(f"factory for policy {name!r} must be callable, got {factory!r}")
    old = _REGISTRY.get(name)
    if old is not None and old is not factory and not overwrite:
        raise PolicyError(f"policy {name!r} is already registered; pass overwrite=True")
    _REGISTRY[name] = factory


def _paper(env_params: EMSParams | None = None, dt: float = 1e-3) -> Policy:
    return load_controller("paper", params=env_params, dt=dt)


register_policy("paper", _paper)


def _load_lazy() -> None:
    for mod in _LAZY_MODULES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:  # the module exists but one of its imports is missing
                raise


def registered_policies() -> list[str]:
    """Names :func:`make_policy` knows (after the lazy imports)."""
    _load_lazy()
    return sorted(_REGISTRY)


def make_policy(
    name_or_path: str | Path, env_params: EMSParams | None = None, dt: float = 1e-3
) -> Policy:
    """Build a policy by registry name or from a controller JSON file.

    Args:
        name_or_path: A registered name (:func:`registered_policies`, e.g.
            ``"paper"``, ``"paper-ftc"``) or the path of a controller JSON file
            (:func:`baselines.controllers.load_controller` format).
        env_params: Plant parameters the controller is built for (default:
            nominal :class:`~maglev_gym.params.EMSParams`).
        dt: Control period [s] (the env's ``dt``).

    Raises:
        PolicyError: neither a known name nor an existing file, or the file is invalid.
    """
    key = str(name_or_path)
    _load_lazy()
    if key in _REGISTRY:
        return _REGISTRY[key](env_params, dt)
    path = Path(key)
    if path.is_file():
        try:
            return load_controller(path, params=env_params, dt=dt)
        except ValueError as exc:
            raise PolicyError(f"cannot load policy file {key!r}: {exc}") from exc
    raise PolicyError(
        f"unknown policy {key!r}: neither a registered name {sorted(_REGISTRY)} "
        "nor an existing controller JSON file"
    )


def policy_label(name_or_path: str | Path) -> str:
    """Short display name: the registry name, or a JSON file's stem."""
    key = str(name_or_path)
    return key if key in _REGISTRY else Path(key).stem
