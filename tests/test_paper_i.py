"""paper-i / paper-i-ftc: the cascade with integral action on the gap."""

from __future__ import annotations

import hashlib
import json
import math
import warnings

import control
import numpy as np
import pytest
from tolerances import LINALG_RTOL, norm_atol

from baselines import analysis as an
from baselines.analysis import integral as ai
from baselines.analysis.frequency import margins_reference
from baselines.controllers import PAPER_GAINS, ClassicalController
from baselines.fdi import FaultTolerantGap, FTCController, paper_ftc
from baselines.gains import ControllerError
from baselines.integral import (
    INTEGRAL_GAIN_FIELDS,
    PAPER_I_PATH,
    IntegralController,
    IntegralFTCController,
    IntegralGains,
    integral_ftc_controller,
    load_integral_gains,
)
from maglev_gym.evaluation import make_policy, policy_label, registered_policies, rollout_vector
from maglev_gym.scenarios import Scenario, get_scenario

PAPER_I = load_integral_gains("paper-i")
G10 = IntegralGains.from_cascade(PAPER_GAINS, 10.0)
SCENARIOS = {
    "nominal-rough": get_scenario("nominal-rough"),
    "nominal-gradient": get_scenario("nominal-gradient"),
    "nominal-both": Scenario("nominal-both", 1, "gradient + roughness", {"mode": "both"}, (),
                             duration=5.0),
}


# ------------------------------------------------------------------ shipped design
def test_shipped_json_loads_with_provenance():
    data = json.loads(PAPER_I_PATH.read_text())
    assert PAPER_I == IntegralGains.from_dict(data["gains"])
    assert sorted(data["gains"]) == sorted(INTEGRAL_GAIN_FIELDS) and PAPER_I.G_I > 0
    prov = data["provenance"]
    assert prov["command"].startswith("python -m baselines.tuning.integral_problem")
    assert prov["seed"] == 0 and (prov["pop_size"], prov["n_gen"]) == (70, 300)
    assert "u_noise_rms" in prov["problem"]["constraints"]
    assert load_integral_gains(PAPER_I_PATH) == PAPER_I


def test_shipped_design_meets_table_i_but_inner_bandwidth_and_the_noise_bound():
    f = ai.figures_integral_batch(PAPER_I)
    res = an.check_requirements(f)
    assert bool(f["stable"][0])
    assert {k for k, (_, _, met) in res.items() if not met} == {"inner_bandwidth"}
    assert f["u_noise_rms"][0] < 25.0
    stored = json.loads(PAPER_I_PATH.read_text())["linear_figures"]
    for k in ("zddot_rms", "i_rms", "u_noise_rms", "gap_peak", "pm", "settling_time"):
        assert f[k][0] == pytest.approx(stored[k], rel=LINALG_RTOL), k  # stored on another CPU


def test_gains_validation():
    with pytest.raises(ControllerError):
        IntegralGains(1.0, 1.0, 1.0, 1.0, 1.0, -1.0)
    with pytest.raises(ControllerError):
        IntegralGains.from_dict({"G_i": 1.0})
    assert IntegralGains.from_array(PAPER_I.as_array()) == PAPER_I
    assert PAPER_I.cascade.as_array().tolist() == PAPER_I.as_array()[:5].tolist()


# ------------------------------------------------------------------ registration
def test_registration():
    assert {"paper", "paper-ftc", "paper-i", "paper-i-ftc"} <= set(registered_policies())
    pi = make_policy("paper-i")
    assert type(pi) is IntegralController and pi.gains == PAPER_I
    pif = make_policy("paper-i-ftc")
    assert isinstance(pif, IntegralFTCController) and isinstance(pif, FTCController)
    assert isinstance(pif, IntegralController) and isinstance(pif.fdi, FaultTolerantGap)
    assert pif.gains == PAPER_I
    assert pif.fdi.thresholds == paper_ftc().fdi.thresholds  # the same FDI
    assert type(make_policy(str(PAPER_I_PATH))) is IntegralController
    assert isinstance(make_policy(f"ftc:{PAPER_I_PATH}"), IntegralFTCController)
    assert policy_label("paper-i-ftc") == "paper-i-ftc"
    # the plain cascade's files still give the plain cascade
    assert type(make_policy("paper")) is ClassicalController


def test_ftc_variant_diagnoses_gap_failure():
    recs = rollout_vector(make_policy("paper-i-ftc"), "paper-gap-failure-gradient", [0, 1])
    for r in recs:
        assert r.termination_reason == ""
        assert r.isolated[-1] == 0  # the gap sensor


@pytest.mark.parametrize("r_factor", [0.9, 1.4])
def test_ftc_variant_no_false_alarm_at_plus_20_percent_payload(r_factor):
    """+200 kg on nominal-gradient, R_factor 0.9 / 1.4, 20 seeds: no alarm (the FDI's
    Kalman filter is linearised at the operating point it learns, not at (I_o, B_o))."""
    base = get_scenario("nominal-gradient")
    sc = Scenario(base.name, base.version, base.description, dict(base.track), (),
                  params={"payload": 200.0, "R_factor": r_factor}, duration=base.duration)
    recs = rollout_vector(make_policy("paper-i-ftc"), sc, list(range(20)))
    assert all(r.termination_reason == "" for r in recs)
    assert not any(bool(np.any(r.alarm)) for r in recs)


# ------------------------------------------------------------------ paper unchanged
def _voltages(policy, scenario, seeds=(0, 1)):
    return [r.voltage for r in rollout_vector(policy, scenario, list(seeds))]


@pytest.mark.parametrize("scenario", ["nominal-gradient", "bias-flux"])
def test_zero_integral_is_the_published_controller_bit_for_bit(scenario):
    g0 = IntegralGains.from_cascade(PAPER_GAINS, 0.0)
    for ref, new in ((make_policy("paper"), IntegralController(g0, bumpless=False)),
                     (make_policy("paper-ftc"), integral_ftc_controller(g0, bumpless=False))):
        for a, b in zip(_voltages(ref, scenario), _voltages(new, scenario), strict=True):
            assert np.array_equal(a, b)


def test_paper_rollout_bit_identical_to_reference():
    (v,) = _voltages(make_policy("paper"), "nominal-gradient", (0,))
    digest = hashlib.sha256(np.ascontiguousarray(v, dtype=np.float64).tobytes()).hexdigest()
    assert digest == PAPER_DIGEST


PAPER_DIGEST = "470da49d775697f7b1ecb045719fc9b43d308ad46bb02c074bf194395bbd5747"
"""sha256 of the voltage trace of ``paper`` on ``nominal-gradient``, seed 0 (taken
before the integral variant was added)."""


# ------------------------------------------------------------------ controller
def test_anti_windup_freezes_the_gap_integrator():
    obs = np.tile([0.03, 1.0, 10.0], (200, 1))  # gap far open: the voltage saturates high

    def run(**kw):
        c = IntegralController(G10, bumpless=False, **kw)
        st = None
        for o in obs:
            a, st = c.predict(o[None], state=st)
        return a[0, 0], st[0, 3]

    a_none, xg_none = run(anti_windup="none")
    a_clamp, xg_clamp = run(anti_windup="clamp")
    assert a_none == a_clamp == 1.0
    assert xg_none == pytest.approx(200 * 0.015 * 1e-3)  # integrates every step
    assert xg_clamp < 0.1 * xg_none  # frozen while saturated
    _, xg_lim = run(anti_windup="none", b_int_max=1e-3)
    assert xg_lim == pytest.approx(1e-3 / G10.G_I)  # output held within b_int_max


def test_bumpless_start_holds_a_payload_at_equilibrium():
    sc = SCENARIOS["nominal-gradient"].replace(name="p30", params={"payload": 300.0})
    (r,) = rollout_vector(IntegralController(PAPER_I), sc, [0])
    assert r.termination_reason == ""
    assert abs(np.mean(r.gap[-1000:]) - 0.015) < 2e-4  # integral action: no sag


# ------------------------------------------------------------------ payload survival
@pytest.mark.parametrize("payload", [-0.1, 0.3])
@pytest.mark.parametrize("track", list(SCENARIOS))
@pytest.mark.parametrize("policy", ["paper-i", "paper-i-ftc"])
def test_payload_survival_on_every_nominal_scenario(policy, track, payload):
    sc = SCENARIOS[track].replace(name=f"{track}-{payload}", params={"payload": 1000 * payload})
    recs = rollout_vector(make_policy(policy), sc, [0, 1, 2])
    assert [r.termination_reason for r in recs] == ["", "", ""]
    assert all(r.t[-1] == pytest.approx(5.0) for r in recs)


# ------------------------------------------------------------------ analysis
@pytest.mark.parametrize("time_", an.TIMES)
def test_closed_loop_poles_match_control_feedback(time_):
    for g in (PAPER_I, G10):
        L_o, _ = ai.loop_tfs_integral(g, time=time_)
        ev, stable = ai.poles_integral_batch(g, time=time_)
        assert stable[0] and ev.shape == (1, 6)
        ref = control.feedback(L_o, 1).poles()
        for p in ev[0]:
            assert np.min(np.abs(ref - p)) < 1e-6 * max(1.0, abs(p))


@pytest.mark.parametrize("time_", an.TIMES)
def test_margins_match_python_control(time_):
    designs = np.stack([PAPER_I.as_array(), G10.as_array()])
    m = ai.margins_integral_batch(designs, time=time_)
    for p, x in enumerate(designs):
        g = IntegralGains.from_array(x)
        L_o, L_i = ai.loop_tfs_integral(g, time=time_)
        pm, wgc, _ = margins_reference(L_o, time_, 1e-3)
        _, wgc_i, _ = margins_reference(L_i, time_, 1e-3)
        assert m["pm"][p] == pytest.approx(pm, abs=1e-3)
        assert m["outer_wgc"][p] == pytest.approx(wgc, rel=1e-5)
        assert m["inner_wgc"][p] == pytest.approx(wgc_i, rel=1e-5)
        if time_ == "continuous":
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                _, pm_c, _, _, _, _ = control.stability_margins(control.ss2tf(L_o))
            assert m["pm"][p] == pytest.approx(pm_c, rel=LINALG_RTOL)


def test_rms_match_control_dlyap():
    f = ai.figures_integral_batch(PAPER_I)
    cl = ai.closed_loop_integral(PAPER_I)
    A, Bw = cl.A[0], cl.B_w[0][:, None]
    q = an.DEFAULT_STOCHASTIC_TRACK.intensity / 1e-3
    X = control.dlyap(A, q * Bw @ Bw.T)
    assert f["zddot_rms"][0] == pytest.approx(math.sqrt(cl.c_acc @ X @ cl.c_acc), rel=LINALG_RTOL)
    assert f["gap_rms"][0] == pytest.approx(math.sqrt(X[2, 2]), rel=LINALG_RTOL)
    assert f["i_rms"][0] == pytest.approx(math.sqrt(X[0, 0]), rel=LINALG_RTOL)
    S = np.diag([1.5e-4**2, 0.01**2])
    Xn = control.dlyap(A, cl.B_n[0] @ S @ cl.B_n[0].T)
    un = math.sqrt(cl.C_u[0] @ Xn @ cl.C_u[0] + cl.D_n[0] @ S @ cl.D_n[0])
    assert f["u_noise_rms"][0] == pytest.approx(un, rel=LINALG_RTOL)


def test_deterministic_matches_control_forced_response():
    from maglev_gym.track import step_mean_velocities

    det = ai.deterministic_integral_batch(PAPER_I, return_traces=True)
    sys = ai.closed_loop_integral_ss(PAPER_I)
    t = det["t"]
    w = step_mean_velocities(t, 1e-3, an.DEFAULT_DETERMINISTIC_TRACK)
    u = np.zeros((3, t.size))
    u[0] = w
    r = control.forced_response(sys, t, u)
    y = np.asarray(r.outputs)
    np.testing.assert_allclose(det["gap"][0], y[2], rtol=LINALG_RTOL, atol=norm_atol(y[2]))
    np.testing.assert_allclose(det["u"][0], y[3], rtol=LINALG_RTOL, atol=norm_atol(y[3]))
    # the integral removes the gradient's steady gap offset
    assert abs(det["gap"][0, -1]) < 1e-5


def test_zero_integral_figures_equal_the_cascade():
    g0 = IntegralGains.from_cascade(PAPER_GAINS, 0.0)
    m0, m1 = an.margins_batch(PAPER_GAINS), ai.margins_integral_batch(g0)
    for k in ("pm", "outer_wgc", "inner_wgc", "outer_bw3db", "inner_bw3db"):
        np.testing.assert_allclose(m1[k], m0[k], rtol=LINALG_RTOL)


# ------------------------------------------------------------------ tuner
def test_integral_problem_small_run(tmp_path):
    from baselines.tuning.integral_problem import IntegralProblem, main

    pr = IntegralProblem(preset="no-inner-bandwidth")
    assert pr.n_var == 6 and list(pr.active_constraints).count("u_noise_rms") == 1
    assert "inner_bandwidth_low" not in pr.active_constraints
    row = pr.rows(pr.x_from_gains(PAPER_I))[0]
    assert row["feasible"] and row["G_I"] == pytest.approx(PAPER_I.G_I)
    assert row["met_u_noise_rms"]
    summary = main(["--pop", "8", "--gen", "2", "--out", str(tmp_path), "--quiet"])
    assert summary["n_gen"] == 2
    sel = json.loads((tmp_path / "selected.json").read_text())
    assert load_integral_gains(tmp_path / "selected.json") == IntegralGains.from_dict(sel["gains"])


def test_tune_controller_i_subcommand(tmp_path):
    from baselines.tune import main

    summary = main(["controller-i", "--pop", "8", "--gen", "2", "--out", str(tmp_path),
                    "--quiet"])
    assert summary["kind"] == "controller-i" and summary["n_gen"] == 2
    sel = json.loads((tmp_path / "selected.json").read_text())
    assert sel["provenance"]["command"].startswith("python -m baselines.tune controller-i")
    assert sel["provenance"]["problem"]["preset"] == "no-inner-bandwidth"
