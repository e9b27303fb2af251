"""The learned FDI's entries in the benchmark's policy registry.

Called through the ``maglev_gym.policies`` entry point (``pyproject.toml``):

* ``"clf-ftc"``: the published fault-tolerant controller with the shipped
  learned detector's isolation (:class:`training.fdi.policy.ClassifierFTC`);
* scheme ``"clf-ftc:<model folder>"``: the same with any trained detector
  (``python -m training.fdi train --out <folder>``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from maglev_gym.evaluation import PolicyError, register_policy, register_scheme

__all__ = ["register", "CLF_SCHEME", "CLF_USAGE"]

CLF_SCHEME = "clf-ftc"
CLF_USAGE = "clf-ftc:<detector folder with config.json and model.pt>"


def _shipped(env_params: Any = None, dt: float = 1e-3):
    from training.fdi.policy import clf_ftc

    return clf_ftc(env_params, dt)


def _folder(rest: str, env_params: Any = None, dt: float = 1e-3):
    from training.fdi.models import ModelError
    from training.fdi.policy import clf_ftc

    path = Path(rest)
    if not (path / "config.json").is_file() or not (path / "model.pt").is_file():
        raise PolicyError(f"policy 'clf-ftc:{rest}': {rest!r} is not a detector folder "
                          f"(expected {CLF_USAGE!r})")
    try:
        return clf_ftc(env_params, dt, detector=path)
    except ModelError as exc:
        raise PolicyError(f"policy 'clf-ftc:{rest}': {exc}") from exc


def register() -> None:
    """Register ``clf-ftc`` and the ``clf-ftc:`` scheme."""
    register_policy("clf-ftc", _shipped)
    register_scheme(CLF_SCHEME, _folder, label=lambda rest: f"clf-ftc:{Path(rest).name}",
                    usage=CLF_USAGE)
