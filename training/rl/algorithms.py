"""The RL algorithms training can run, in one table.

Each entry of :data:`ALGORITHMS` says everything the training, the behaviour-cloning warm
start and the policy loaders need to know about one stable-baselines3 algorithm: its
model and policy classes, whether it learns off-policy (a replay buffer to checkpoint),
the network the clone fits and its deterministic action (the BC head), the output layer
a residual policy zeroes, and whether it keeps a target actor. Stable-baselines3 is
imported only when a class is asked for.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["Algorithm", "ALGORITHMS", "ALGOS", "algorithm"]


@dataclass(frozen=True)
class Algorithm:
    """One stable-baselines3 algorithm (module docstring)."""

    name: str
    """Name on the command line and in ``model.json``."""
    model_path: str
    """``module:Class`` of the SB3 algorithm."""
    policy_path: str
    """``module:Class`` of its policy network (what a policy directory rebuilds)."""
    off_policy: bool
    """Learns from a replay buffer (checkpointed beside the model)."""
    actor_critic: bool
    """One policy network with actor and value layers (``net_arch`` ``pi``/``vf``, a
    state-independent ``log_std``); else separate actor and critic networks."""
    entropy_coef: bool
    """Takes ``ent_coef`` (SAC's entropy coefficient, ``--sac-ent-coef``)."""
    target_actor: bool
    """Keeps a target actor that follows the actor (TD3): synced after a direct edit."""
    bc_module: Callable[[Any], Any]
    """The network whose parameters behaviour cloning fits, from the model."""
    bc_action: Callable[[Any, Any], Any]
    """The network's deterministic action (differentiable) for ``(model, obs)``."""
    output_layer: Callable[[Any], Any]
    """The last linear layer of the action, from the model (zeroed by a residual start)."""
    actor_params: Callable[[Any], list] | None = None
    """The actor's parameters, frozen during an actor warm-up; ``None``: no warm-up."""

    def model_class(self) -> type:
        """The SB3 algorithm class (imports stable-baselines3)."""
        return _load(self.model_path)

    def policy_class(self) -> type:
        """The SB3 policy class."""
        return _load(self.policy_path)

    def sync_target(self, model: Any) -> None:
        """Copy the actor into the target actor, if the algorithm keeps one."""
        if self.target_actor:
            model.actor_target.load_state_dict(model.actor.state_dict())


def _load(path: str) -> type:
    module, name = path.split(":")
    return getattr(importlib.import_module(module), name)


def _ppo_actor(model: Any) -> list:
    pol = model.policy
    return [*pol.mlp_extractor.policy_net.parameters(), *pol.action_net.parameters(),
            pol.log_std]


def _td3_output(model: Any) -> Any:
    import torch

    return [m for m in model.actor.mu if isinstance(m, torch.nn.Linear)][-1]


ALGORITHMS: dict[str, Algorithm] = {
    "ppo": Algorithm(
        "ppo", "stable_baselines3:PPO", "stable_baselines3.common.policies:ActorCriticPolicy",
        off_policy=False, actor_critic=True, entropy_coef=False, target_actor=False,
        bc_module=lambda m: m.policy,
        bc_action=lambda m, obs: m.policy.get_distribution(obs).distribution.mean,
        output_layer=lambda m: m.policy.action_net, actor_params=_ppo_actor),
    "sac": Algorithm(
        "sac", "stable_baselines3:SAC", "stable_baselines3.sac.policies:SACPolicy",
        off_policy=True, actor_critic=False, entropy_coef=True, target_actor=False,
        bc_module=lambda m: m.actor,
        bc_action=lambda m, obs: m.actor(obs, deterministic=True),
        output_layer=lambda m: m.actor.mu),
    "td3": Algorithm(
        "td3", "stable_baselines3:TD3", "stable_baselines3.td3.policies:TD3Policy",
        off_policy=True, actor_critic=False, entropy_coef=False, target_actor=True,
        bc_module=lambda m: m.actor,
        bc_action=lambda m, obs: m.actor(obs),
        output_layer=_td3_output),
}
"""The algorithms by name."""

ALGOS: tuple[str, ...] = tuple(ALGORITHMS)
"""Algorithm names (what ``--algo`` and a policy directory's ``model.json`` may name)."""


def algorithm(name: str, error: type[Exception]) -> Algorithm:
    """The table entry of ``name``.

    Raises:
        error: an unknown name (the allowed ones named); the caller's error class.
    """
    if name not in ALGORITHMS:
        raise error(f"algo {name!r} unknown; allowed: {list(ALGOS)}")
    return ALGORITHMS[name]
