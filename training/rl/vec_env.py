"""A stable-baselines3 ``VecEnv`` over the native batched ``MaglevEMS-v0``.

SB3 wants its own :class:`~stable_baselines3.common.vec_env.VecEnv` (auto-reset
in the step that ends an episode, the final observation in
``info["terminal_observation"]``). :func:`make_sb3_vec_env` builds one over
:class:`maglev_gym.vector_env.MaglevEMSVectorEnv` in Gymnasium's same-step
autoreset mode, called the way SB3's ``make_vec_env`` is::

    from training import make_sb3_vec_env
    venv = make_sb3_vec_env("MaglevEMS-v0", n_envs=256, seed=0,
                            env_kwargs={"scenario_sampler": ScenarioSampler("train")})
    PPO("MlpPolicy", venv).learn(100_000)

It gives, episode for episode, what ``make_vec_env`` (a ``DummyVecEnv`` of
single envs) gives for the same seed (tested), at a fraction of the cost:
every sub-env is stepped in one compiled kernel.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices

import maglev_gym  # noqa: F401  (registers MaglevEMS-v0)
from maglev_gym.errors import MaglevGymError

__all__ = ["MaglevSB3VecEnv", "make_sb3_vec_env", "VecEnvError"]

PER_ENV_ATTRS = ("configs",)
"""Vector-env attributes with one entry per sub-env (``get_attr`` returns entry ``i``)."""


class VecEnvError(MaglevGymError, ValueError):
    """Bad argument to the SB3 adapter (env id, n_envs, seed, indices, attribute)."""


class MaglevSB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` over a same-step-autoreset native vector env.

    Args:
        venv: A :class:`~maglev_gym.vector_env.MaglevEMSVectorEnv` (or any
            Gymnasium ``VectorEnv``) built with ``autoreset_mode=SAME_STEP``.
        info_keys: Keys of the vector env's info copied into each sub-env's info
            dict every step (default none: building per-env dicts of 17 keys
            costs more than the physics). SB3's own keys are always there:
            ``TimeLimit.truncated`` (every step) and, where an episode ended,
            ``terminal_observation`` and ``termination_reason``.

    Raises:
        VecEnvError: the vector env does not autoreset in the same step.
    """

    def __init__(self, venv: gym.vector.VectorEnv, info_keys: Sequence[str] = ()) -> None:
        mode = venv.metadata.get("autoreset_mode")
        if mode != AutoresetMode.SAME_STEP:
            raise VecEnvError(
                f"the vector env's autoreset_mode is {mode!r}; SB3 needs "
                "AutoresetMode.SAME_STEP (build it with autoreset_mode='same_step')")
        self.venv = venv
        self.info_keys = tuple(info_keys)
        self._actions: np.ndarray | None = None
        super().__init__(venv.num_envs, venv.single_observation_space,
                         venv.single_action_space)

    # ------------------------------------------------------------- contract
    def reset(self) -> np.ndarray:
        """Reset every sub-env with the seeds and options set since the last reset."""
        seeds = list(self._seeds)
        opts = [o or None for o in self._options]
        seed: Any
        if all(s is None for s in seeds):
            seed = None
        elif seeds == list(range(seeds[0], seeds[0] + self.num_envs)):
            seed = seeds[0]
        else:
            seed = seeds
        options = None if all(o is None for o in opts) else {"per_env": opts}
        obs, info = self.venv.reset(seed=seed, options=options)
        self.reset_infos = self._infos(info)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions for :meth:`step_wait`."""
        self._actions = actions

    def step_wait(self):
        """Step every sub-env; ended ones are reset in the same step (SB3's convention).

        Returns:
            ``(obs, rewards float32, dones bool, infos)``.
        """
        if self._actions is None:
            raise VecEnvError("step_wait() called without step_async()")
        actions = np.asarray(self._actions).reshape(self.num_envs, -1)
        self._actions = None
        obs, rew, te, tr, info = self.venv.step(actions)
        dones = np.logical_or(te, tr)
        infos = self._infos(info)
        trunc = np.logical_and(tr, np.logical_not(te))
        for i, d in enumerate(infos):
            d["TimeLimit.truncated"] = bool(trunc[i])
        if dones.any():
            final_obs = info["final_obs"]
            final = info["final_info"]
            reasons = final.get("termination_reason")
            for i in np.flatnonzero(dones).tolist():
                infos[i]["terminal_observation"] = final_obs[i]
                why = None if reasons is None else reasons[i]  # None: not terminated
                infos[i]["termination_reason"] = "" if why is None else str(why)
                for k in self.info_keys:  # the ended step's values, not the new episode's
                    infos[i][k] = final[k][i]
        return obs, np.asarray(rew, dtype=np.float32), dones, infos

    def _infos(self, info: dict[str, Any]) -> list[dict[str, Any]]:
        if not self.info_keys:
            return [{} for _ in range(self.num_envs)]
        cols = [(k, info[k]) for k in self.info_keys]
        return [{k: v[i] for k, v in cols} for i in range(self.num_envs)]

    def close(self) -> None:
        """Close the vector env."""
        self.venv.close()

    # ---------------------------------------------------------- attributes
    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)) and not isinstance(indices, bool):
            idx = [int(indices)]
        elif isinstance(indices, Iterable):
            idx = [int(i) for i in indices]
        else:
            raise VecEnvError(f"indices = {indices!r} must be None, an int or a list of ints")
        n = self.num_envs
        bad = [i for i in idx if not -n <= i < n]
        if bad:
            raise VecEnvError(f"indices {bad} out of range [{-n}, {n - 1}] (negative ones count "
                              "from the end, as in DummyVecEnv)")
        return [i % n for i in idx]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attribute of each sub-env: the vector env's (shared), or entry ``i`` of a
        per-env one (:data:`PER_ENV_ATTRS`).

        Raises:
            AttributeError: the vector env has no such attribute (as SB3 expects).
        """
        idx = self._indices(indices)
        base = self.venv.unwrapped
        if attr_name in PER_ENV_ATTRS:
            vals = getattr(base, attr_name)
            return [vals[i] for i in idx]
        value = getattr(base, attr_name)  # AttributeError propagates, as SB3 expects
        return [value for _ in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set a shared attribute of the vector env (all sub-envs at once).

        Only an attribute the vector env declares in ``SETTABLE_ATTRIBUTES`` (those it
        reads again after construction, e.g. ``max_episode_steps`` at the next reset) is
        set: any other (``dt``, ``u_span``, the spaces, ...) was consumed when the env was
        built, and setting it would change what ``get_attr`` says but not what the env does.

        Raises:
            VecEnvError: ``indices`` is not every sub-env (the sub-envs share one
                object), the attribute does not exist, or it cannot take effect (the
                message lists those that can).
        """
        idx = self._indices(indices)
        if sorted(set(idx)) != list(range(self.num_envs)):
            raise VecEnvError(f"set_attr({attr_name!r}) sets every sub-env at once (they "
                              f"share one vector env); indices {idx} is not all of "
                              f"0..{self.num_envs - 1}")
        base = self.venv.unwrapped
        if not hasattr(base, attr_name):
            raise VecEnvError(f"the vector env has no attribute {attr_name!r}")
        settable = tuple(getattr(base, "SETTABLE_ATTRIBUTES", ()))
        if attr_name not in settable:
            raise VecEnvError(
                f"set_attr({attr_name!r}): the vector env does not read {attr_name!r} again "
                f"after construction, so setting it would not take effect; build a new env "
                f"instead (settable: {list(settable)})")
        setattr(base, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None,
                   **method_kwargs) -> list[Any]:
        """Call a vector-env method once and return its result for each index.

        ``render`` returns sub-env ``i``'s frame for index ``i``.

        Raises:
            VecEnvError: the vector env has no such method.
        """
        idx = self._indices(indices)
        base = self.venv.unwrapped
        fn = getattr(base, method_name, None)
        if not callable(fn):
            raise VecEnvError(f"the vector env has no method {method_name!r}")
        out = fn(*method_args, **method_kwargs)
        if method_name == "render" and isinstance(out, tuple):
            return [out[i] for i in idx]
        return [out for _ in idx]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        """Sub-envs are not Gymnasium envs: never wrapped (use ``VecMonitor``)."""
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One RGB frame per sub-env (``render_mode="rgb_array"``)."""
        frames = self.venv.render()
        return [None] * self.num_envs if frames is None else list(frames)


def make_sb3_vec_env(env_id: str = "MaglevEMS-v0", n_envs: int = 1, seed: int | None = None,
                     env_kwargs: dict[str, Any] | None = None, monitor: bool = True,
                     info_keys: Sequence[str] = ()) -> VecEnv:
    """SB3 ``VecEnv`` of ``n_envs`` sub-envs of the native vector env, like ``make_vec_env``.

    Args:
        env_id: A registered env id with a ``vector_entry_point`` that supports
            same-step autoreset (``MaglevEMS-v0``).
        n_envs: Number of sub-envs (>= 1).
        seed: Sub-env ``i`` is reset with ``seed + i`` at the first reset (as
            ``make_vec_env``); ``None``: unseeded.
        env_kwargs: Keyword arguments of the vector env (those of the single
            env, e.g. ``scenario``, ``scenario_sampler``, ``max_episode_steps``).
        monitor: Wrap in :class:`~stable_baselines3.common.vec_env.VecMonitor`
            (episode returns and lengths for SB3's logger; ``make_vec_env``
            wraps each env in ``Monitor``).
        info_keys: See :class:`MaglevSB3VecEnv`.

    Raises:
        VecEnvError: bad ``n_envs``/``seed``/``env_kwargs``, or an env id without a
            vector entry point.
    """
    if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
        raise VecEnvError(f"n_envs = {n_envs!r} must be an integer >= 1")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))
                             or seed < 0):
        raise VecEnvError(f"seed = {seed!r} must be None or an integer >= 0")
    kw = dict(env_kwargs or {})
    for bad in ("num_envs", "autoreset_mode", "vectorization_mode"):
        if bad in kw:
            raise VecEnvError(f"env_kwargs may not set {bad!r} (make_sb3_vec_env sets it)")
    try:
        spec = gym.spec(env_id)
    except gym.error.Error as exc:
        raise VecEnvError(f"unknown env id {env_id!r}: {exc}") from exc
    if spec.vector_entry_point is None:
        raise VecEnvError(f"env {env_id!r} has no vector_entry_point; use SB3's make_vec_env")
    venv = gym.make_vec(env_id, num_envs=int(n_envs), vectorization_mode="vector_entry_point",
                        autoreset_mode=AutoresetMode.SAME_STEP, **kw)
    out: VecEnv = MaglevSB3VecEnv(venv, info_keys=info_keys)
    if seed is not None:
        out.seed(int(seed))
    if monitor:
        out = VecMonitor(out)
    return out
