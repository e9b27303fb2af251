"""Tests of ``cusum-ftc``: Page's CUSUM on the voting FDI's residuals (baselines.fdi.cusum)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from baselines.fdi import FaultTolerantGap
from baselines.fdi.cusum import (
    CUSUM_FIELDS,
    CUSUM_PATH,
    RESIDUALS,
    CusumError,
    CusumFTC,
    CusumParams,
    cusum_replay,
    cusum_step,
    cusum_step_reference,
    load_cusum_params,
    replay,
)
from baselines.fdi.kernel import STATE_INDEX
from maglev_gym.scenarios import HeldOutSplitError
from maglev_gym.vector_env import MaglevEMSVectorEnv

R = len(RESIDUALS)
N_LEARN = int(round(FaultTolerantGap.R_LEARN / 1e-3))


def _params(nu=1.0, h=10.0, sigma=1.0, tau_ref=1.0) -> CusumParams:
    return CusumParams((sigma,) * R, (nu,) * R, (h,) * R, tau_ref)


def _page(z, nu, h, a_ref, first):
    """Independent implementation (module docstring's formulas, one residual, plain Python):
    the statistics per sample and the first sample with ``G > h`` (-1 none)."""
    gp = gm = ref = 0.0
    out, alarm = [], -1
    for k, zk in enumerate(z):
        if k >= first:
            n = k - first + 1
            if max(gp, gm) <= h / 2:
                ref += max(1.0 / n, a_ref) * (zk - ref)
            gp = max(0.0, gp + (zk - ref) - nu)
            gm = max(0.0, gm - (zk - ref) - nu)
        out.append(max(gp, gm))
        if alarm < 0 and out[-1] > h:
            alarm = k
    return np.array(out), alarm


def _traces(z_by_residual: dict[str, np.ndarray], T: int) -> np.ndarray:
    res = np.zeros((T, 1, R))
    for n, z in z_by_residual.items():
        res[:, 0, RESIDUALS.index(n)] = z
    return res


# ------------------------------------------------------------- the statistic
def test_step_shift_alarms_at_the_closed_form_sample():
    """A gap residual at a constant ``c`` from the start (the reference learns it at once),
    then ``c + m`` from ``k0``: the reference moves by ``a m`` (a = max(1/(k0+1), a_ref)) and
    freezes once the statistic passes h/2, so G grows by ``x = (1 - a) m - nu`` a sample and
    the alarm comes at ``k0 + floor(h / x)`` (here with x > h/2: freeze after one sample)."""
    T, k0, c, m, nu, h = 3000, 1500, 0.3, 7.0, 0.5, 40.0
    p = _params(nu, h)
    a = max(1.0 / (k0 + 1), 1.0 - math.exp(-1e-3 / p.tau_ref))
    x = (1.0 - a) * m - nu
    assert x <= h / 2  # several samples before the freeze: check the general recursion
    z = np.full(T, c)
    z[k0:] += m
    step, bits = cusum_replay(_traces({"s_me": z}, T), p)
    G, alarm = _page(z, nu, h, 1.0 - math.exp(-1e-3 / p.tau_ref), 0)
    assert alarm > k0 and step[0] == alarm and bits[0] == 1  # the gap sensor
    # with h small enough that one sample passes h/2, the closed form is exact
    h2 = 1.5 * x
    step2, _ = cusum_replay(_traces({"s_me": z}, T), _params(nu, h2))
    assert step2[0] == k0 + math.floor(h2 / x) == k0 + 1
    # a shift below the drift never alarms
    z3 = np.zeros(T)
    z3[k0:] = 0.4
    assert cusum_replay(_traces({"s_me": z3}, T), _params(0.5, 1e-6))[0][0] == -1


def test_statistic_matches_an_independent_implementation_on_random_sequences():
    rng = np.random.default_rng(3)
    T = 1200
    for trial in range(5):
        nu, h = rng.uniform(0.2, 2.0), rng.uniform(5.0, 60.0)
        z = rng.normal(0.0, 1.0, T) + np.where(np.arange(T) > 700, rng.uniform(0.5, 3.0), 0.0)
        p = _params(nu, h, tau_ref=0.2)
        G, alarm = _page(z, nu, h, 1.0 - math.exp(-1e-3 / 0.2), N_LEARN)
        # the circuit residual alone: its test starts after the start-up window
        step, bits = cusum_replay(_traces({"s_u": z}, T), p)
        assert step[0] == alarm, trial
        if alarm >= 0:
            assert bits[0] in (2, 4)  # flux or current (s_ub, s_ui both zero: current)


def test_circuit_alarm_picks_the_quieter_pair_residual():
    T = 1000
    z = np.zeros(T)
    z[600:] = 5.0
    loud = np.zeros(T)
    loud[600:] = 3.0
    p = _params(0.5, 20.0)
    # flux fault: the flux-free residual (s_ub) quiet, the current-free one (s_ui) loud
    _, bits = cusum_replay(_traces({"s_u": z, "s_ui": loud}, T), p)
    assert bits[0] == 2
    _, bits = cusum_replay(_traces({"s_u": z, "s_ub": loud}, T), p)
    assert bits[0] == 4
    # both pair residuals loud: more than one fault, the circuit test isolates nothing
    # (and the gap tests are not consulted while it alarms)
    louder = 3.0 * z  # the pair residuals pass their thresholds before the circuit test
    step, bits = cusum_replay(
        _traces({"s_u": z, "s_ub": louder, "s_ui": louder, "s_me": z}, T), p)
    assert step[0] == -1 and bits[0] == 0


# ------------------------------------------------------- compiled vs reference
def _random_rows(rng, n, gs0, c0, nf):
    rows = np.zeros((n, c0 + len(CUSUM_FIELDS)))
    for j in range(n):
        for name in RESIDUALS:
            rows[j, gs0 + STATE_INDEX[name]] = rng.normal(0.0, 3.0)
    rows[:, gs0 + STATE_INDEX["isolated"]] = -1.0
    return rows


def test_compiled_step_equals_reference_bit_for_bit():
    rng = np.random.default_rng(7)
    n, gs0, nf = 16, 3, len(STATE_INDEX)
    c0 = gs0 + nf
    p = _params(0.7, 12.0, tau_ref=0.05)
    prev_a = _random_rows(rng, n, gs0, c0, nf)
    prev_b = prev_a.copy()
    for k in range(900):
        new = prev_a.copy()
        for j in range(n):  # new residuals (as the FDI's step would), the step counter
            for name in RESIDUALS:
                new[j, gs0 + STATE_INDEX[name]] = rng.normal(0.5 * (j % 3), 1.0 + j % 2)
            new[j, gs0 + STATE_INDEX["step"]] = k + 1
        if k == 500:  # rule 0 on one env: an invalid reading isolated its sensor
            new[2, gs0 + STATE_INDEX["isolated_mask"]] = 2.0
            new[2, gs0 + STATE_INDEX["isolated"]] = 1.0
        start = np.zeros(n, dtype=bool)
        start[k % n] = k % 97 == 0
        a, b = new.copy(), new.copy()
        sa, sb = np.zeros(n), np.zeros(n)
        cusum_step(a, prev_a, start, gs0, c0, *p.arrays(), sa)
        cusum_step_reference(b, prev_b, start, gs0, c0, p, sb)
        assert np.array_equal(a, b) and np.array_equal(sa, sb), k
        prev_a, prev_b = a, b
    assert (prev_a[:, gs0 + STATE_INDEX["isolated_mask"]] > 0).sum() > 3  # decisions made
    assert prev_a[2, c0 + CUSUM_FIELDS.index("rule0")] == 1.0


def test_fast_replay_equals_the_full_step_up_to_the_first_isolation():
    """Stored-readings replay: the tuning's fast path (residual traces, first isolation)
    equals the compiled step driving the FDI's isolation."""
    from training.fdi.features import SENSORS  # noqa: F401  (same sensor order)

    p = load_cusum_params()
    T, E = 2500, 3
    env = MaglevEMSVectorEnv(E, max_episode_steps=None,
                             scenario=["bias-flux", "drift-gap", "bias-current"])
    pol = CusumFTC(p)
    obs, _ = env.reset(seed=11)
    O = np.zeros((T, E, 3))
    U = np.zeros((T, E))
    st = None
    for k in range(T):
        O[k] = obs[:, :3]
        U[k] = 0.0 if st is None else st[:, 2]
        a, st = pol.predict(obs, st)
        obs, *_ = env.step(a)
    U[0] = pol.params.u_o
    full = replay(O, U, p, residuals=False)
    base = replay(O, U, None, residuals=True)
    step, bits = cusum_replay(base["residuals"], p)
    for e in range(E):
        hit = np.flatnonzero(full["isolated"][:, e].any(axis=1))
        assert hit.size and hit[0] == step[e], e
        got = int(full["isolated"][hit[0], e] @ (1 << np.arange(3)))
        assert got == bits[e]


# ------------------------------------------------------------------ the policy
SCENARIOS = ["bias-flux", "drift-gap", "bias-current", "nominal-rough"]


def _fly(n_steps=1500, seed=0, scenarios=SCENARIOS):
    env = MaglevEMSVectorEnv(len(scenarios), max_episode_steps=None, scenario=scenarios)
    pol = CusumFTC()
    obs, _ = env.reset(seed=seed)
    st, acts, seen = None, [], []
    for _ in range(n_steps):
        seen.append(obs.copy())
        a, st = pol.predict(obs, st)
        acts.append(a.copy())
        obs, *_ = env.step(a)
    return np.array(acts), np.array(seen), pol.diagnosis(st)


def test_batched_equals_single_and_is_deterministic():
    acts, seen, diag = _fly()
    again, _, _ = _fly()
    assert np.array_equal(acts, again)
    for j in range(len(SCENARIOS)):  # the same observations, one env at a time
        pol = CusumFTC()
        st = None
        for k in range(len(seen)):
            a, st = pol.predict(seen[k, j:j + 1], st)
            assert np.array_equal(a, acts[k, j:j + 1]), (SCENARIOS[j], k)
        assert pol.diagnosis(st).isolated[0] == diag.isolated[j]
    assert diag.isolated.tolist()[-1] == -1  # no false alarm on the fault-free env


def test_policy_single_observation_and_shipped_isolations():
    acts, _, diag = _fly(3000)
    assert diag.isolated.tolist()[:3] == [1, 0, 2]  # flux, gap, current
    pol = CusumFTC()
    a, st = pol.predict(np.array([0.015, 1.0, 10.0]))
    assert a.shape == (1,) and st.shape == (1, pol.n_states)
    assert "cusum_score" in pol.signals(st)


def test_registration_builds_cusum_ftc(tmp_path):
    from baselines.registration import register
    from maglev_gym.evaluation import PolicyError, make_policy

    register()
    pol = make_policy("cusum-ftc")
    assert isinstance(pol, CusumFTC)
    f = tmp_path / "p.json"
    load_cusum_params().save(f)
    assert isinstance(make_policy(f"cusum-ftc:{f}"), CusumFTC)
    with pytest.raises(PolicyError, match="does not exist"):
        make_policy(f"cusum-ftc:{tmp_path / 'missing.json'}")
    bad = tmp_path / "bad.json"
    d = json.loads(f.read_text())
    d["h"]["s_me"] = -1.0
    bad.write_text(json.dumps(d))
    with pytest.raises(PolicyError, match=r"h\[s_me\] = -1.0"):
        make_policy(f"cusum-ftc:{bad}")


# ---------------------------------------------------------------- parameters
def test_bad_parameters_raise_typed_errors_naming_value_and_range():
    ok = dict(sigma=(1.0,) * R, nu=(1.0,) * R, h=(10.0,) * R)
    cases = [({"h": (-1.0,) + (10.0,) * (R - 1)}, r"h\[s_me\] = -1.0 .*\(0, inf\)"),
             ({"nu": (1.0, -0.5) + (1.0,) * (R - 2)}, r"nu\[s_mc\] = -0.5 .*\[0, inf\)"),
             ({"sigma": (1.0, 1.0, 0.0, 1.0, 1.0)}, r"sigma\[s_u\] = 0.0 .*\(0, inf\)"),
             ({"h": (1.0, math.nan) + (1.0,) * (R - 2)}, r"h\[s_mc\] = nan"),
             ({"h": (1.0, 2.0)}, "2 values, expected 5"),
             ({"nu": "abc"}, "must be 5 numbers")]
    for change, msg in cases:
        with pytest.raises(CusumError, match=msg):
            CusumParams(**{**ok, **change})
    with pytest.raises(CusumError, match=r"tau_ref = -1 \[s\]"):
        CusumParams(**ok, tau_ref=-1)
    with pytest.raises(ValueError):  # CusumError keeps its builtin base
        CusumParams(**{**ok, "h": (0.0,) * R})
    with pytest.raises(CusumError, match="missing"):
        CusumParams(**{**ok, "h": {"s_me": 1.0}})


def test_shipped_file_loads_with_provenance(tmp_path):
    p = load_cusum_params()
    prov = p.provenance
    assert prov["split"] == "val" and "tune-cusum" in prov["command"]
    assert prov["val"]["false_alarm_events"] == 0
    assert CUSUM_PATH.is_file()
    f = tmp_path / "x.json"
    f.write_text("{")
    with pytest.raises(CusumError, match="x.json"):
        load_cusum_params(f)
    f.write_text("{}")
    with pytest.raises(CusumError, match="needs 'sigma'"):
        load_cusum_params(f)


# --------------------------------------------------------------------- tuning
def test_tuning_refuses_test_and_ood(tmp_path):
    from training.fdi.cusum_tune import check_tuning_split, main, tune_cusum

    for split in ("test", "ood", "train"):
        with pytest.raises(HeldOutSplitError, match=repr(split)):
            check_tuning_split(split)
        with pytest.raises(HeldOutSplitError):
            tune_cusum(tmp_path / "no-data", split)
    assert main(["--data", str(tmp_path), "--split", "ood", "--out",
                 str(tmp_path / "o.json")]) == 2


@pytest.fixture(scope="module")
def tiny_val(tmp_path_factory):
    from training.fdi.data import GenerateConfig, generate

    root = tmp_path_factory.mktemp("cusum-data")
    generate(root, GenerateConfig({"val": 12}, chunk_size=12), progress=False)
    return root


def test_tuned_parameters_have_no_false_alarm_on_their_val_fault_free_time(tiny_val):
    from training.fdi.cusum_tune import tune_cusum
    from training.fdi.dataset import load_arrays
    from training.fdi.evaluate import score

    p, rep = tune_cusum(tiny_val, "val", progress=False)
    assert rep["val"]["false_alarm_events"] == 0 and rep["val"]["fault_free_hours"] > 0
    arrays = load_arrays(tiny_val, "val")
    obs, u, lens = arrays.padded()
    full = replay(obs, u, p)
    traces = [{"isolated": full["isolated"][: lens[e], e], "score": full["score"][: lens[e], e]}
              for e in range(arrays.n_episodes)]
    s = score(arrays, traces)
    assert s["false_alarm_events"] == 0
    assert rep["val"]["detection_rate"] == s["detection_rate"]
