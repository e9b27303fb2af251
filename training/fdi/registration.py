"""The learned FDI's entries in the benchmark's policy registry.

Called through the ``maglev_gym.policies`` entry point (``pyproject.toml``):

* ``"clf-ftc"``: the published fault-tolerant controller with the shipped
  learned detector's isolation (:class:`training.fdi.policy.ClassifierFTC`);
* scheme ``"clf-ftc:<model folder>"``: the same with any trained detector
  (``python -m training.fdi train --out <folder>``);
* ``"clf-i-ftc"`` and scheme ``"clf-i-ftc:<model folder>"``: the same isolation
  driving the integral design's fault-tolerant controller (``paper-i-ftc``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from maglev_gym.evaluation import PolicyError, register_policy, register_scheme

__all__ = ["register", "CLF_SCHEME", "CLF_USAGE", "CLF_I_SCHEME", "CLF_I_USAGE"]

CLF_SCHEME = "clf-ftc"
CLF_USAGE = "clf-ftc:<detector folder with config.json and model.pt>"
CLF_I_SCHEME = "clf-i-ftc"
CLF_I_USAGE = "clf-i-ftc:<detector folder with config.json and model.pt>"
_CONTROLLER = {CLF_SCHEME: "paper", CLF_I_SCHEME: "paper-i"}


def _shipped(name: str):
    def factory(env_params: Any = None, dt: float = 1e-3):
        from training.fdi.policy import ClassifierFTC

        return ClassifierFTC(None, env_params, dt, controller=_CONTROLLER[name])

    return factory


def _folder(name: str):
    usage = f"{name}:<detector folder with config.json and model.pt>"

    def factory(rest: str, env_params: Any = None, dt: float = 1e-3):
        from training.fdi.models import ModelError
        from training.fdi.policy import ClassifierFTC

        path = Path(rest)
        if not (path / "config.json").is_file() or not (path / "model.pt").is_file():
            raise PolicyError(f"policy '{name}:{rest}': {rest!r} is not a detector folder "
                              f"(expected {usage!r})")
        try:
            return ClassifierFTC(path, env_params, dt, controller=_CONTROLLER[name])
        except ModelError as exc:
            raise PolicyError(f"policy '{name}:{rest}': {exc}") from exc

    return factory


# one factory per name, made once: registering again is a no-op, not a clash
_FACTORIES = {name: (_shipped(name), _folder(name)) for name in _CONTROLLER}


def register() -> None:
    """Register ``clf-ftc``, ``clf-i-ftc`` and their ``<name>:<folder>`` schemes."""
    for name, usage in ((CLF_SCHEME, CLF_USAGE), (CLF_I_SCHEME, CLF_I_USAGE)):
        shipped, folder = _FACTORIES[name]
        register_policy(name, shipped)
        register_scheme(name, folder,
                        label=lambda rest, name=name: f"{name}:{Path(rest).name}",
                        usage=usage)
