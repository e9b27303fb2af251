"""Inputs: non-physical gains, labels of what runs, failed resets, the sampler, implausible
parameters, non-real actions, typed errors and seeds."""

from __future__ import annotations

import json
import re

import gymnasium as gym
import numpy as np
import pytest

from baselines.controllers import ClassicalController
from baselines.gains import GAIN_FIELDS, GAIN_RANGES, PAPER_GAINS, ClassicalGains, ControllerError
from maglev_gym.config import LOAD_RATIO_RANGE, OptionsError
from maglev_gym.env import ActionError, MaglevEMSEnv
from maglev_gym.faults import FaultError
from maglev_gym.params import ParameterError
from maglev_gym.scenarios import ScenarioSampler, get_scenario
from maglev_gym.sensors import SensorError
from maglev_gym.vector_env import MaglevEMSVectorEnv

QUIET = {"gap_noise": 0.0, "flux_noise": 0.0, "current_noise": 0.0, "accel_noise": 0.0}


# ---------------------------------------------------------- gains
@pytest.mark.parametrize("name", GAIN_FIELDS)
@pytest.mark.parametrize("factor", [1e300, 1e-300, 1e6, 1e-6])
def test_non_physical_gains_are_rejected(name, factor):
    d = PAPER_GAINS.to_dict()
    d[name] = d[name] * factor
    lo, hi = GAIN_RANGES[name]
    if lo <= d[name] <= hi:
        pytest.skip("inside the range")
    allowed = re.escape(f"[{lo:g}, {hi:g}]")
    with pytest.raises(ControllerError, match=rf"{name} = .*allowed {allowed}"):
        ClassicalGains(**d)
    with pytest.raises(ControllerError, match=name):
        ClassicalGains.from_json(json.dumps({"gains": d}))


def test_gain_ranges_contain_the_tuner_bounds_and_the_published_gains():
    from baselines.tuning.controller_problem import CONTROLLER_BOUNDS

    for name in GAIN_FIELDS:
        lo, hi = GAIN_RANGES[name]
        blo, bhi = CONTROLLER_BOUNDS[name]
        assert lo < blo < bhi < hi
        assert lo < getattr(PAPER_GAINS, name) < hi
        ClassicalGains(**{**PAPER_GAINS.to_dict(), name: lo})  # edges are allowed
        ClassicalGains(**{**PAPER_GAINS.to_dict(), name: hi})


# ---------------------------------------------------------- labels
@pytest.mark.parametrize("options, label", [
    ({"scenario": "bias-gap"}, "bias-gap"),
    ({"scenario": "bias-gap", "faults": []}, "bias-gap+options"),
    ({"scenario": "bias-gap", "track": "none"}, "bias-gap+options"),
    ({"scenario": "bias-gap", "params": {"payload": 100.0}}, "bias-gap+options"),
    ({"scenario": "bias-gap", "initial_state": {"gap": 0.016}}, "bias-gap+options"),
    ({"scenario": "nominal-rough", "sensors": QUIET}, "nominal-rough+options"),
    ({"faults": [{"type": "bias", "sensor": "gap", "onset": 1.0}]}, "custom"),
    ({}, ""),
    (None, ""),
])
def test_labels_describe_what_runs(options, label):
    env = MaglevEMSEnv()
    _, info = env.reset(seed=0, options=options)
    assert info["scenario"] == label
    venv = MaglevEMSVectorEnv(2)
    _, vinfo = venv.reset(seed=0, options=options)
    assert list(vinfo["scenario"]) == [label, label]
    if options and "faults" in options and not options["faults"]:
        assert not info["fault_active"].any() and np.all(np.isinf(info["fault_onset"]))


def test_constructor_overrides_relabel_a_scenario():
    env = MaglevEMSEnv(scenario="bias-gap", faults=[])
    _, info = env.reset(seed=0)
    assert info["scenario"] == "bias-gap+options"
    _, info = env.reset(seed=0, options={"track": "none"})
    assert info["scenario"] == "bias-gap+options"
    assert MaglevEMSEnv(track="none").reset(seed=0)[1]["scenario"] == ""
    venv = MaglevEMSVectorEnv(2, scenario=["bias-gap", "nominal-rough"], faults=[])
    assert list(venv.reset(seed=0)[1]["scenario"]) == ["bias-gap+options",
                                                        "nominal-rough+options"]
    _, info = venv.reset(seed=0, options={"per_env": [{"scenario": "drift-flux"},
                                                      {"scenario": "drift-flux",
                                                       "faults": []}]})
    assert list(info["scenario"]) == ["drift-flux", "drift-flux+options"]


# ---------------------------------------------------------- failed resets
BAD_OPTIONS = [
    {"faults": [{"type": "bias", "sensor": "nope"}]},
    {"faults": [{"type": "warp", "sensor": "gap"}]},
    {"scenario": "no-such-scenario"},
    {"params": {"G_o": 0.5}},
    {"sensors": "noiseless"},
    {"initial_state": {"gap": -1.0}},
    {"unknown": 1},
]


@pytest.mark.parametrize("bad", BAD_OPTIONS)
def test_failed_reset_leaves_the_single_env_unusable(bad):
    env = MaglevEMSEnv()
    env.reset(seed=0, options={"scenario": "bias-gap"})
    env.step([0.0])
    with pytest.raises(ValueError):
        env.reset(seed=1, options=bad)
    with pytest.raises(gym.error.ResetNeeded):
        env.step([0.0])
    assert env.config.scenario == "bias-gap"  # the config was not changed
    _, info = env.reset(seed=0, options={"scenario": "nominal-rough"})
    assert info["scenario"] == "nominal-rough"
    env.step([0.0])


@pytest.mark.parametrize("bad", BAD_OPTIONS)
def test_failed_reset_leaves_the_vector_env_unusable(bad):
    venv = MaglevEMSVectorEnv(3)
    venv.reset(seed=0, options={"scenario": "bias-gap"})
    venv.step(np.zeros((3, 1)))
    before = list(venv.configs)
    with pytest.raises(ValueError):
        venv.reset(seed=1, options={"per_env": [{"scenario": "drift-gap"}, {}, bad]})
    with pytest.raises(gym.error.ResetNeeded):
        venv.step(np.zeros((3, 1)))
    assert all(a is b for a, b in zip(venv.configs, before, strict=True))
    with pytest.raises(ValueError):
        venv.reset(seed=1, options=bad)
    with pytest.raises(gym.error.ResetNeeded):
        venv.step(np.zeros((3, 1)))
    _, info = venv.reset(seed=0)
    assert list(info["scenario"]) == ["", "", ""]
    _, _, _, _, info = venv.step(np.zeros((3, 1)))
    assert not np.asarray(info["fault_active"]).any()


def test_failed_seed_leaves_the_envs_unusable():
    env = MaglevEMSEnv()
    env.reset(seed=0)
    with pytest.raises(OptionsError):
        env.reset(seed=True)
    with pytest.raises(gym.error.ResetNeeded):
        env.step([0.0])
    venv = MaglevEMSVectorEnv(2)
    venv.reset(seed=0)
    with pytest.raises(OptionsError):
        venv.reset(seed=[0, True])
    with pytest.raises(gym.error.ResetNeeded):
        venv.step(np.zeros((2, 1)))


# ---------------------------------------------------------- sampler
def _sampler():
    return ScenarioSampler("val", fault_prob=0.7, duration=0.02)


@pytest.mark.parametrize("shared", [True, False])
def test_vector_sub_env_reproduces_single_env_with_the_sampler(shared):
    n, seed = 3, 11
    venv = MaglevEMSVectorEnv(n, scenario_sampler=_sampler(), max_episode_steps=None,
                              sensors=QUIET)
    one = _sampler()
    singles = [MaglevEMSEnv(scenario_sampler=one if shared else _sampler(), sensors=QUIET)
               for _ in range(n)]
    vobs, vinfo = venv.reset(seed=seed)
    outs = [e.reset(seed=seed + i) for i, e in enumerate(singles)]
    np.testing.assert_array_equal(vobs, np.stack([o for o, _ in outs]))
    assert list(vinfo["scenario"]) == [i["scenario"] for _, i in outs]
    assert len(set(vinfo["scenario"])) == n
    done = np.zeros(n, dtype=bool)
    for _ in range(60):
        vobs, _, vte, vtr, vinfo = venv.step(np.zeros((n, 1)))
        for i, e in enumerate(singles):
            if done[i]:
                o, info = e.reset()
                te = tr = False
            else:
                o, _, te, tr, info = e.step([0.0])
            np.testing.assert_array_equal(vobs[i], o)
            assert vinfo["scenario"][i] == info["scenario"]
            done[i] = te or tr


def test_sampler_names_from_its_own_generator_are_unchanged():
    names = [s.name for s in ScenarioSampler("train").samples(3)]
    assert names == ["sampled-train-000000", "sampled-train-000001", "sampled-train-000002"]
    s = ScenarioSampler("train")
    a = s(np.random.default_rng(5))
    s(np.random.default_rng(6))
    b = s(np.random.default_rng(5))
    assert a == b and a.name.startswith("sampled-train-")
    assert s.count == 3


IMPLAUSIBLE = [
    ({"G_o": 0.5}, "G_o"),
    ({"G_o": 0.0005}, "G_o"),
    ({"G_o": 0.03}, "G_o"),
    ({"G_o": 0.001}, "G_o"),
    ({"mass": 1e-9}, "mass"),
    ({"mass": 1e9}, "mass"),
    ({"payload": -999.999}, "payload"),
    ({"payload": -995.0}, "payload"),
    ({"f_ext": 9800.0}, "f_ext"),
    ({"R_factor": 1e9}, "R_factor"),
    ({"R_factor": 50.0}, "R_factor"),
    ({"R": 1e4, "u_max": 1000.0}, "R = 10000"),
    ({"u_max": 50.0}, "u_max"),
    ({"u_min": 150.0}, "u_min"),
    ({"B_sat": 0.5}, "B_sat"),
    ({"B_sat": 1.0}, "B_sat"),
    ({"I_o": 500.0}, "current sensor"),
    ({"B_o": 5.0, "F_o": None}, "flux sensor"),
]


@pytest.mark.parametrize("params, word", IMPLAUSIBLE)
def test_impossible_parameters_are_rejected_with_the_range(params, word):
    with pytest.raises(ParameterError, match=word) as err:
        MaglevEMSEnv(params=params)
    assert any(c in str(err.value) for c in ("(", "[")), "the range is stated"
    with pytest.raises(ParameterError, match=word):
        MaglevEMSVectorEnv(2, params=params)
    env = MaglevEMSEnv()
    with pytest.raises(ParameterError, match=word):
        env.reset(seed=0, options={"params": params})
    with pytest.raises(ParameterError, match=word):
        env.reset(seed=0, options={"scenario": get_scenario("bias-gap").replace(params=params)})
    venv = MaglevEMSVectorEnv(2)
    with pytest.raises(ParameterError, match=word):
        venv.reset(seed=0, options={"per_env": [{}, {"params": params}]})


@pytest.mark.parametrize("params", [
    {}, {"payload": 200.0}, {"payload": 250.0}, {"R_factor": 1.2}, {"B_sat": 1.3},
    {"B_sat": 1.2, "R_factor": 1.2}, {"u_max": 250.0}, {"mass": 1200.0}, {"f_ext": 20.0},
    {"G_o": 0.012}, {"G_o": 0.02},
])
def test_plausible_parameters_are_accepted(params):
    env = MaglevEMSEnv(params=params)
    env.reset(seed=0)
    env.reset(seed=0, options={"params": params})
    MaglevEMSVectorEnv(2, params=params).reset(seed=0)


def test_load_ratio_range_is_stated():
    lo, hi = LOAD_RATIO_RANGE
    assert 0 < lo < 1 < hi


def test_every_catalogue_scenario_is_plausible():
    from maglev_gym.scenarios import list_scenarios

    env = MaglevEMSEnv()
    for name in list_scenarios():
        env.reset(seed=0, options={"scenario": name})


# ---------------------------------------------------------- actions
NON_REAL_ACTIONS = [
    "0.5", ["1e9"], ("0.5",), 0.5 + 2j, [0.5 + 0j], {"a": 1}, object(), None, b"0.5",
    True, [True], np.bool_(False), np.array([True]), np.array(["0.5"]),
    np.array([0.5], dtype=complex), np.array([0.5], dtype=object), [None], [[0.5], "a"],
]


@pytest.mark.parametrize("action", NON_REAL_ACTIONS, ids=repr)
def test_non_real_actions_are_action_errors_in_the_single_env(action):
    env = MaglevEMSEnv()
    env.reset(seed=0)
    with pytest.raises(ActionError):
        env.step(action)
    env.step([0.0])  # still usable


@pytest.mark.parametrize("dtype", [complex, object, str, np.bytes_, bool, np.complex64])
def test_non_real_action_arrays_are_action_errors_in_the_vector_env(dtype):
    venv = MaglevEMSVectorEnv(2)
    venv.reset(seed=0)
    bad = np.zeros((2, 1)).astype(dtype)
    with pytest.raises(ActionError, match="dtype"):
        venv.step(bad)
    with pytest.raises(ActionError):
        venv.step([["0.1"], ["0.2"]])
    with pytest.raises(ActionError):
        venv.step([[{}], [{}]])
    venv.step(np.zeros((2, 1)))


REAL_DTYPES = [np.float16, np.float32, np.float64, np.longdouble, np.int8, np.int16,
               np.int32, np.int64, np.uint8, np.uint64]


@pytest.mark.parametrize("dtype", REAL_DTYPES)
def test_real_actions_of_any_dtype_are_converted(dtype):
    value = np.array([0.25 if np.dtype(dtype).kind == "f" else 1]).astype(dtype)
    ref = float(value[0])
    a, b = MaglevEMSEnv(), MaglevEMSEnv()
    a.reset(seed=3)
    b.reset(seed=3)
    for act in (value, value[0]):
        oa, ra, *_ = a.step(act)
        ob, rb, *_ = b.step(np.array([ref]))
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
    va, vb = MaglevEMSVectorEnv(2), MaglevEMSVectorEnv(2)
    va.reset(seed=3)
    vb.reset(seed=3)
    oa = va.step(np.repeat(value, 2).reshape(2, 1))[0]
    ob = vb.step(np.full((2, 1), ref))[0]
    np.testing.assert_array_equal(oa, ob)


def test_python_scalars_and_lists_are_accepted():
    env = MaglevEMSEnv()
    env.reset(seed=0)
    for act in (0.5, 0, [0.5], (0.25,), np.float32(0.1), [np.float16(0.2)]):
        env.step(act)


def test_env_checkers_still_pass():
    from gymnasium.utils.env_checker import check_env

    check_env(MaglevEMSEnv(), skip_render_check=True)
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3.check_env(MaglevEMSEnv(), warn=False)


# ---------------------------------------------------------- typed errors
@pytest.mark.parametrize("sensors", ["noiseless", 5, ["gap_noise"], ("a", 1)])
def test_sensors_not_a_mapping_is_a_sensor_error_with_the_keys(sensors):
    with pytest.raises(SensorError, match="gap_noise"):
        MaglevEMSEnv(sensors=sensors)
    with pytest.raises(SensorError, match="gap_noise"):
        MaglevEMSVectorEnv(2, sensors=sensors)
    env = MaglevEMSEnv()
    with pytest.raises(SensorError, match="gap_noise"):
        env.reset(seed=0, options={"sensors": sensors})


@pytest.mark.parametrize("params", ["paper", 5, ["mass"]])
def test_params_not_a_mapping_is_a_parameter_error(params):
    with pytest.raises(ParameterError, match="params must be"):
        MaglevEMSEnv(params=params)
    env = MaglevEMSEnv()
    with pytest.raises(ParameterError, match="params must be"):
        env.reset(seed=0, options={"params": params})


def test_b_sat_below_the_needed_flux_is_a_parameter_error():
    with pytest.raises(ParameterError, match=r"B_sat = 0.5 T must be > 1 T"):
        MaglevEMSEnv(params={"B_sat": 0.5})


@pytest.mark.parametrize("n, starts", [(2, np.ones(3, bool)), (2, np.ones(1, bool)),
                                       (3, [True, False]), (1, np.ones(2, bool)),
                                       (2, np.array(["a", "b"]))])
def test_episode_start_of_the_wrong_length_is_a_controller_error(n, starts):
    c = ClassicalController()
    obs = np.tile([0.015, 1.0, 10.0], (n, 1))
    with pytest.raises(ControllerError, match=rf"episode_start must be None or {n} "):
        c.predict(obs, episode_start=starts)
    _, state = c.predict(obs, episode_start=np.ones(n, bool))
    with pytest.raises(ControllerError, match="episode_start"):
        c.predict(obs, state=state, episode_start=starts)
    c.predict(obs, state=state, episode_start=np.zeros(n))  # numbers 0/1 still fine


# ---------------------------------------------------------- seeds
INT_SEEDS = [3, np.int64(3), np.int32(3), np.uint8(3), np.int16(3), np.uint64(3)]
BAD_SEEDS = [True, False, np.bool_(True), 3.0, "3", -1, np.int64(-2), [3], 1 + 0j]


@pytest.mark.parametrize("seed", INT_SEEDS, ids=repr)
def test_integer_seeds_of_any_type_are_accepted(seed):
    ref_obs, _ = MaglevEMSEnv().reset(seed=3)
    obs, _ = MaglevEMSEnv().reset(seed=seed)
    np.testing.assert_array_equal(obs, ref_obs)
    vref, _ = MaglevEMSVectorEnv(2).reset(seed=3)
    vobs, _ = MaglevEMSVectorEnv(2).reset(seed=seed)
    np.testing.assert_array_equal(vobs, vref)
    vobs, _ = MaglevEMSVectorEnv(2).reset(seed=[seed, 4])
    np.testing.assert_array_equal(vobs, vref)


@pytest.mark.parametrize("seed", BAD_SEEDS, ids=repr)
def test_bool_and_non_integer_seeds_are_rejected(seed):
    with pytest.raises(OptionsError, match="seed"):
        MaglevEMSEnv().reset(seed=seed)
    with pytest.raises(OptionsError, match="seed"):
        MaglevEMSVectorEnv(1).reset(seed=seed if not isinstance(seed, list) else [True])
    with pytest.raises(OptionsError, match="seed"):
        MaglevEMSVectorEnv(2).reset(seed=[0, seed] if not isinstance(seed, list) else [0])


def test_faults_error_is_still_typed():
    with pytest.raises(FaultError):
        MaglevEMSEnv().reset(seed=0, options={"faults": [{"type": "warp", "sensor": "gap"}]})
