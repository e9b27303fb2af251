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
