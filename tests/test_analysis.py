"""Tests of baselines.analysis: batched figures against python-control / independent checks."""

from __future__ import annotations

import math
import time
import warnings

import control
import numpy as np
import pytest
import scipy.linalg
import scipy.signal
from tolerances import LINALG_RTOL, norm_atol

from baselines import analysis as an
from baselines.analysis import deterministic
from baselines.controllers import PAPER_GAINS, ClassicalGains
from maglev_gym.linear import linear_model
from maglev_gym.sensors import SensorSpec

RNG = np.random.default_rng(0)
DESIGNS = PAPER_GAINS.as_array() * np.exp(RNG.normal(0, 0.15, (6, 5)))


@pytest.fixture(scope="module")
def paper_figures():
    return {t: an.analyse(PAPER_GAINS, time=t) for t in an.TIMES}


def test_open_loop_has_one_rhp_pole():
    poles = linear_model().poles()
    assert np.sum(poles.real > 0) == 1


@pytest.mark.parametrize("time_", an.TIMES)
def test_paper_closed_loop_stable(time_):
    ev, stable = an.poles_batch(PAPER_GAINS, time=time_)
    assert stable[0] and ev.shape == (1, 5)


def test_closed_loop_poles_match_control_feedback():
    """Continuous closed-loop poles equal those of control.feedback of the loop."""
    L_o, _ = an.loop_tfs(PAPER_GAINS, time="continuous")
    ev, _ = an.poles_batch(PAPER_GAINS, time="continuous")
    ref = control.feedback(L_o, 1).poles()
    ref = ref[np.argsort(ref.real)]
    got = np.sort_complex(ev[0])
    for p in got:  # every closed-loop pole appears in the (possibly non-minimal) reference
        assert np.min(np.abs(ref - p)) < 1e-6 * max(1.0, abs(p))


def test_scalar_lyapunov_closed_form():
    a, q = 3.0, 0.7
    X = an.lyap_batch(np.array([[[-a]]]), np.array([[q]]), discrete=False)
    assert X[0, 0, 0] == pytest.approx(q / (2 * a))
    X = an.lyap_batch(np.array([[[0.6]]]), np.array([[q]]), discrete=True)
    assert X[0, 0, 0] == pytest.approx(q / (1 - 0.36))


def test_lyap_batch_matches_scipy_and_control():
    cl = an.closed_loop(DESIGNS, time="continuous")
    Q = np.einsum("pi,pj->pij", cl.B_w, cl.B_w)
    X = an.lyap_batch(cl.A, Q, discrete=False)
    for p in range(len(DESIGNS)):
        ref = scipy.linalg.solve_continuous_lyapunov(cl.A[p], -Q[p])
        np.testing.assert_allclose(X[p], ref, rtol=LINALG_RTOL, atol=norm_atol(ref))
        np.testing.assert_allclose(X[p], control.lyap(cl.A[p], Q[p]), rtol=LINALG_RTOL,
                                   atol=norm_atol(ref))
    cld = an.closed_loop(DESIGNS, time="discrete")
    Qd = np.einsum("pi,pj->pij", cld.B_w, cld.B_w)
    Xd = an.lyap_batch(cld.A, Qd, discrete=True)
    for p in range(len(DESIGNS)):
        ref = control.dlyap(cld.A[p], Qd[p])
        np.testing.assert_allclose(Xd[p], ref, rtol=LINALG_RTOL, atol=norm_atol(ref))


def _simulate(cl, b, c, w, d=None):
    """Simulate one design x+ = A x + b w, y = c x (+ d w) with the numba kernel."""
    gap = np.empty((1, w.size))
    y = np.empty((1, w.size))
    deterministic._simulate_batch(cl.A[:1].copy(), b[None].copy(), c[None].copy(), w, gap, y)
    return y[0, 2000:] + (0.0 if d is None else d * w[2000:])


def test_stochastic_rms_matches_simulation():
    """Discrete Lyapunov RMS equals a long white-noise simulation within a few %."""
    dt = 1e-3
    n = 1_000_000
    cl = an.closed_loop(PAPER_GAINS, dt=dt)
    rng = np.random.default_rng(5)
    q = an.DEFAULT_STOCHASTIC_TRACK.intensity
    s = SensorSpec()
    w = rng.normal(0, np.sqrt(q / dt), n)
    r = an.stochastic_rms_batch(PAPER_GAINS, dt=dt)
    assert np.std(_simulate(cl, cl.B_w[0], np.eye(5)[0], w)) == pytest.approx(r["i_rms"][0],
                                                                              rel=0.03)
    assert np.std(_simulate(cl, cl.B_w[0], cl.c_acc, w)) == pytest.approx(r["zddot_rms"][0],
                                                                          rel=0.03)
    assert np.std(_simulate(cl, cl.B_w[0], np.eye(5)[2], w)) == pytest.approx(r["gap_rms"][0],
                                                                              rel=0.03)
    ng = rng.normal(0, s.gap_noise, n)
    nb = rng.normal(0, s.flux_noise, n)
    ug = _simulate(cl, cl.B_n[0, :, 0], cl.C_u[0], ng, cl.D_n[0, 0])
    ub = _simulate(cl, cl.B_n[0, :, 1], cl.C_u[0], nb, cl.D_n[0, 1])
    assert np.std(ug + ub) == pytest.approx(an.noise_rms_batch(PAPER_GAINS, dt=dt)[0], rel=0.03)
    # and the closed_loop_ss wrapper (python-control) agrees on a shorter run
    sys = an.closed_loop_ss(PAPER_GAINS, dt=dt)
    U = np.zeros((3, 20000))
    U[0] = w[:20000]
    y = control.forced_response(sys, np.arange(20000) * dt, U).outputs
    np.testing.assert_allclose(y[2, 2000:], _simulate(cl, cl.B_w[0], np.eye(5)[2], w[:20000]),
                               rtol=LINALG_RTOL, atol=norm_atol(y[2]))


def test_continuous_and_discrete_figures_close():
    for fn in (an.stochastic_rms_batch,):
        c = fn(PAPER_GAINS, time="continuous")
        d = fn(PAPER_GAINS, time="discrete")
        for k in ("i_rms", "gap_rms", "zddot_rms"):
            assert d[k][0] == pytest.approx(c[k][0], rel=0.05), k
    c = an.noise_rms_batch(PAPER_GAINS, time="continuous")
    d = an.noise_rms_batch(PAPER_GAINS, time="discrete")
    assert d[0] == pytest.approx(c[0], rel=0.15)
    mc = an.margins_batch(PAPER_GAINS, time="continuous")
    md = an.margins_batch(PAPER_GAINS, time="discrete")
    for k in ("pm", "outer_wgc", "inner_wgc"):
        assert md[k][0] == pytest.approx(mc[k][0], rel=0.02), k


def test_margins_batch_equals_stability_margins_continuous():
    m = an.margins_batch(DESIGNS, time="continuous")
    for p, x in enumerate(DESIGNS):
        g = ClassicalGains.from_array(x)
        L_o, L_i = an.loop_tfs(g, time="continuous")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _, pm, _, _, wgc, _ = control.stability_margins(control.ss2tf(L_o))
            _, _, _, _, wgc_i, _ = control.stability_margins(control.ss2tf(L_i))
            # every crossing, so the check does not depend on which one the library picks
            gms, _, _, wpcs, _, _ = control.stability_margins(control.ss2tf(L_o), returnall=True)
        assert m["pm"][p] == pytest.approx(pm, rel=LINALG_RTOL)
        assert m["outer_wgc"][p] == pytest.approx(wgc, rel=LINALG_RTOL)
        assert m["inner_wgc"][p] == pytest.approx(wgc_i, rel=LINALG_RTOL)
        gms, wpcs = np.atleast_1d(gms), np.atleast_1d(wpcs)
        for side in ("upper", "lower"):
            k, wpc = m[f"gm_{side}"][p], m[f"outer_wpc_{side}"][p]
            if np.isfinite(k) and k > 0:
                j = np.argmin(np.abs(np.log(gms / k)))
                assert gms[j] == pytest.approx(k, rel=1e-6), side
                assert wpcs[j] == pytest.approx(wpc, rel=1e-6), side


@pytest.mark.parametrize("time_", an.TIMES)
def test_gain_margins_equal_closed_loop_pole_scan(time_):
    """gm_lower/gm_upper are where a closed-loop pole crosses the boundary (pole scan)."""
    designs = np.vstack([PAPER_GAINS.as_array(), DESIGNS])
    m = an.margins_batch(designs, time=time_)
    _, stable = an.poles_batch(designs, time=time_)
    for p, x in enumerate(designs):
        ref = an.gain_margins_scan(ClassicalGains.from_array(x), time=time_)
        assert ref["stable"] == stable[p]
        if not stable[p]:
            assert np.isnan(m["gm_lower"][p]) and np.isnan(m["gm_upper"][p])
            continue
        for side in ("lower", "upper"):
            got, want = m[f"gm_{side}"][p], ref[f"gm_{side}"]
            if want in (0.0, math.inf):
                assert got == want, (p, side)
            else:
                assert got == pytest.approx(want, rel=1e-6), (p, side)


@pytest.mark.parametrize("time_", an.TIMES)
def test_gain_margins_paper_conditionally_stable(time_):
    """The published outer loop: stable only for k in (gm_lower, gm_upper); a pole sits
    on the boundary at each end, at the phase-crossover frequency."""
    m = an.margins_batch(PAPER_GAINS, time=time_)
    lo, hi = m["gm_lower"][0], m["gm_upper"][0]
    assert 0 < lo < 1 < hi < np.inf
    L_o, _ = an.loop_tfs(PAPER_GAINS, time=time_)
    A, B, C, D = (np.asarray(v) for v in (L_o.A, L_o.B, L_o.C, L_o.D))

    def poles(k):
        return np.linalg.eigvals(A - k * B @ C / (1 + k * D[0, 0]))

    def margin(ev):  # > 0 stable
        return (1 - np.abs(ev).max()) if time_ == "discrete" else -ev.real.max()

    for k in (lo * 1.01, 1.0, hi / 1.01):
        assert margin(poles(k)) > 0, k
    for k in (lo / 1.01, hi * 1.01):
        assert margin(poles(k)) < 0, k
    for k, wpc in ((lo, m["outer_wpc_lower"][0]), (hi, m["outer_wpc_upper"][0])):
        ev = poles(k)
        if time_ == "discrete":
            z = ev[np.argmin(np.abs(np.abs(ev) - 1))]
            assert abs(z) == pytest.approx(1, abs=LINALG_RTOL)
            assert abs(np.angle(z)) == pytest.approx(wpc * 1e-3, rel=1e-5)
        else:
            s_ = ev[np.argmin(np.abs(ev.real))]
            assert abs(s_.real) < 1e-6 * abs(s_)
            assert abs(s_.imag) == pytest.approx(wpc, rel=1e-5)


def test_bw3db_matches_control_bandwidth_when_dc_gain_is_one():
    """The gap-fixed inner loop's T has unit DC gain: equal to control.bandwidth."""
    m = an.margins_batch(PAPER_GAINS, time="continuous", inner_hold="gap_fixed")
    _, L_i = an.loop_tfs(PAPER_GAINS, time="continuous", inner_hold="gap_fixed")
    bi = control.bandwidth(control.feedback(L_i, 1))
    assert m["inner_bw3db"][0] == pytest.approx(bi, rel=2e-3)


@pytest.mark.parametrize("time_", an.TIMES)
def test_analyse_reference_equals_batch(paper_figures, time_):
    f = paper_figures[time_]
    m = an.margins_batch(PAPER_GAINS, time=time_)
    for k in ("pm", "gm_lower", "gm_upper", "outer_wgc", "inner_wgc", "outer_bw3db_hz",
              "inner_bw3db_hz"):
        assert m[k][0] == pytest.approx(f[k], rel=1e-5), k
    r = an.stochastic_rms_batch(PAPER_GAINS, time=time_)
    for k in ("zddot_rms", "i_rms", "gap_rms"):
        assert r[k][0] == pytest.approx(f[k], rel=LINALG_RTOL), k
    assert an.noise_rms_batch(PAPER_GAINS, time=time_)[0] == pytest.approx(f["u_noise_rms"],
                                                                           rel=LINALG_RTOL)
    assert f["stable"]


def test_deterministic_batch_equals_dlsim():
    det = an.deterministic_batch(DESIGNS[:3], return_traces=True)
    cl = an.closed_loop(DESIGNS[:3])
    t = det["t"]
    w = deterministic._step_mean_velocity(t, 1e-3, an.DEFAULT_DETERMINISTIC_TRACK)
    for p in range(3):
        C = np.vstack([np.eye(5)[2], cl.C_u[p]])
        _, y, _ = scipy.signal.dlsim((cl.A[p], cl.B_w[p][:, None], C, np.zeros((2, 1)), 1e-3),
                                     w, t=t)
        for got, ref in ((det["gap"][p], y[:, 0]), (det["u"][p], y[:, 1])):
            np.testing.assert_allclose(got, ref, rtol=LINALG_RTOL, atol=norm_atol(ref))
        assert det["gap_peak"][p] == pytest.approx(np.abs(y[:, 0]).max(), rel=LINALG_RTOL)


def test_deterministic_continuous_close_to_discrete(paper_figures):
    c, d = paper_figures["continuous"], paper_figures["discrete"]
    for k in ("gap_peak", "u_peak", "settling_time"):
        assert d[k] == pytest.approx(c[k], rel=0.03), k


def test_requirements_check(paper_figures):
    f = paper_figures["discrete"]
    res = an.check_requirements(f)
    assert set(res) == {"zddot_rms", "gap_rms", "gap_peak", "u_peak", "settling_time",
                        "phase_margin", "inner_bandwidth", "outer_bandwidth"}
    assert res["phase_margin"][2]
    assert not res["inner_bandwidth"][2]  # the published controller's flux loop is slower
    r3 = an.check_requirements(f, an.Requirements(bandwidth_measure="-3dB",
                                                  bandwidth_unit="rad/s"))
    assert r3["inner_bandwidth"][0] == pytest.approx(f["inner_bw3db_hz"] * 2 * np.pi)
    batch = an.check_requirements(an.figures_batch(DESIGNS))
    assert batch["gap_rms"][2].shape == (len(DESIGNS),)
    with pytest.raises(an.AnalysisError, match="bandwidth_measure"):
        an.Requirements(bandwidth_measure="peak")


def test_unstable_design_gets_inf():
    bad = np.array([[1.0, 1.0, 0.01, 1.0, 0.01]])
    _, stable = an.poles_batch(bad)
    assert not stable[0]
    assert np.isinf(an.stochastic_rms_batch(bad)["zddot_rms"][0])
    assert np.isinf(an.noise_rms_batch(bad)[0])
    assert np.isinf(an.deterministic_batch(bad)["gap_peak"][0])


def test_bad_arguments():
    with pytest.raises(an.AnalysisError, match="time"):
        an.closed_loop(PAPER_GAINS, time="hybrid")
    with pytest.raises(an.AnalysisError, match="inner_hold"):
        an.margins_batch(PAPER_GAINS, inner_hold="half")


def test_population_figures_fast():
    pop = PAPER_GAINS.as_array() * np.exp(RNG.normal(0, 0.2, (70, 5)))
    an.figures_batch(pop)
    t = time.perf_counter()
    f = an.figures_batch(pop)
    assert time.perf_counter() - t < 1.0  # ~0.08 s on a desktop core
    assert f["pm"].shape == (70,)


@pytest.mark.parametrize("hold", ["closed", "gap_fixed"])
def test_inner_hold_reference_equals_batch(hold):
    """The python-control reference and the batched loops agree for every inner_hold."""
    m = an.margins_batch(PAPER_GAINS, time="continuous", inner_hold=hold)
    f = an.analyse(PAPER_GAINS, time="continuous", inner_hold=hold)
    assert m["inner_wgc"][0] == pytest.approx(f["inner_wgc"], rel=1e-6)
