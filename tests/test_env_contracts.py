"""Contracts of the core package: the severity table, named kernel layouts, one info
builder, one validation rule for initial states and real numbers, typed physics errors,
and episodes that end at their scenario's duration."""

from __future__ import annotations

import numpy as np
import pytest

import maglev_gym.scenarios as scenarios
from maglev_gym.faults import DEFAULT_MAGNITUDES, FAULT_TYPES, make_fault


# ------------------------------------------------------- severity table
def test_severity_table_drives_both_directions():
    rules = scenarios.SEVERITY_RULES
    assert set(rules) == set(FAULT_TYPES) - {"stuck", "dropout"}
    rng = np.random.default_rng(0)
    for ftype, rule in rules.items():
        for sensor in scenarios.FAULT_SENSORS:
            unit = rule.unit_for(sensor, ftype)
            for _ in range(20):
                scale = float(rng.uniform(0.5, 2.0))
                sign = 1.0 if rng.random() < 0.5 else -1.0
                spec = {"type": ftype, "sensor": sensor,
                        rule.key: rule.base + (sign if rule.signed else 1.0) * scale * unit}
                make_fault(spec)  # a valid fault
                assert scenarios.fault_severity(spec) == pytest.approx(scale, rel=1e-12)
            # the nominal fault (key omitted: the type's default) has severity 1
            assert scenarios.fault_severity({"type": ftype, "sensor": sensor}) == pytest.approx(1.0)
    assert rules["gain"].unit_for("gap", "gain") == pytest.approx(1.0 - DEFAULT_MAGNITUDES["gain"]
                                                                  ["gap"])
    assert scenarios.fault_severity({"type": "stuck", "sensor": "gap"}) is None
    assert scenarios.fault_severity({"type": "spike", "sensor": "gap"}) is None


def test_sampled_fault_parameters_follow_the_severity_table():
    for sc in scenarios.ScenarioSampler("test", fault_prob=1.0).samples(40):
        (f,) = sc.faults
        rule = scenarios.SEVERITY_RULES.get(f["type"])
        sev = scenarios.fault_severity(f)
        if rule is None:
            assert sev is None
        else:
            assert 1.0 - 1e-9 <= sev < 1.5 + 1e-9


# ------------------------------------------------- named array layouts
def test_functional_layouts_are_named_and_consistent():
    from maglev_gym import functional as F
    from maglev_gym.env import MaglevEMSEnv
    from maglev_gym.reward import RewardSpec

    assert F.N_NOISE == len(F.NOISE_CHANNELS) == 5
    assert F.INFO_BLOCK_FIELDS == ("time", "current", "velocity", "gap", "u", "u_cmd", "zt_dot",
                                   "zddot", "flux", "gap_deviation")
    env = MaglevEMSEnv(track={"mode": "both", "speed": 12.0, "start_time": 0.25},
                       sensors={"flux_noise": 0.0}, reward={"gap_min": 2e-3})
    env.reset(seed=0)
    eng = env._engine
    tr = env.config.track
    T = dict(zip(F.TRACK_FIELDS, eng.T[:, 0].tolist(), strict=True))
    assert T["deterministic"] == 1.0 and T["rough_std"] > 0
    assert (T["v_final"], T["accel_limit"], T["jerk_limit"], T["start_time"]) == (
        tr.final_velocity, tr.accel_limit, tr.jerk_limit, 0.25)
    RW = dict(zip(F.REWARD_FIELDS, eng.RW[:, 0].tolist(), strict=True))
    spec = RewardSpec(gap_min=2e-3)
    assert RW == {k: getattr(spec, k) for k in F.REWARD_FIELDS} and RW["gap_min"] == 2e-3
    CH = dict(zip(F.NOISE_CHANNELS, eng.CH[:, 0].tolist(), strict=True))
    assert CH == {"roughness": True, "gap": True, "flux": False, "current": True,
                  "accel": False}
    _, _, _, _, info = env.step(np.array([0.1]))
    AUX = dict(zip(F.AUX_FIELDS, eng.AUX[:, 0].tolist(), strict=True))
    assert (AUX["u"], AUX["u_cmd"], AUX["zt_dot"], AUX["zddot"], AUX["flux"], AUX["t_next"]) == (
        info["voltage"], info["voltage_command"], info["rail_velocity"], info["zddot"],
        info["flux"], info["time"])
    block = F.info_block(eng.t, eng.X, eng.AUX, eng.P, np.empty((10, 1)))[:, 0]
    B = dict(zip(F.INFO_BLOCK_FIELDS, block.tolist(), strict=True))
    assert (B["time"], B["gap"], B["current"], B["gap_deviation"]) == (
        info["time"], info["true_gap"], info["current"], info["gap_deviation"])
    X = dict(zip(F.STATE_FIELDS, eng.X[:, 0].tolist(), strict=True))
    assert X["gap"] == info["true_gap"] and X["velocity"] == info["velocity"]


# ----------------------------------------------------- one info builder
def test_single_and_vector_info_have_the_same_keys_from_one_builder():
    from maglev_gym.env import MaglevEMSEnv
    from maglev_gym.info import INFO_KEYS
    from maglev_gym.vector_env import MaglevEMSVectorEnv

    env = MaglevEMSEnv(scenario="bias-gap", sensors={"accelerometer": True})
    venv = MaglevEMSVectorEnv(3, scenario="bias-gap", sensors={"accelerometer": True})
    _, sinfo = env.reset(seed=4)
    _, vinfo = venv.reset(seed=4)
    assert tuple(sinfo) == INFO_KEYS
    assert tuple(k for k in vinfo if not k.startswith("_")) == INFO_KEYS
    assert all(vinfo["_" + k].all() for k in INFO_KEYS)
    for _ in range(3):
        _, _, _, _, sinfo = env.step(np.array([0.01]))
        _, _, _, _, vinfo = venv.step(np.full((3, 1), 0.01))
    for key in INFO_KEYS:
        v = vinfo[key][0]
        if key == "sensor_names":
            assert v == sinfo[key] == ("gap", "flux", "current", "accel")
        elif key == "fault_type":
            assert v == sinfo[key]
        else:
            np.testing.assert_array_equal(v, sinfo[key])


def test_vector_info_sensor_names_are_per_env_and_read_only():
    from maglev_gym.vector_env import MaglevEMSVectorEnv

    venv = MaglevEMSVectorEnv(4)
    _, info = venv.reset(seed=0)
    names = info["sensor_names"]  # one tuple per sub-env, as SyncVectorEnv gives
    assert names.shape == (4,) and names.tolist() == [("gap", "flux", "current")] * 4
    assert info["_sensor_names"].all()
    with pytest.raises(ValueError):
        names[0] = ("accel",)
    _, _, _, _, info = venv.step(np.zeros((4, 1)))
    assert info["sensor_names"].tolist() == [("gap", "flux", "current")] * 4


# ------------------------------------------- one rule, validated once
@pytest.mark.parametrize(
    ("state", "match"),
    [
        ({"height": 0.01}, r"unknown initial_state key\(s\) \['height'\]; allowed"),
        ({"gap": -0.01}, r"initial_state\['gap'\] = -0\.01 must be > 0 \(absolute gap in m\)"),
        ({"current": float("nan")}, r"initial_state\['current'\] = nan must be a finite number"),
        ({"velocity": True}, r"initial_state\['velocity'\] = True must be a finite number"),
        ([("gap", 0.01)], r"initial_state must be a dict or None, got list"),
    ],
)
def test_initial_state_one_rule_one_error_for_scenarios_and_options(state, match):
    from maglev_gym.config import OptionsError
    from maglev_gym.env import MaglevEMSEnv
    from maglev_gym.options import InitialStateError, check_initial_state

    with pytest.raises(InitialStateError, match=match):
        check_initial_state(state)
    base = dict(name="x", version=1, description="", track={"mode": "none"}, faults=())
    with pytest.raises(scenarios.ScenarioError, match=r"scenario 'x': " + match) as err:
        scenarios.Scenario(**base, initial_state=state)
    assert isinstance(err.value.__cause__, InitialStateError)
    if "gap" in match:  # the env checks the gap against its own limits (next test)
        match = match.replace(r"must be > 0", r"must lie in \(0\.001, 0\.03\)")
    with pytest.raises(InitialStateError, match=match) as err:
        MaglevEMSEnv().reset(seed=0, options={"initial_state": state})
    assert isinstance(err.value, OptionsError)  # as before the tidy
    with pytest.raises(InitialStateError, match=match):
        MaglevEMSEnv(initial_state=state)


def test_initial_gap_rule_uses_the_env_gap_limits():
    from maglev_gym.env import MaglevEMSEnv
    from maglev_gym.options import InitialStateError

    sc = scenarios.Scenario("x", 1, "", {"mode": "none"}, (), initial_state={"gap": 0.05})
    match = r"initial_state\['gap'\] = 0\.05 must lie in \(0\.001, 0\.03\) \(absolute gap in m\)"
    for opts in ({"initial_state": {"gap": 0.05}}, {"scenario": sc}):
        with pytest.raises(InitialStateError, match=match):
            MaglevEMSEnv().reset(seed=0, options=opts)
    _, info = MaglevEMSEnv(reward={"gap_max": 0.06}).reset(seed=0, options={"scenario": sc})
    assert info["true_gap"] == 0.05


def test_real_numbers_follow_one_rule_in_faults_and_scenarios():
    """Integers and floats of any width are real numbers; bools and strings are not, in a
    fault spec and in a scenario alike."""
    import maglev_gym._spec as spec
    from maglev_gym.faults import FaultError, make_fault
    from maglev_gym.scenarios import ScenarioError, get_scenario

    assert spec.is_real(1) and spec.is_real(np.float32(2.0)) and spec.is_real(np.int64(3))
    assert not spec.is_real(True) and not spec.is_real(np.bool_(True)) and not spec.is_real("1")
    for good in (1, np.float32(0.5), np.int64(2)):
        make_fault({"type": "bias", "sensor": "gap", "magnitude": good, "onset": 1.0})
    for bad in (True, np.bool_(True), "1"):
        with pytest.raises(FaultError, match="magnitude"):
            make_fault({"type": "bias", "sensor": "gap", "magnitude": bad, "onset": 1.0})
        with pytest.raises(ScenarioError):
            get_scenario("nominal-rough").replace(duration=bad)


@pytest.fixture
def count_fault_builds(monkeypatch):
    from maglev_gym.faults import Fault

    calls = []
    original = Fault.__post_init__

    def counted(self):
        calls.append(type(self).__name__)
        original(self)

    monkeypatch.setattr(Fault, "__post_init__", counted)
    return calls


def test_faults_are_built_once_on_the_way_to_a_reset(count_fault_builds):
    from maglev_gym.env import MaglevEMSEnv
    from maglev_gym.vector_env import MaglevEMSVectorEnv

    calls = count_fault_builds
    env = MaglevEMSEnv()
    spec = {"type": "bias", "sensor": "gap", "onset": 0.1}
    for opts in ({"faults": [spec]},
                 {"scenario": {"name": "x", "version": 1, "description": "",
                               "track": {"mode": "none"}, "faults": [spec]}},
                 {"scenario": "bias-gap"}):  # catalogue: built at import, copied here
        calls.clear()
        env.reset(seed=0, options=opts)
        assert len(calls) == (0 if opts.get("scenario") == "bias-gap" else 1), opts
    sampled = MaglevEMSEnv(scenario_sampler=scenarios.ScenarioSampler("train", fault_prob=1.0))
    venv = MaglevEMSVectorEnv(3, scenario_sampler=scenarios.ScenarioSampler("val", fault_prob=1.0))
    calls.clear()
    for seed in range(4):
        sampled.reset(seed=seed)
    venv.reset(seed=0)
    assert len(calls) == 4 + 3  # one per sampled fault: the sampler's Scenario builds it


def test_fault_errors_stay_typed_and_clear():
    from maglev_gym.config import EpisodeConfig, OptionsError
    from maglev_gym.env import MaglevEMSEnv
    from maglev_gym.faults import FaultError

    env = MaglevEMSEnv()
    with pytest.raises(FaultError, match=r"fault #1: unknown fault type 'spike'"):
        env.reset(options={"faults": [{"type": "bias", "sensor": "gap"},
                                      {"type": "spike", "sensor": "gap"}]})
    not_observed = (r"fault #0 \(bias\) is on sensor 'accel', which is not observed; observed "
                    r"sensors: \('gap', 'flux', 'current'\)")
    with pytest.raises(FaultError, match=not_observed):
        env.reset(options={"faults": [{"type": "bias", "sensor": "accel"}]})
    sc = scenarios.Scenario("acc", 1, "", {"mode": "none"}, ({"type": "bias", "sensor": "accel"},),
                            sensors={"accelerometer": True})
    with pytest.raises(FaultError, match=r"sensor 'accel', which is not observed"):
        env.reset(options={"scenario": sc})
    with pytest.raises(OptionsError, match="faults must be a list"):
        env.reset(options={"faults": {"type": "bias"}})
    cfg = EpisodeConfig(faults=[{"type": "gain", "sensor": "flux"}])  # dicts are built
    assert cfg.faults[0].magnitude == DEFAULT_MAGNITUDES["gain"]["flux"]
    with pytest.raises(FaultError, match="fault #0: .*magnitude"):
        EpisodeConfig(faults=[{"type": "noise", "sensor": "flux", "magnitude": -1.0}])


# ------------------------------------- physics: typed errors, no circle
def test_physics_raises_typed_errors_naming_value_and_range():
    from maglev_gym import physics
    from maglev_gym.params import EMSParams

    with pytest.raises(physics.PhysicsError, match=r"shape \(5,\); allowed: \(22,\) or \(n, 22\)"):
        physics.as_param_matrix(np.zeros(5), 2)
    with pytest.raises(physics.PhysicsError, match=r"3 rows; allowed: 1 vector or n = 2 rows"):
        physics.param_columns(np.tile(EMSParams().as_array(), (3, 1)), 2)
    shape = r"states have shape \(2, 4\); allowed: \(3,\) or \(n, 3\)"
    with pytest.raises(physics.PhysicsError, match=shape):
        physics.derivatives(np.zeros((2, 4)), 0.0, 0.0, EMSParams())
    with pytest.raises(physics.EquilibriumError, match=r"net load .* = -19\.0 N must be > 0"):
        physics.equilibrium_current(EMSParams(mass=1.0, g=1.0, f_ext=20.0, F_o=1.0))
    with pytest.raises(physics.EquilibriumError, match=r"flux 1\.000 T needed for the load must "
                                                      r"be < B_sat = 0\.9 T"):
        _ = EMSParams(B_sat=0.9).I_eq
    for err in (physics.PhysicsError, physics.EquilibriumError):
        assert issubclass(err, ValueError)


def test_params_does_not_import_physics():
    import ast
    import pathlib
    import subprocess
    import sys

    import maglev_gym.params as params

    tree = ast.parse(pathlib.Path(params.__file__).read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert "maglev_gym.physics" not in imported
    code = ("import sys; from maglev_gym.params import EMSParams; "
            "i = EMSParams(B_sat=1.5, payload=100.0).I_eq; "
            "assert 'maglev_gym.physics' not in sys.modules and 'numba' not in sys.modules; "
            "print(repr(i))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    from maglev_gym import physics

    p = params.EMSParams(B_sat=1.5, payload=100.0)
    assert float(out.stdout) == physics.equilibrium_current(p) == p.I_eq


def test_equilibrium_uses_the_kernels_flux_law_bit_for_bit():
    from maglev_gym import magnet, physics
    from maglev_gym.params import EMSParams

    rng = np.random.default_rng(1)
    for _ in range(50):
        p = EMSParams(B_sat=float(rng.uniform(0.8, 3.0)), sat_exponent=float(rng.uniform(1, 8)))
        current, gap = rng.uniform(0, 40, 8), rng.uniform(1e-3, 0.04, 8)
        kernel = physics.flux_density(current, gap, p)
        direct = [magnet._saturated_flux(float(c), float(g), p.flux_constant, p.B_sat,
                                         p.sat_exponent) for c, g in zip(current, gap, strict=True)]
        np.testing.assert_array_equal(kernel, direct)
        if p.B_sat > 1.0:
            i = p.I_eq
            force = physics.magnet_force(i, p.G_o, p)[0]
            assert force == pytest.approx(p.total_mass * p.g, rel=1e-9)


# -------------------------------------- the envs honour Scenario.duration
_QUIET = {"gap_noise": 0.0, "flux_noise": 0.0, "current_noise": 0.0}


def _short(duration, name="short"):
    return scenarios.Scenario(name, 1, "", {"mode": "none"}, (), sensors=_QUIET,
                              duration=duration)


def _truncation_step(env, options=None, limit=400, seed=0):
    env.reset(seed=seed, options=options)
    for k in range(1, limit + 1):
        _, _, term, trunc, _ = env.step(np.zeros(1))
        assert not term
        if trunc:
            return k
    return None


@pytest.mark.parametrize(("duration", "dt", "steps"), [(0.05, 1e-3, 50), (0.05, 2e-3, 25),
                                                       (0.0304, 1e-3, 30), (1e-4, 1e-3, 1)])
def test_single_env_truncates_at_the_scenario_duration(duration, dt, steps):
    from maglev_gym.env import MaglevEMSEnv

    sc = _short(duration)
    assert _truncation_step(MaglevEMSEnv(dt=dt, sensors=_QUIET), {"scenario": sc}) == steps
    assert _truncation_step(MaglevEMSEnv(dt=dt, scenario=sc)) == steps
    assert _truncation_step(MaglevEMSEnv(dt=dt, scenario=sc.to_dict())) == steps
    # other options keep the constructor scenario's duration; a scenario without one has none
    env = MaglevEMSEnv(dt=dt, scenario=sc)
    assert _truncation_step(env, {"initial_state": {"gap": 0.015}}) == steps
    assert _truncation_step(env, {"scenario": _short(None)}) is None


def test_single_env_truncates_sampled_scenarios():
    from maglev_gym.env import MaglevEMSEnv

    sampler = scenarios.ScenarioSampler("train", fault_prob=0.0, duration=0.03)
    env = MaglevEMSEnv(scenario_sampler=sampler, sensors=_QUIET, track="none")
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        assert info["scenario"].startswith("sampled-train-")
        for k in range(1, 31):
            _, _, term, trunc, info = env.step(np.array([0.0]))
            assert trunc == (k == 30)
            if term:
                break
        assert trunc or term


def test_time_limit_wrapper_and_env_truncate_at_the_same_step():
    """What the rollouts rely on: they pass round(duration / dt) as max_episode_steps."""
    import gymnasium as gym

    import maglev_gym  # noqa: F401

    sc = _short(0.04)
    env = gym.make("MaglevEMS-v0", max_episode_steps=40, sensors=_QUIET)
    assert _truncation_step(env, {"scenario": sc}) == 40
    env = gym.make("MaglevEMS-v0", sensors=_QUIET)  # 5000 steps registered
    assert _truncation_step(env, {"scenario": sc}) == 40


def test_vector_env_truncates_each_env_at_its_scenario_duration():
    from maglev_gym.vector_env import MaglevEMSVectorEnv

    scs = [_short(0.02, "a"), _short(0.05, "b"), _short(None, "c"), _short(0.011, "d")]
    venv = MaglevEMSVectorEnv(4, scenario=scs, max_episode_steps=40, sensors=_QUIET)
    venv.reset(seed=0)
    first = np.full(4, -1)
    resets = np.zeros(4, dtype=int)
    for k in range(1, 90):
        _, r, te, tr, info = venv.step(np.zeros((4, 1)))
        assert not te.any()
        first[(first < 0) & tr] = k
        resets += (info["time"] == 0) & (r == 0)
    np.testing.assert_array_equal(first, [20, 40, 40, 11])  # min(40, round(duration / dt))
    assert (resets >= 2).all()  # autoresets keep each env's duration
    _, info = venv.reset(seed=0, options={"per_env": [{"scenario": _short(0.003)}, None, None,
                                                      {"scenario": _short(None)}]})
    steps = [venv.step(np.zeros((4, 1)))[3].copy() for _ in range(3)]
    assert [s[0] for s in steps] == [False, False, True] and not any(s[3] for s in steps)


def test_vector_env_truncates_sampled_scenarios_like_single_envs():
    from maglev_gym.env import MaglevEMSEnv
    from maglev_gym.vector_env import MaglevEMSVectorEnv

    def sampler():
        return scenarios.ScenarioSampler("val", fault_prob=0.5, duration=0.025)

    venv = MaglevEMSVectorEnv(3, scenario_sampler=sampler(), max_episode_steps=None)
    singles = [MaglevEMSEnv(scenario_sampler=sampler()) for _ in range(3)]
    vobs, _ = venv.reset(seed=7)
    sobs = [e.reset(seed=7 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(vobs, np.stack(sobs))
    done = np.zeros(3, dtype=bool)
    n_trunc = 0
    for _ in range(80):
        actions = np.clip(60.0 * (vobs[:, :1] - 0.015), -1, 1)
        vobs, vr, vte, vtr, _ = venv.step(actions)
        for i, e in enumerate(singles):
            if done[i]:
                o, (r, te, tr) = e.reset()[0], (0.0, False, False)
            else:
                o, r, te, tr, _ = e.step(actions[i])
            np.testing.assert_array_equal(vobs[i], o)
            assert (vr[i], vte[i], vtr[i]) == (r, te, tr)
            done[i] = te or tr
        n_trunc += int(vtr.sum())
    assert n_trunc >= 3
