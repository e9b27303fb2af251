"""Issue 8, sections 4 (figures that mislead) and 5 (inputs): regression tests.

Each case of the issue is here, with further instances of its class.
"""

from __future__ import annotations

import json
import math
import re

import gymnasium as gym
import numpy as np
import pytest
from fake_records import FakeRecord, sample_times

from baselines.controllers import ClassicalController
from baselines.gains import GAIN_FIELDS, GAIN_RANGES, PAPER_GAINS, ClassicalGains, ControllerError
from maglev_gym.config import LOAD_RATIO_RANGE, OptionsError
from maglev_gym.env import ActionError, MaglevEMSEnv
from maglev_gym.evaluation import Diagnosis, as_diagnosis, rollout, rollout_stream
from maglev_gym.evaluation import metrics as m
from maglev_gym.faults import FaultError
from maglev_gym.params import ParameterError
from maglev_gym.scenarios import Scenario, ScenarioSampler, get_scenario
from maglev_gym.sensors import SensorError
from maglev_gym.vector_env import MaglevEMSVectorEnv

QUIET = {"gap_noise": 0.0, "flux_noise": 0.0, "current_noise": 0.0, "accel_noise": 0.0}


# ============================================================ section 4: figures
_t = sample_times
Rec = FakeRecord


def _rec(**kw) -> Rec:
    t = kw.pop("t", _t())
    base = dict(t=t, gap=0.015 + 1e-4 * np.sin(7 * t), zddot=0.1 * np.sin(3 * t),
                current=10.0 + 0.1 * np.cos(5 * t), voltage=np.full_like(t, 100.0))
    base.update(kw)
    return Rec(**base)


def _streamed(rec: Rec, transient=None) -> dict:
    meta = [{"G_o": rec.G_o, "I_eq": rec.I_eq, "u_o": rec.u_o,
             "gradient_start": rec.gradient_start, "fault_onset": rec.fault_onset,
             "fault_sensors": rec.fault_sensors,
             "fault_sensor_onsets": rec.fault_sensor_onsets}]
    diag = rec.alarm is not None or rec.isolated is not None or rec.isolated_mask is not None
    sm = m.StreamingMetrics(meta, diag, transient)
    n = rec.t.size
    for k in range(n):
        alarm = None if rec.alarm is None else rec.alarm[k:k + 1]
        iso = (np.full(1, -1) if rec.isolated is None else rec.isolated[k:k + 1]) if diag \
            else None
        mask = None if rec.isolated_mask is None else rec.isolated_mask[k:k + 1]
        sm.add(np.ones(1, dtype=bool), rec.t[k:k + 1], rec.gap[k:k + 1], rec.zddot[k:k + 1],
               rec.current[k:k + 1], rec.voltage[k:k + 1],
               alarm if alarm is not None else (np.zeros(1, bool) if diag else None),
               iso, mask)
    return sm.result(0, rec.terminated, rec.truncated)


def _both(rec: Rec, **kw) -> tuple[dict, dict]:
    return m.episode_metrics(rec, **kw), _streamed(rec, kw.get("transient"))


# ---------------------------------------------------------- detection delay
@pytest.mark.parametrize("raised_at", [0.2, 0.5, 0.999])
def test_alarm_latched_before_the_onset_is_a_false_alarm_not_a_zero_delay(raised_at):
    # the R_factor 1.1 + gap failure case: the FDI alarms before the onset and stays latched
    t = _t(2.0)
    alarm = t >= raised_at
    rec = _rec(t=t, alarm=alarm, isolated=np.where(alarm, 0, -1), fault_onset=1.0,
               fault_sensors=(0,))
    for res in _both(rec):
        assert math.isnan(res["detection_delay"])
        assert res["false_alarms"] >= 1
        assert res["isolation_correct"] is True


def test_alarm_that_drops_and_rises_after_the_onset_is_a_detection():
    t = _t(2.0)
    alarm = ((t >= 0.3) & (t < 0.6)) | (t >= 1.25)
    rec = _rec(t=t, alarm=alarm, isolated=np.full(t.size, -1), fault_onset=1.0,
               fault_sensors=(0,))
    for res in _both(rec):
        assert res["detection_delay"] == pytest.approx(0.25)
        assert res["false_alarms"] == 1


# ---------------------------------------------------------- isolation
def test_one_of_two_faulty_sensors_isolated_is_not_correct():
    # gap failure + current bias; a single-int diagnoser isolates the gap sensor
    t = _t(2.0)
    iso = np.where(t >= 1.1, 0, -1)
    rec = _rec(t=t, alarm=t >= 1.1, isolated=iso, fault_onset=1.0, fault_sensors=(0, 2))
    for res in _both(rec):
        assert res["isolation_correct"] is False
    # the other one alone: still not correct
    rec = _rec(t=t, alarm=t >= 1.1, isolated=np.where(t >= 1.1, 2, -1), fault_onset=1.0,
               fault_sensors=(0, 2))
    assert all(r["isolation_correct"] is False for r in _both(rec))


@pytest.mark.parametrize("last_row, expected", [
    ([True, False, True], True),
    ([True, False, False], False),
    ([False, False, True], False),
    ([True, True, True], False),
    ([False, False, False], False),
])
def test_isolated_mask_is_scored_as_a_set(last_row, expected):
    t = _t(1.5)
    mask = np.zeros((t.size, 3), dtype=bool)
    mask[-1] = last_row
    rec = _rec(t=t, alarm=t >= 1.1, isolated=np.full(t.size, 0), isolated_mask=mask,
               fault_onset=1.0, fault_sensors=(0, 2))
    for res in _both(rec):
        assert res["isolation_correct"] is expected


def test_fault_starting_after_the_episode_is_not_in_the_faulty_set():
    t = _t(2.0)
    iso = np.where(t >= 1.1, 0, -1)
    # the current fault would start at 3 s: only the gap is faulty within the episode
    rec = _rec(t=t, alarm=t >= 1.1, isolated=iso, fault_onset=1.0, fault_sensors=(0, 2),
               fault_sensor_onsets=(1.0, 3.0))
    assert all(r["isolation_correct"] is True for r in _both(rec))
    rec = _rec(t=t, alarm=t >= 1.1, isolated=iso, fault_onset=1.0, fault_sensors=(0, 2),
               fault_sensor_onsets=(1.0, 1.5))
    assert all(r["isolation_correct"] is False for r in _both(rec))


@pytest.mark.parametrize("iso_last, sensors, in_ep, expected", [
    (0, (0,), True, True), (1, (0,), True, False), (-1, (0,), True, False),
    (-1, (), False, True), (2, (), False, False), (-1, (0,), False, True),
])
def test_single_fault_results_unchanged(iso_last, sensors, in_ep, expected):
    iso = [-1, -1, iso_last]
    assert m.isolation_correct(iso, sensors, in_ep) is expected


def test_diagnosis_isolated_mask_field_and_as_diagnosis():
    d = Diagnosis(np.zeros(2, bool), np.full(2, -1), np.zeros(2, np.int64))
    assert d.isolated_mask is None
    d3 = as_diagnosis((np.zeros(2, bool), np.full(2, -1), np.zeros(2)), 2)
    assert d3.isolated_mask is None
    mask = np.array([[1, 0, 1], [0, 0, 0]], dtype=bool)
    d4 = as_diagnosis(Diagnosis(np.ones(2, bool), np.array([0, -1]), np.zeros(2), mask), 2)
    np.testing.assert_array_equal(d4.isolated_mask, mask)
    with pytest.raises(TypeError, match="isolated_mask"):
        as_diagnosis((np.ones(2, bool), np.zeros(2), np.zeros(2), np.zeros((3, 3), bool)), 2)


class _MaskDiagnoser:
    """Holds the voltage; isolates gap and current from ``t >= 0.02`` s."""

    def __init__(self, with_mask: bool) -> None:
        self.with_mask = with_mask

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.atleast_2d(observation)
        k = 0 if state is None or (episode_start is not None and np.all(episode_start)) \
            else state + 1
        return np.zeros((obs.shape[0], 1)), k

    def diagnosis(self, state):
        n = 1 if not hasattr(self, "_n") else self._n
        on = state * 1e-3 >= 0.02
        iso = np.full(n, 0 if on else -1)
        alarm = np.full(n, on)
        if not self.with_mask:
            return Diagnosis(alarm, iso, np.zeros(n, np.int64))
        mask = np.zeros((n, 3), dtype=bool)
        mask[:, [0, 2]] = on
        return Diagnosis(alarm, iso, np.zeros(n, np.int64), mask)


@pytest.mark.parametrize("with_mask", [False, True])
def test_rollout_records_the_mask_and_scores_two_sensor_faults(with_mask):
    sc = Scenario("two-sensors", 1, "gap and current faults", {"mode": "none"},
                  ({"type": "bias", "sensor": "gap", "onset": 0.01},
                   {"type": "bias", "sensor": "current", "onset": 0.01}), duration=0.04)
    pol = _MaskDiagnoser(with_mask)
    rec = rollout(pol, sc, seed=0, env_kwargs={"sensors": QUIET})
    assert (rec.isolated_mask is not None) is with_mask
    assert rec.fault_sensors == (0, 2) and rec.fault_sensor_onsets == (0.01, 0.01)
    assert rec.metrics()["isolation_correct"] is with_mask
    pol._n = 2
    sums, _ = rollout_stream(pol, sc, [0, 1], env_kwargs={"sensors": QUIET})
    assert [s.metrics["isolation_correct"] for s in sums] == [with_mask, with_mask]


# ---------------------------------------------------------- transient
@pytest.mark.parametrize("transient", [5.001, 10.0, 1e6])
def test_transient_longer_than_the_episode_is_rejected(transient):
    rec = _rec()
    with pytest.raises(m.MetricsError, match=r"transient.*longer than the episode.*5"):
        m.episode_metrics(rec, transient=transient)
    with pytest.raises(m.MetricsError, match=r"transient.*longer than the episode"):
        _streamed(rec, transient)


def test_transient_within_the_episode_and_the_lenient_cases():
    rec = _rec()
    a, b = _both(rec, transient=5.0)
    assert math.isfinite(a["zddot_rms"]) and a["zddot_rms"] == pytest.approx(b["zddot_rms"])
    # an episode ended by termination may end before the window: NaN, no error
    early = _rec(t=_t(0.3), truncated=False, terminated=True)
    for res in _both(early, transient=0.5):
        assert math.isnan(res["zddot_rms"])
    # the default transient on a short episode: NaN, no error (as before)
    short = _rec(t=_t(0.2))
    for res in _both(short):
        assert math.isnan(res["zddot_rms"])
    # values unchanged by the check
    assert m.episode_metrics(rec) == m.episode_metrics(rec, transient=m.TRANSIENT)


def test_cli_rejects_a_transient_longer_than_the_episode(capsys, tmp_path):
    from maglev_gym.evaluation.evaluate import main

    with pytest.raises(SystemExit):
        main(["--scenario", "nominal-rough", "--policy", "paper", "--seeds", "1",
              "--transient", "10"])
    err = capsys.readouterr().err
    assert "--transient 10" in err and "5 s" in err
    path = tmp_path / "short.json"
    sc = get_scenario("nominal-rough").replace(name="short", duration=0.2)
    path.write_text(sc.to_json())
    with pytest.raises(SystemExit):
        main(["--scenario", str(path), "--policy", "paper", "--seeds", "1",
              "--transient", "0.3"])
    assert "0.2 s" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--split", "test", "--episodes", "1", "--policy", "paper", "--transient", "6"])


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


# ============================================================ section 5: inputs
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


def test_rfactor_gap_failure_run_never_scores_a_latched_alarm_as_a_detection():
    """End to end (R_factor 1.1 + gap failure): whatever the FDI does, a delay is only
    ever measured from an alarm that rises at or after the onset."""
    from maglev_gym.evaluation.registry import make_policy
    from maglev_gym.evaluation.rollout import rollout_vector

    sc = get_scenario("paper-gap-failure-rough")
    sc = sc.replace(name="rf-gap", params={"R_factor": 1.1}, duration=1.6)
    recs = rollout_vector(make_policy("paper-ftc"), sc, [0, 1, 2, 3])
    for rec in recs:
        res = rec.metrics()
        a = rec.alarm
        rising = a & ~np.concatenate(([False], a[:-1]))
        after = np.flatnonzero(rising & (rec.t >= rec.fault_onset))
        if after.size:
            assert res["detection_delay"] == pytest.approx(rec.t[after[0]] - rec.fault_onset)
        else:
            assert math.isnan(res["detection_delay"])
        assert res["false_alarms"] == int(np.count_nonzero(rising & (rec.t < rec.fault_onset)))
        if a[rec.t < rec.fault_onset].any() and a[rec.t >= rec.fault_onset].all():
            assert math.isnan(res["detection_delay"]) and res["false_alarms"] >= 1
