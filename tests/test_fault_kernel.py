"""The compiled fault path of the batch engine against the fault objects."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest
from gymnasium.utils import seeding

from maglev_gym.env import MaglevEMSEnv
from maglev_gym.faults import (
    FAULT_REGISTRY,
    FAULT_TYPE_IDS,
    Fault,
    FaultError,
    FaultSet,
    register_fault,
    unregister_fault,
)
from maglev_gym.rng import seed_state
from maglev_gym.scenarios import list_scenarios
from maglev_gym.vector_env import MaglevEMSVectorEnv

SPECS = [
    {"type": "coloured_zero", "sensor": "gap", "onset": 0.01, "magnitude": 1e-3},
    {"type": "noise", "sensor": "gap", "onset": 0.02, "magnitude": 5e-4},
    {"type": "intermittent", "sensor": "flux", "onset": 0.0, "duration": 0.05},
    {"type": "stuck", "sensor": "current", "onset": 0.015},
    {"type": "drift", "sensor": "current", "onset": 0.03, "magnitude": 2.0},
]


def test_engine_faults_equal_faultset_objects_applied_to_the_same_readings():
    """Noise-free plant held at equilibrium: the healthy readings are known exactly,
    so the env's faulty observation must equal the FaultSet's output on them."""
    env = MaglevEMSEnv(track="none", faults=SPECS,
                       sensors={"gap_noise": 0, "flux_noise": 0, "current_noise": 0})
    obs0, _ = env.reset(seed=5)
    # The same fault generator the engine derived: replay the env's generator draws.
    rng = np.random.default_rng(5)  # unused by the compiled types once reset
    env_rng = seeding.np_random(5)[0]
    seed_state(env_rng)  # the noise stream's seed is drawn first, then the faults'
    fs = FaultSet.from_specs(SPECS, ("gap", "flux", "current"))
    fs.reset(env_rng)
    healthy = np.array([0.015, 1.0, 10.0])
    expected = [fs.apply(0.0, healthy, rng)]
    got = [obs0]
    for k in range(1, 80):
        obs, *_ , info = env.step(np.zeros(1))
        got.append(obs)
        expected.append(fs.apply(k * 1e-3, healthy, rng))
        np.testing.assert_array_equal(info["fault_label"], fs.labels(k * 1e-3))
    np.testing.assert_allclose(np.array(got), np.clip(np.array(expected), -100, 100),
                               rtol=0, atol=1e-12)


def test_vector_env_with_faults_matches_single_envs():
    names = [n for n in list_scenarios() if not n.startswith("nominal")][:6]
    venv = MaglevEMSVectorEnv(len(names), scenario=names)
    singles = [MaglevEMSEnv(scenario=n) for n in names]
    vobs, _ = venv.reset(seed=3)
    for i, e in enumerate(singles):
        o, _ = e.reset(seed=3 + i)
        np.testing.assert_array_equal(vobs[i], o)
    for _ in range(1200):
        vobs, _, vterm, _, vinfo = venv.step(np.zeros((len(names), 1)))
        for i, e in enumerate(singles):
            if e._done:
                continue
            o, _, te, _, info = e.step(np.zeros(1))
            np.testing.assert_array_equal(vobs[i], o)
            np.testing.assert_array_equal(vinfo["fault_label"][i], info["fault_label"])
            assert vterm[i] == te


def test_unregister_fault_removes_a_user_type_and_refuses_the_rest():
    from maglev_gym.faults import fault_type_name

    @register_fault
    @dataclass(kw_only=True)
    class Blink(Fault):
        type_name: ClassVar[str] = "blink"

        def apply(self, t, value, rng):
            return value

    code = FAULT_TYPE_IDS["blink"]
    assert fault_type_name(code) == "blink"
    with pytest.raises(FaultError, match="built in"):
        unregister_fault("bias")
    with pytest.raises(FaultError, match="not registered"):
        unregister_fault("no_such_fault")
    unregister_fault("blink")
    assert "blink" not in FAULT_REGISTRY and "blink" not in FAULT_TYPE_IDS
    with pytest.raises(FaultError, match="unknown fault type id"):
        fault_type_name(code)
    assert FAULT_REGISTRY["bias"] and fault_type_name(FAULT_TYPE_IDS["bias"]) == "bias"


def test_user_registered_fault_type_runs_through_python_fallback(user_fault_type):
    env = MaglevEMSEnv(track="none", sensors={"flux_noise": 0.0},
                       faults=[{"type": user_fault_type, "sensor": "flux", "magnitude": 0.1,
                                "onset": 0.0}])
    obs, info = env.reset(seed=0)
    assert obs[1] == 1.0 - 0.1
    assert info["fault_type"][1] == user_fault_type and info["fault_active"][1]
    obs, *_ = env.step(np.zeros(1))
    assert obs[1] == pytest.approx(1.0 - 0.1, abs=1e-9)
