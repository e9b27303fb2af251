"""The single env's fast step path behaves as its general one."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import maglev_gym  # noqa: F401
from maglev_gym.env import ActionError


def _run(actions):
    env = gym.make("MaglevEMS-v0").unwrapped
    env.reset(seed=3)
    return [env.step(a) for a in actions]


def test_float_array_actions_equal_every_other_spelling():
    vals = [0.01, -0.5, 2.0, -3.0, 0.0]  # out of range ones are clipped to [-1, 1]
    ref = _run(vals)  # Python floats: the general path
    for conv in (lambda v: np.array([v], np.float32), lambda v: np.array([v]),
                 lambda v: np.array([v], np.float16)):
        got = _run([conv(v) for v in vals])
        for (o1, r1, t1, u1, i1), (o2, r2, t2, u2, i2) in zip(ref, got, strict=True):
            if conv(0.0).dtype == np.float64:
                assert np.array_equal(o1, o2) and r1 == r2
            assert (t1, u1) == (t2, u2) and i1.keys() == i2.keys()


@pytest.mark.parametrize("bad", [np.array([np.nan], np.float32), np.array([np.inf]),
                                 np.array([[0.1]], np.float32), np.array([0.1, 0.2])])
def test_fast_path_still_rejects_bad_actions(bad):
    env = gym.make("MaglevEMS-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ActionError):
        env.step(bad)


def test_healthy_info_arrays_are_fresh_each_step():
    env = gym.make("MaglevEMS-v0").unwrapped
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(1, np.float32))
    info["fault_onset"][:] = 1.0
    info["fault_active"][:] = True
    info["fault_label"][:] = 7
    _, _, _, _, nxt = env.step(np.zeros(1, np.float32))
    assert np.isinf(nxt["fault_onset"]).all() and not nxt["fault_active"].any()
    assert (nxt["fault_label"] == 0).all() and nxt["fault_type"] == ("none",) * 3


@pytest.mark.parametrize("scenario", ["nominal-rough", "stuck-flux", "intermittent-current"])
def test_one_call_step_equals_the_stage_by_stage_engine_path(scenario):
    """The env's step (one compiled call: step, observation, info block) against the engine's
    stages run one by one on a twin env (step, faults, observation, info block from the
    state): every observation, reward, flag and info entry identical, faults included."""
    from maglev_gym.functional import info_block
    from maglev_gym.info import STATE_ROWS, build_info

    env, twin = (gym.make("MaglevEMS-v0", scenario=scenario).unwrapped for _ in range(2))
    env.reset(seed=4)
    twin.reset(seed=4)
    eng = twin._engine
    rng = np.random.default_rng(1)
    steps = 0
    while steps < 1500:
        a = np.clip(60.0 * (env._obs[0, 0] - 0.015) + rng.normal(0, 0.1), -1, 1)
        o, r, te, tr, info = env.step(np.array([a]))
        eng.step(np.array([a]), np.ones(1, dtype=bool))
        block = info_block(eng.t, eng.X, eng.AUX, eng.P, np.empty((10, 1)))[:, 0]
        ref = build_info(block.tolist(), block[STATE_ROWS].copy(), eng.fault_active[0],
                         eng.fault_label[0], eng.fault_types(0), eng.fault_onset[0],
                         twin.sensor_names, twin.config.scenario)
        assert o.tobytes() == eng.observation()[0].tobytes()
        assert (r, te) == (float(eng.reward[0]), bool(eng.term[0] != 0))
        assert list(info) == list(ref) + (["termination_reason"] if te else [])
        for k, v in ref.items():
            assert type(info[k]) is type(v), k
            if isinstance(v, np.ndarray):
                assert v.dtype == info[k].dtype and v.tobytes() == info[k].tobytes(), k
            else:
                assert info[k] == v, k
        steps += 1
        if te or tr:
            env.reset()
            twin.reset()
    assert eng.any_faulty == (scenario != "nominal-rough")
