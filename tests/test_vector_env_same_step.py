"""Same-step autoreset of the native vector env: the same episodes as next-step and single envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import maglev_gym  # noqa: F401
from maglev_gym.config import OptionsError
from maglev_gym.env import MaglevEMSEnv
from maglev_gym.scenarios import ScenarioSampler
from maglev_gym.vector_env import MaglevEMSVectorEnv

SCENARIOS = ["nominal-rough", "paper-gap-failure-gradient", "stuck-flux", "intermittent-current"]
LIMIT = 150


def _action(obs: np.ndarray, rng: np.random.Generator, i: int) -> np.ndarray:
    """A crude PD on the measured gap plus noise, biased down in odd sub-envs: episodes
    end by contact there and by time in the others."""
    bias = -0.5 if i % 2 else 0.0
    return np.clip(60.0 * (obs[..., 0] - 0.015)[..., None] + bias
                   + rng.normal(0, 0.2, obs.shape[:-1] + (1,)), -1, 1)


def _episodes(venv, n_episodes: int, seed: int) -> list[list[dict]]:
    """The first ``n_episodes`` complete episodes of each sub-env, as lists of steps.

    Each episode: ``obs`` (first .. final), ``reward``, ``terminated``, ``truncated`` of each
    step, the final info's ``true_gap`` and termination reason. The action of a step is drawn
    from a generator keyed by (sub-env, episode), so both modes apply the same actions.
    """
    same = venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    n = venv.num_envs
    obs, _ = venv.reset(seed=seed)
    out: list[list[dict]] = [[] for _ in range(n)]
    cur = [{"obs": [obs[i].copy()], "reward": [], "flags": []} for i in range(n)]
    rngs = [np.random.default_rng([i, 0]) for i in range(n)]
    skip = np.zeros(n, dtype=bool)
    for _ in range(20 * LIMIT * n_episodes):
        if all(len(e) >= n_episodes for e in out):
            break
        # a row being reset (next-step) ignores its action: draw none for it
        actions = np.stack([np.zeros(1) if skip[i] else _action(obs[i], rngs[i], i)
                            for i in range(n)])
        obs, r, te, tr, info = venv.step(actions)
        for i in range(n):
            if skip[i]:  # next-step: this step reset sub-env i
                assert r[i] == 0 and not te[i] and not tr[i]
                cur[i] = {"obs": [obs[i].copy()], "reward": [], "flags": []}
                skip[i] = False
                continue
            ended = bool(te[i] or tr[i])
            last = info["final_obs"][i] if (same and ended) else obs[i]
            cur[i]["obs"].append(np.asarray(last).copy())
            cur[i]["reward"].append(float(r[i]))
            cur[i]["flags"].append((bool(te[i]), bool(tr[i])))
            if ended:
                fin = info["final_info"] if same else info
                cur[i]["final_gap"] = float(fin["true_gap"][i])
                cur[i]["reason"] = str(fin["termination_reason"][i]) if te[i] else ""
                out[i].append(cur[i])
                rngs[i] = np.random.default_rng([i, len(out[i])])
                if same:
                    assert info["_final_obs"][i] and info["_final_info"][i]
                    cur[i] = {"obs": [obs[i].copy()], "reward": [], "flags": []}
                else:
                    skip[i] = True
            elif same and "_final_obs" in info:  # present on steps where some sub-env ended
                assert not info["_final_obs"][i] and info["final_obs"][i] is None
    return [e[:n_episodes] for e in out]


def _single_episodes(n: int, n_episodes: int, seed: int, scenario) -> list[list[dict]]:
    out = []
    for i in range(n):
        env = gym.wrappers.TimeLimit(MaglevEMSEnv(scenario=scenario[i] if isinstance(
            scenario, list) else scenario), LIMIT)
        eps = []
        obs, _ = env.reset(seed=seed + i)
        for j in range(n_episodes):
            rng = np.random.default_rng([i, j])
            ep = {"obs": [obs.copy()], "reward": [], "flags": []}
            while True:
                obs, r, te, tr, info = env.step(_action(obs, rng, i))
                ep["obs"].append(obs.copy())
                ep["reward"].append(float(r))
                ep["flags"].append((bool(te), bool(tr)))
                if te or tr:
                    ep["final_gap"] = float(info["true_gap"])
                    ep["reason"] = str(info["termination_reason"]) if te else ""
                    break
            eps.append(ep)
            obs, _ = env.reset()
        out.append(eps)
    return out


def _assert_same(a: list[list[dict]], b: list[list[dict]]) -> None:
    assert len(a) == len(b)
    for ea, eb in zip(a, b, strict=True):
        assert len(ea) == len(eb)
        for x, y in zip(ea, eb, strict=True):
            np.testing.assert_array_equal(np.stack(x["obs"]), np.stack(y["obs"]))
            assert x["reward"] == y["reward"] and x["flags"] == y["flags"]
            assert x["final_gap"] == y["final_gap"] and x["reason"] == y["reason"]


def test_same_step_equals_next_step_equals_single_envs():
    n, k, seed = 4, 3, 11
    same = MaglevEMSVectorEnv(n, scenario=SCENARIOS, max_episode_steps=LIMIT,
                              autoreset_mode="same_step")
    nxt = MaglevEMSVectorEnv(n, scenario=SCENARIOS, max_episode_steps=LIMIT)
    a, b = _episodes(same, k, seed), _episodes(nxt, k, seed)
    _assert_same(a, b)
    _assert_same(a, _single_episodes(n, k, seed, SCENARIOS))
    flags = [f for env in a for ep in env for f in ep["flags"][-1:]]
    assert any(te for te, _ in flags) and any(tr for _, tr in flags)  # both ends exercised


def test_same_step_with_scenario_sampler_equals_next_step():
    sampler = ScenarioSampler("train")
    kw = {"max_episode_steps": LIMIT, "scenario_sampler": sampler}
    a = _episodes(MaglevEMSVectorEnv(3, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
                                     **kw), 3, 5)
    b = _episodes(MaglevEMSVectorEnv(3, **kw), 3, 5)
    _assert_same(a, b)


def test_autoreset_mode_metadata_and_make_vec():
    venv = gym.make_vec("MaglevEMS-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    assert MaglevEMSVectorEnv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert MaglevEMSVectorEnv(2).metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert MaglevEMSVectorEnv(2, autoreset_mode="SameStep").autoreset_mode == (
        gym.vector.AutoresetMode.SAME_STEP)


@pytest.mark.parametrize("bad", ["disabled", gym.vector.AutoresetMode.DISABLED, 1, None,
                                 "same"])
def test_bad_autoreset_mode_raises(bad):
    with pytest.raises(OptionsError, match=r"autoreset_mode = .* allowed: \['next_step', "
                                           r"'same_step'\]"):
        MaglevEMSVectorEnv(2, autoreset_mode=bad)
