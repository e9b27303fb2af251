"""Tests of maglev_gym.scenarios: catalogue, Scenario data, sampler splits."""

from __future__ import annotations

import json

import numpy as np
import pytest

import maglev_gym.scenarios as scenarios_mod
from maglev_gym.faults import DEFAULT_MAGNITUDES, FAULT_TYPES, FaultSet, make_fault
from maglev_gym.params import EMSParams
from maglev_gym.scenarios import (
    CATALOGUE,
    FAULT_SENSORS,
    OOD_RANGES,
    SPLIT_ONSET_RANGES,
    SPLIT_SCALE_RANGES,
    SPLIT_SEEDS,
    SPLITS,
    Scenario,
    ScenarioError,
    ScenarioSampler,
    fault_severity,
    fixed_split,
    get_scenario,
    list_scenarios,
)
from maglev_gym.sensors import SensorSpec
from maglev_gym.track import TrackSpec

NAMED = ("nominal-gradient", "nominal-rough", "paper-gap-failure-gradient",
         "paper-gap-failure-rough")
SINGLE = tuple(f"{t}-{s}" for t in FAULT_TYPES for s in ("gap", "flux", "current"))


# -------------------------------------------------------------------- catalogue
def test_catalogue_has_exactly_the_named_and_single_fault_scenarios():
    assert len(SINGLE) == 24
    assert set(CATALOGUE) == set(NAMED) | set(SINGLE)
    assert list_scenarios() == list(CATALOGUE)
    assert list_scenarios()[:4] == list(NAMED)
    assert all(s.version == 1 and s.name == n for n, s in CATALOGUE.items())


def test_catalogue_is_documented_in_module_docstring():
    doc = scenarios_mod.__doc__
    for name in NAMED:
        assert f"``{name}``" in doc
    for ftype in FAULT_TYPES:
        assert f"``{ftype}``" in doc


def test_named_scenarios_content():
    assert get_scenario("nominal-gradient").track == TrackSpec(mode="deterministic").to_dict()
    assert get_scenario("nominal-gradient").track["start_time"] == 0.5
    assert get_scenario("nominal-rough").track["mode"] == "stochastic"
    assert get_scenario("nominal-gradient").faults == ()
    for name, mode in (("paper-gap-failure-gradient", "deterministic"),
                       ("paper-gap-failure-rough", "stochastic")):
        sc = get_scenario(name)
        assert sc.track["mode"] == mode
        (f,) = sc.faults
        assert (f["type"], f["sensor"], f["onset"], f["duration"]) == (
            "coloured_zero", "gap", 1.0, None)
        assert f["level"] == 0.0 and f["magnitude"] == pytest.approx(1e-3)


@pytest.mark.parametrize("name", SINGLE)
def test_single_fault_scenarios(name):
    ftype, sensor = name.split("-")
    sc = get_scenario(name)
    assert sc.track["mode"] == "both"
    (f,) = sc.faults
    assert (f["type"], f["sensor"], f["onset"], f["duration"]) == (ftype, sensor, 1.0, None)
    assert f["magnitude"] == DEFAULT_MAGNITUDES[ftype][sensor]
    assert sc.duration == 5.0


@pytest.mark.parametrize("name", list(CATALOGUE))
def test_every_scenario_round_trips_and_builds(name):
    sc = CATALOGUE[name]
    back = Scenario.from_json(sc.to_json())
    assert back == sc
    assert Scenario.from_dict(json.loads(json.dumps(sc.to_dict()))) == sc
    opts = sc.to_options()
    assert set(opts) == {"track", "faults", "params", "sensors", "initial_state"}
    TrackSpec.from_dict(opts["track"])
    EMSParams.from_dict(opts["params"])
    fs = FaultSet.from_specs(opts["faults"], SensorSpec.from_dict(opts["sensors"]).names)
    assert len(fs) == len(sc.faults)
    opts["track"]["mode"] = "none"  # options are copies
    assert sc.track["mode"] != "none"


def test_get_scenario_returns_an_independent_copy():
    sc = get_scenario("bias-gap")
    assert sc == CATALOGUE["bias-gap"]
    sc.faults[0]["magnitude"] = 1.0
    sc.track["mode"] = "none"
    assert CATALOGUE["bias-gap"].faults[0]["magnitude"] == 2e-3
    assert get_scenario("bias-gap").track["mode"] == "both"


def test_get_scenario_unknown_name():
    with pytest.raises(ScenarioError, match=r"'bias-gapp'; did you mean.*'bias-gap'"):
        get_scenario("bias-gapp")
    with pytest.raises(ScenarioError, match=r"did you mean.*available: .*coloured_zero-current"):
        get_scenario("no-such")  # close names and the whole catalogue, not a lone guess
    with pytest.raises(ScenarioError, match=r"unknown scenario 'zzz'; available: .*nominal-rough"):
        get_scenario("zzz")


# ------------------------------------------------------------------- Scenario
def _valid(**changes):
    base = dict(name="x", version=1, description="d", track={"mode": "none"}, faults=())
    return Scenario(**{**base, **changes})


def test_scenario_with_overrides_round_trips():
    sc = _valid(params={"payload": 200.0}, sensors={"accelerometer": True, "gap_noise": 0.0,
                                                     "gap_range": (-0.01, 0.05)},
                faults=({"type": "bias", "sensor": "accel", "onset": 0.3},),
                initial_state={"gap": 0.012, "velocity": 0.0}, duration=2.0)
    assert sc.faults[0]["magnitude"] == DEFAULT_MAGNITUDES["bias"]["accel"]  # resolved
    assert Scenario.from_json(sc.to_json()) == sc
    assert sc.replace(name="y").name == "y"
    opts = sc.to_options()
    assert opts["initial_state"] == {"gap": 0.012, "velocity": 0.0}
    assert opts["params"] == {"payload": 200.0}


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"name": ""}, r"non-empty string"),
        ({"version": 0}, r"version = 0 must be an integer >= 1"),
        ({"track": {"mode": "bumpy"}}, r"track: track mode 'bumpy' unknown"),
        ({"faults": ({"type": "spike", "sensor": "gap"},)}, r"faults: .*unknown fault type"),
        ({"faults": ({"type": "bias", "sensor": "accel"},)}, r"'accel', which is not observed"),
        ({"params": {"mass": -1.0}}, r"params: .*mass = -1\.0 must be > 0"),
        ({"params": {"weight": 1.0}}, r"params: unknown EMSParams field"),
        ({"sensors": {"gap_noise": -1.0}}, r"sensors: .*gap_noise"),
        ({"initial_state": {"height": 0.01}}, r"unknown initial_state key\(s\) \['height'\]"),
        ({"initial_state": {"gap": -0.01}}, r"initial_state\['gap'\] = -0\.01 must be > 0"),
        ({"initial_state": {"current": float("nan")}}, r"initial_state\['current'\] = nan"),
        ({"duration": 0.0}, r"duration = 0\.0 must be"),
    ],
)
def test_invalid_scenarios_raise(changes, match):
    with pytest.raises(ScenarioError, match=match):
        _valid(**changes)


def test_from_dict_rejects_unknown_and_missing_keys():
    d = get_scenario("bias-gap").to_dict()
    with pytest.raises(ScenarioError, match=r"unknown scenario key\(s\) \['seed'\]; allowed"):
        Scenario.from_dict({**d, "seed": 3})
    del d["track"]
    with pytest.raises(ScenarioError, match=r"lacks key\(s\) \['track'\]"):
        Scenario.from_dict(d)
    with pytest.raises(ScenarioError, match="JSON is invalid"):
        Scenario.from_json("{not json")


# --------------------------------------------------------------------- sampler
def _in_ranges(x, ranges):
    return any(lo <= x < hi for lo, hi in ranges)


def test_sampler_is_deterministic_and_seeded_per_split():
    a = ScenarioSampler("train", seed=4).samples(30)
    b = ScenarioSampler("train", seed=4).samples(30)
    assert a == b
    assert ScenarioSampler("train", seed=5).samples(30) != a
    assert ScenarioSampler("val", seed=4).samples(30) != a
    assert fixed_split("test", 20) == fixed_split("test", 20)
    assert fixed_split("test", 40)[:20] == fixed_split("test", 20)
    assert [s.name for s in a[:2]] == ["sampled-train-000000", "sampled-train-000001"]
    assert SPLIT_SEEDS == {"train": 1001, "val": 2002, "test": 3003, "ood": 4004}


def test_sampler_with_external_rng_and_as_callable():
    s1, s2 = ScenarioSampler("train"), ScenarioSampler("train")
    r1, r2 = np.random.default_rng(3), np.random.default_rng(3)
    assert [s1(r1) for _ in range(5)] == [s2.sample(r2) for _ in range(5)]


@pytest.mark.parametrize("split", SPLITS)
def test_draw_is_the_content_sample_validates(split):
    sampler = ScenarioSampler(split, fault_prob=0.9)
    r1, r2 = np.random.default_rng(7), np.random.default_rng(7)
    for _ in range(60):
        sc = sampler.sample(r1)
        fields = sampler.draw(r2)
        assert Scenario(sc.name, 1, **fields) == sc
    assert r1.bit_generator.state == r2.bit_generator.state  # the same draws
    # plain data, validated where it becomes a scenario
    with pytest.raises(ScenarioError, match="duration = -1.0 must be a finite number > 0"):
        Scenario("x", 1, **(fields | {"duration": -1.0}))


@pytest.mark.parametrize("split", SPLITS)
def test_sampled_scenarios_follow_split_ranges(split):
    scs = fixed_split(split, 300)
    n_fault = 0
    onsets = OOD_RANGES["onset"] if split == "ood" else [SPLIT_ONSET_RANGES[split]]
    for sc in scs:
        n_fault += bool(sc.faults)
        assert sc.name.startswith(f"sampled-{split}-") and sc.version == 1
        assert sc.duration == 5.0
        assert sc.track["mode"] in ("deterministic", "stochastic", "both")
        assert Scenario.from_json(sc.to_json()) == sc
        for f in sc.faults:
            assert f["sensor"] in FAULT_SENSORS
            assert _in_ranges(f["onset"], onsets)
            sev = fault_severity(f)
            if sev is not None:
                tol = 1e-9  # the inversion magnitude -> scale may be off by rounding
                assert any(lo - tol <= sev < hi + tol for lo, hi in SPLIT_SCALE_RANGES[split])
            make_fault(f)
    assert 0.7 < n_fault / len(scs) < 0.9  # fault_prob 0.8
    types = {f["type"] for sc in scs for f in sc.faults}
    assert types == set(FAULT_TYPES)


def test_test_split_is_disjoint_from_train_and_val():
    def stats(split):
        sev, onset = [], []
        for sc in fixed_split(split, 300):
            for f in sc.faults:
                onset.append(f["onset"])
                s = fault_severity(f)
                if s is not None:
                    sev.append(s)
        return np.array(sev), np.array(onset)

    test_sev, test_on = stats("test")
    assert test_on.min() >= 2.0 and test_on.max() < 3.0
    assert test_sev.min() >= 1.0 - 1e-9 and test_sev.max() < 1.5 + 1e-9
    for split in ("train", "val"):
        sev, on = stats(split)
        assert on.max() < 2.0 and on.min() >= 0.5
        inside = (sev > 1.0 + 1e-9) & (sev < 1.5 - 1e-9)
        assert not inside.any()
        assert (sev < 1.0).any() and (sev > 1.5).any()  # both halves of the union used


def test_ood_split_lies_outside_training_on_both_sides():
    scs = fixed_split("ood", 300)
    sev = np.array([s for sc in scs for f in sc.faults if (s := fault_severity(f)) is not None])
    onset = np.array([f["onset"] for sc in scs for f in sc.faults])
    assert (sev < 0.5).any() and (sev > 2.0).any()  # below and above training's 0.5-2.0
    assert not ((sev >= 0.4 + 1e-9) & (sev < 2.5 - 1e-9)).any()
    assert (onset < 0.5).any() and (onset > 2.0).any()
    assert not ((onset >= 0.5) & (onset < 3.0)).any()  # neither training's nor test's
    speeds = np.array([sc.track["speed"] for sc in scs])
    assert speeds.min() >= 25.0 and speeds.max() < 35.0
    intensity = np.array([sc.track["roughness"] * sc.track["speed"] for sc in scs])
    default = TrackSpec().roughness * TrackSpec().speed
    assert intensity.min() >= 1.5 * default * (1 - 1e-9)
    assert intensity.max() <= 3.0 * default * (1 + 1e-9)
    base = SensorSpec()
    for sc in scs:
        EMSParams.from_dict(sc.params)  # a valid plant
        assert 1.4 <= sc.params["R_factor"] < 1.5
        for s in ("gap", "flux", "current"):
            factor = sc.sensors[f"{s}_noise"] / getattr(base, f"{s}_noise")
            assert 2.5 <= factor < 4.0
    pairs = [sc.faults for sc in scs if len(sc.faults) == 2]
    assert pairs  # near-simultaneous pairs on two sensors, which no other split draws
    for a, b in pairs:
        assert a["sensor"] != b["sensor"] and 0.0 <= b["onset"] - a["onset"] < 0.1
    for split in ("train", "val", "test"):
        assert all(len(sc.faults) <= 1 for sc in fixed_split(split, 300))
    # its own seed: no scenario in common with the other splits
    assert len(set(SPLIT_SEEDS.values())) == len(SPLIT_SEEDS)
    others = {json.dumps(sc.to_dict()["track"], sort_keys=True)
              for split in ("train", "val", "test") for sc in fixed_split(split, 300)}
    assert not others & {json.dumps(sc.to_dict()["track"], sort_keys=True) for sc in scs}


def test_fault_severity_of_catalogue_is_one():
    for name in SINGLE:
        (f,) = get_scenario(name).faults
        sev = fault_severity(f)
        if f["type"] in ("stuck", "dropout"):
            assert sev is None
        else:
            assert sev == pytest.approx(1.0)


def test_fault_prob_and_free_prob():
    s = ScenarioSampler("val", fault_prob=0.0)
    assert s.fault_free_prob == 1.0
    assert all(sc.faults == () for sc in s.samples(20))
    s = ScenarioSampler("val", fault_prob=1.0, fault_types=("gain",), sensors=("flux",))
    assert s.fault_free_prob == 0.0
    for sc in s.samples(20):
        (f,) = sc.faults
        assert f["type"] == "gain" and f["sensor"] == "flux"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"split": "dev"}, r"unknown split 'dev'; allowed: \('train', 'val', 'test', 'ood'\)"),
        ({"split": "train", "fault_prob": 1.5}, r"fault_prob = 1\.5 must be in \[0, 1\]"),
        ({"split": "train", "fault_types": ("spike",)}, r"fault_types \['spike'\]"),
        ({"split": "train", "sensors": ("accel",)}, r"sensors \['accel'\] must be"),
        ({"split": "train", "seed": -1}, r"seed = -1 must be an integer >= 0"),
    ],
)
def test_sampler_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ScenarioError, match=match):
        ScenarioSampler(**kwargs)
