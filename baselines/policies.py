"""Policy registry and the optional diagnosis interfaces a policy may expose.

:func:`make_policy` builds a :class:`~baselines.controllers.Policy` by name or
from a controller JSON file. Built-in name: ``"paper"`` (the source's
classical controller, :func:`baselines.controllers.load_controller`). Other
modules add names with :func:`register_policy`: the fault-tolerant controller
``"paper-ftc"`` comes from :mod:`baselines.fdi`, which :func:`make_policy`
imports lazily (if it exists) before looking a name up; learned policies
register themselves the same way.

Prefix ``"ftc:"``: ``"ftc:<controller>"`` (``<controller>`` a controller JSON
file, e.g. ``ftc:results/tune-controller/selected.json``, or ``paper``) is that
classical controller fed by the fault-tolerant gap of :mod:`baselines.fdi`
(analytic redundancy + Kalman + voting; :func:`baselines.fdi.ftc_controller`)
with the default FDI thresholds file. Those thresholds were calibrated on the
paper controller's closed loop; ``"ftc:<controller>@<thresholds JSON>"`` uses a
thresholds file of that design's own (``python -m baselines.calibrate_fdi
--controller <controller> --out <thresholds JSON>``). Label
(:func:`policy_label`): ``ftc:<controller stem>`` (``@<thresholds stem>``).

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
    "FTC_PREFIX",
]

FTC_PREFIX = "ftc:"
"""Prefix of ``"ftc:<controller>[@<thresholds>]"`` policy specs (module docstring)."""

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


def _split_ftc(key: str) -> tuple[str, str | None]:
    """``"ftc:CTRL[@THRESHOLDS]"`` -> ``(CTRL, THRESHOLDS or None)``."""
    rest = key[len(FTC_PREFIX):]
    ctrl, sep, th = rest.partition("@")
    if not ctrl.strip() or (sep and not th.strip()):
        raise PolicyError(
            f"policy {key!r}: expected '{FTC_PREFIX}<controller JSON or paper>"
            "[@<thresholds JSON>]'"
        )
    return ctrl, (th if sep else None)


def _make_ftc(key: str, env_params: EMSParams | None, dt: float) -> Policy:
    ctrl, th = _split_ftc(key)
    if ctrl.lower() != "paper" and not Path(ctrl).is_file():
        raise PolicyError(f"policy {key!r}: controller file {ctrl!r} does not exist")
    if th is not None and not Path(th).is_file():
        raise PolicyError(f"policy {key!r}: thresholds file {th!r} does not exist")
    fdi = importlib.import_module("baselines.fdi")
    try:
        return fdi.ftc_controller(ctrl, params=env_params, dt=dt, thresholds=th)
    except ValueError as exc:  # ControllerError, FDIError
        raise PolicyError(f"cannot build policy {key!r}: {exc}") from exc


def make_policy(
    name_or_path: str | Path, env_params: EMSParams | None = None, dt: float = 1e-3
) -> Policy:
    """Build a policy by registry name, from a controller JSON file, or ``ftc:`` + one.

    Args:
        name_or_path: A registered name (:func:`registered_policies`, e.g.
            ``"paper"``, ``"paper-ftc"``), the path of a controller JSON file
            (:func:`baselines.controllers.load_controller` format), or
            ``"ftc:<controller JSON>[@<thresholds JSON>]"``: that controller
            with the fault-tolerant gap (module docstring).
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
    if key.startswith(FTC_PREFIX):
        return _make_ftc(key, env_params, dt)
    path = Path(key)
    if path.is_file():
        try:
            return load_controller(path, params=env_params, dt=dt)
        except ValueError as exc:
            raise PolicyError(f"cannot load policy file {key!r}: {exc}") from exc
    raise PolicyError(
        f"unknown policy {key!r}: neither a registered name {sorted(_REGISTRY)} "
        f"nor an existing controller JSON file nor '{FTC_PREFIX}<controller JSON>'"
    )


def policy_label(name_or_path: str | Path) -> str:
    """Short display name.

    The registry name; a JSON file's stem; ``ftc:<controller stem>`` (plus
    ``@<thresholds stem>``) for an ``ftc:`` spec, e.g.
    ``"ftc:results/tune-controller/selected.json"`` -> ``"ftc:selected"``.
    """
    key = str(name_or_path)
    if key in _REGISTRY:
        return key
    if key.startswith(FTC_PREFIX):
        try:
            ctrl, th = _split_ftc(key)
        except PolicyError:
            return key
        label = FTC_PREFIX + (ctrl if ctrl.lower() == "paper" else Path(ctrl).stem)
        return label if th is None else f"{label}@{Path(th).stem}"
    return Path(key).stem
