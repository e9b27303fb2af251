"""The RL policies' entries in the benchmark's policy registry (entry point ``training-rl``).

* names ``ppo-residual``, ``sac-residual``, ``bc-paper``, ... : the shipped models,
  every directory of ``training/rl/models/`` (loaded the safe way,
  :func:`training.rl.policy.load_policy_dir`: weights only, statistics as arrays);
* scheme ``rl:<policy directory>``: any policy directory written by training
  (e.g. ``rl:results/rl/ppo-residual/best``), loaded the same safe way;
* scheme ``sb3:<zip>``: any stable-baselines3 zip (``PPO.load``, ...). **An SB3 zip is
  a pickle: loading it executes code from the file.** Give it only files you trust.
  With a ``pipeline.json`` beside it the model runs behind that pipeline.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from maglev_gym.evaluation import PolicyError, register_policy, register_scheme

__all__ = ["register", "MODELS_DIR", "shipped_models", "SB3_USAGE", "RL_USAGE"]

MODELS_DIR = Path(__file__).resolve().parent / "models"
"""Where the shipped models live, one directory each."""
SB3_USAGE = "sb3:<SB3 zip> (unpickles the file: runs its code)"
RL_USAGE = "rl:<policy directory> (weights only)"


def shipped_models() -> list[str]:
    """Names of the shipped models (directories of :data:`MODELS_DIR` with a ``policy.pth``)."""
    if not MODELS_DIR.is_dir():
        return []
    return sorted(d.name for d in MODELS_DIR.iterdir() if (d / "policy.pth").is_file())


def _shipped(name: str):
    def factory(env_params: Any = None, dt: float = 1e-3):
        from training.rl.policy import load_policy_dir

        return load_policy_dir(MODELS_DIR / name, env_params, dt)

    factory.__name__ = f"shipped_{name.replace('-', '_')}"
    return factory


def _errors(fn, rest: str, env_params: Any, dt: float, scheme: str):
    from training.rl.pipeline import PipelineError
    from training.rl.policy import PolicyLoadError

    try:
        return fn(rest, env_params, dt)
    except (PolicyLoadError, PipelineError) as exc:
        raise PolicyError(f"policy '{scheme}:{rest}': {exc}") from exc


def _sb3(rest: str, env_params: Any = None, dt: float = 1e-3):
    from training.rl.policy import load_sb3_zip

    return _errors(load_sb3_zip, rest, env_params, dt, "sb3")


def _rl(rest: str, env_params: Any = None, dt: float = 1e-3):
    from training.rl.policy import load_policy_dir

    return _errors(load_policy_dir, rest, env_params, dt, "rl")


def _label(scheme: str):
    def label(rest: str) -> str:
        p = Path(rest)
        stem = p.parent.name if p.name in ("model.zip", "best") else p.stem
        if p.name == "best":
            stem = p.parent.name
        return f"{scheme}:{stem or rest}"

    return label


def register() -> None:
    """Register the shipped models by name and the ``sb3:`` and ``rl:`` schemes."""
    for name in shipped_models():
        register_policy(name, _shipped(name))
    register_scheme("sb3", _sb3, label=_label("sb3"), usage=SB3_USAGE)
    register_scheme("rl", _rl, label=_label("rl"), usage=RL_USAGE)
