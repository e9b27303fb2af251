"""Tests of the NSGA-II tuning (baselines.tuning, baselines.tune): small budgets."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest
from tolerances import LINALG_RTOL, norm_atol

from baselines import analysis as an
from baselines.analysis import deterministic
from baselines.controllers import PAPER_GAINS, load_controller
from baselines.kalman import SteadyStateKalman, default_W
from baselines.tuning.algorithm import optimise
from baselines.tuning.controller_problem import (
    CONSTRAINT_NAMES,
    ControllerProblem,
    TuningError,
    published_row,
)
from baselines.tuning.kalman_problem import KalmanProblem, kalman_gains_batch
from baselines.tuning.selection import hypervolume


@pytest.fixture(scope="module")
def cproblem() -> ControllerProblem:
    return ControllerProblem()


@pytest.fixture(scope="module")
def kproblem() -> KalmanProblem:
    return KalmanProblem()


# ------------------------------------------------------------------ controller problem
def test_constraints_agree_with_check_requirements(cproblem):
    rng = np.random.default_rng(3)
    x = rng.uniform(cproblem.xl, cproblem.xu, (60, 5))
    x[0] = cproblem.x_from_gains(PAPER_GAINS)[0]
    figs = cproblem.figures(x)
    req = an.check_requirements(figs, cproblem.requirements)
    G = figs["G_all"]
    col = {n: j for j, n in enumerate(CONSTRAINT_NAMES)}
    np.testing.assert_array_equal(G[:, col["stability"]] <= 0, figs["stable"])
    for name in ("zddot_rms", "gap_rms", "gap_peak", "u_peak", "settling_time"):
        np.testing.assert_array_equal(G[:, col[name]] <= 0, req[name][2], err_msg=name)
    for name in ("phase_margin", "inner_bandwidth"):
        both = (G[:, col[name + "_low"]] <= 0) & (G[:, col[name + "_high"]] <= 0)
        np.testing.assert_array_equal(both, req[name][2], err_msg=name)
    np.testing.assert_array_equal(G[:, col["outer_bandwidth"]] <= 0, req["outer_bandwidth"][2])


def test_published_misses_only_inner_bandwidth(cproblem):
    row = published_row(cproblem)
    misses = [k[4:] for k, v in row.items() if k.startswith("met_") and not v]
    assert misses == ["inner_bandwidth"]
    assert row["inner_crossover_hz"] == pytest.approx(17.59, abs=0.05)
    assert not row["feasible"]
    relaxed = ControllerProblem(preset="no-inner-bandwidth")
    assert published_row(relaxed)["feasible"]
    assert relaxed.n_ieq_constr == cproblem.n_ieq_constr - 2


def test_bad_configuration_raises():
    with pytest.raises(TuningError, match="preset"):
        ControllerProblem(preset="loose")
    with pytest.raises(TuningError, match="dt"):
        ControllerProblem(dt=0.0)
    with pytest.raises(TuningError, match="bounds"):
        ControllerProblem(bounds={"G_i": (1.0, 2.0)})
    with pytest.raises(TuningError, match="noise_scale"):
        KalmanProblem(noise_scale=-1.0)


def test_same_seed_same_front_and_feasible(cproblem):
    a = optimise(cproblem, 12, 5, seed=7)
    b = optimise(cproblem, 12, 5, seed=7)
    np.testing.assert_array_equal(a.X, b.X)
    np.testing.assert_array_equal(a.F, b.F)
    assert a.n_gen == 5 and a.n_eval <= 12 * 5
    c = optimise(cproblem, 12, 5, seed=8)
    assert not np.array_equal(a.pop_X, c.pop_X)


def test_front_meets_all_constraints_small_budget():
    # seeded with the published design, which meets every bound but the inner bandwidth
    pr = ControllerProblem(preset="no-inner-bandwidth")
    res = optimise(pr, 12, 5, seed=0, initial_x=pr.x_from_gains(PAPER_GAINS))
    assert res.feasible.all()
    rows = pr.rows(res.X)
    for r in rows:
        assert r["stable"]
        for k, v in r.items():
            if k.startswith("met_") and k != "met_inner_bandwidth":
                assert v, (k, r)


def test_resume_equals_straight_run(tmp_path, cproblem):
    straight = optimise(cproblem, 12, 6, seed=3, checkpoint=tmp_path / "a" / "ck.pkl")
    ck = tmp_path / "b" / "ck.pkl"

    class Stop(Exception):
        pass

    def kill_after_3(st):
        if st["gen"] == 3:
            raise Stop  # like a kill between generations: checkpoint 3 is on disk

    with pytest.raises(Stop):
        optimise(cproblem, 12, 6, seed=3, checkpoint=ck, progress=kill_after_3)
    resumed = optimise(cproblem, 12, 6, seed=3, checkpoint=ck, resume=True)
    assert resumed.resumed_from == 3 and resumed.n_gen == 6
    np.testing.assert_array_equal(straight.X, resumed.X)
    np.testing.assert_array_equal(straight.F, resumed.F)
    np.testing.assert_array_equal(straight.pop_X, resumed.pop_X)
    # a checkpoint of another run is refused
    with pytest.raises(TuningError, match="another run"):
        optimise(cproblem, 12, 6, seed=4, checkpoint=ck, resume=True)


def test_hypervolume_normalised():
    raw, n = hypervolume(np.array([[0.5, 0.5]]), np.array([2.0, 4.0]))
    assert n == pytest.approx(0.75 * 0.875)
    assert raw == pytest.approx(n * 8.0)
    assert hypervolume(np.array([[3.0, 0.1]]), np.array([2.0, 4.0])) == (0.0, 0.0)


# ---------------------------------------------------------------------- kalman problem
def test_kalman_gain_matches_steady_state_kalman():
    W = np.array([[40.3, 1e-5, 1e-4], [1e-3, 10.0, 1e-9]])
    K, ok = kalman_gains_batch(W)
    assert ok.all()
    for j in range(2):
        ref = SteadyStateKalman(W=np.diag(W[j])).K
        np.testing.assert_allclose(K[j], ref, rtol=1e-6, atol=1e-12)


def _simulate_full_loop(kp: KalmanProblem, W: np.ndarray, n: int, noise: bool, seed: int):
    """Linear discrete loop (paper controller on the measured gap) with the real
    SteadyStateKalman fed current, flux and the applied voltage."""
    p = kp.params
    cl = an.closed_loop(kp.gains, p, kp.dt)
    kf = SteadyStateKalman(p, kp.dt, W=np.diag(W), V=kp.V)
    rng = np.random.default_rng(seed)
    s = kp.sensors
    X = np.zeros(5)
    xh = np.zeros((1, 3))
    gap = np.empty(n)
    est = np.empty(n)
    if noise:
        w = rng.normal(0.0, np.sqrt(kp.q / kp.dt), n)
    else:
        w = deterministic._step_mean_velocity(np.arange(n) * kp.dt, kp.dt, kp.deterministic_track)
    u_prev = p.u_o
    for k in range(n):
        ng, nb, ni = (rng.normal(0, [s.gap_noise, s.flux_noise, s.current_noise])
                      if noise else (0.0, 0.0, 0.0))
        i, b = X[0], p.K_i * X[0] - p.K_g * X[2]
        if k > 0:
            obs = np.array([[p.G_o + X[2] + ng, p.B_o + b + nb, p.I_o + i + ni]])
            xh = kf.step(xh, obs, u_prev)
        gap[k], est[k] = X[2], xh[0, 2]
        nvec = np.array([ng, nb])
        u_prev = p.u_o + cl.C_u[0] @ X + cl.D_n[0] @ nvec
        X = cl.A[0] @ X + cl.B_w[0] * w[k] + cl.B_n[0] @ nvec
    return gap, est


def test_kalman_deterministic_iae_matches_full_loop(kproblem):
    W = np.array([1e-3, 10.0, 1e-9])
    figs = kproblem.figures(kproblem.x_from_W(W))
    gap, est = _simulate_full_loop(kproblem, W, kproblem.t.size, noise=False, seed=0)
    np.testing.assert_allclose(gap, kproblem.gap_det, rtol=LINALG_RTOL, atol=norm_atol(gap))
    ref = np.abs(gap - est).sum() / np.abs(gap).sum()
    assert figs["det_iae"][0] == pytest.approx(ref, rel=1e-6)


def test_kalman_stochastic_iae_matches_simulated_history(kproblem):
    W = default_W()
    figs = kproblem.figures(kproblem.x_from_W(W))
    gap, est = _simulate_full_loop(kproblem, np.diag(W), 40000, noise=True, seed=1)
    m = slice(2000, None)
    # the estimation error is fast: its RMS over 38 s is within ~1 % of the exact value
    assert figs["sto_err_rms"][0] == pytest.approx(np.std(gap[m] - est[m]), rel=0.03)
    # the gap is slow (a few Hz): its 38 s RMS scatters by ~8 % from seed to seed
    ref = np.abs(gap[m] - est[m]).sum() / np.abs(gap[m]).sum()
    assert figs["sto_iae"][0] == pytest.approx(ref, rel=0.15)


def test_kalman_small_run(kproblem):
    res = optimise(kproblem, 10, 4, seed=0)
    rows = kproblem.rows(res.X)
    assert rows and all(np.isfinite(r["sto_iae"]) for r in rows)
    # the stochastic 5 % bound is out of reach with the env's sensor noise (V):
    # the least-infeasible design is reported
    assert min(r["sto_iae"] for r in rows) > 0.05


def test_kalman_feasible_with_halved_noise():
    kp = KalmanProblem(noise_scale=0.5)
    res = optimise(kp, 12, 6, seed=0, initial_x=kp.x_from_W([1e-12, 100.0, 1e-16]))
    rows = kp.rows(res.X)
    assert res.feasible.any()
    for r in (r for r in rows if r["feasible"]):
        assert r["det_iae"] < 0.05 and r["sto_iae"] < 0.05


# -------------------------------------------------------------------------------- CLI
def test_cli_outputs(tmp_path):
    from baselines.tune import main

    out = tmp_path / "c"
    summary = main(["controller", "--pop", "12", "--gen", "3", "--seed", "1", "--out", str(out),
                    "--requirements", "no-inner-bandwidth", "--seed-published", "--quiet"])
    for f in ("pareto.csv", "pareto.json", "selected.json", "hypervolume.json", "front.png",
              "history.json", "checkpoint.pkl", "config.json"):
        assert (out / f).is_file(), f
    sel = json.loads((out / "selected.json").read_text())
    ctrl = load_controller(out / "selected.json")
    assert ctrl.gains.to_dict() == sel["gains"]
    assert sel["feasible"]
    assert sel["zddot_rms"] <= sel["published"]["zddot_rms"] * (1 + LINALG_RTOL)
    hv = json.loads((out / "hypervolume.json").read_text())
    assert hv["ref_point"] == [10.0, 0.5, 300.0] and 0 < hv["hypervolume_normalised"] < 1
    assert summary["n_gen"] == 3
    # resume to 4 generations
    s2 = main(["controller", "--pop", "12", "--gen", "4", "--seed", "1", "--out", str(out),
               "--requirements", "no-inner-bandwidth", "--seed-published", "--quiet",
               "--resume"])
    assert s2["resumed_from"] == 3 and s2["n_gen"] == 4

    kout = tmp_path / "k"
    main(["kalman", "--pop", "8", "--gen", "2", "--out", str(kout), "--quiet"])
    ksel = json.loads((kout / "selected.json").read_text())
    assert len(ksel["W"]) == 3 and "sto_iae" in ksel and (kout / "front.png").is_file()


@pytest.mark.slow
def test_cli_killed_and_resumed(tmp_path):
    """A real SIGKILL mid-run, then --resume: same front as a straight run."""
    args = ["--pop", "20", "--gen", "40", "--seed", "5", "--quiet"]
    a, b = tmp_path / "a", tmp_path / "b"
    cmd = [sys.executable, "-m", "baselines.tune", "controller"]
    subprocess.run(cmd + args + ["--out", str(a)], check=True)
    proc = subprocess.Popen(cmd + args + ["--out", str(b)])
    ck = b / "checkpoint.pkl"
    t0 = time.time()
    while not ck.exists() and time.time() - t0 < 60:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.kill()
    proc.wait()
    subprocess.run(cmd + args + ["--out", str(b), "--resume"], check=True)
    pa = json.loads((a / "pareto.json").read_text())["designs"]
    pb = json.loads((b / "pareto.json").read_text())["designs"]
    assert [r["x"] for r in pa] == [r["x"] for r in pb]


@pytest.mark.slow
def test_full_budget_controller_under_spec(tmp_path):
    # with the 25 V noise bound the spec preset has no feasible design: only the inner
    # bandwidth bound is missed (about 28 Hz reachable); without it the front is feasible
    pr = ControllerProblem()
    res = optimise(pr, 70, 300, seed=0)
    assert not res.feasible.any()
    for r in pr.rows(res.X):
        assert [n for n in CONSTRAINT_NAMES if r[f"G_{n}"] > 0] == ["inner_bandwidth_low"]
        assert r["u_noise_rms"] < 25.0 and 20.0 < r["inner_crossover_hz"] < 50.0
    relaxed = ControllerProblem(preset="no-inner-bandwidth")
    res = optimise(relaxed, 70, 300, seed=0)
    assert res.feasible.all()
    rows = relaxed.rows(res.X)
    assert all(r["met_u_noise_rms"] for r in rows)
    best = min(r["zddot_rms"] for r in rows)
    assert best <= published_row(relaxed)["zddot_rms"]


def test_plot_estimate_failure_writes_png(tmp_path):
    from baselines.kalman import SteadyStateKalman
    from baselines.tuning.validation import plot_estimate_failure

    path = plot_estimate_failure({"default W": SteadyStateKalman()}, tmp_path / "est.png")
    assert path.exists() and path.stat().st_size > 10_000
    assert not list(tmp_path.glob(".*tmp*"))  # written atomically, nothing left over


# --------------------------------------------- modules by job, run.py a re-export
@pytest.mark.parametrize("module", ["algorithm", "selection", "outputs", "validation"])
def test_tuning_modules_by_job_and_run_reexports_them(module):
    import importlib

    from baselines.tuning import run

    mod = importlib.import_module(f"baselines.tuning.{module}")
    for name in mod.__all__:
        assert getattr(run, name) is getattr(mod, name), name


def test_checkpoint_of_the_former_module_still_loads(tmp_path, cproblem, monkeypatch):
    """Checkpoints written before the split pickled ``baselines.tuning.run._SeededSampling``:
    they load and resume to the straight run's front."""
    from baselines.tuning import algorithm, run
    from baselines.tuning.algorithm import CHECKPOINT

    assert run._SeededSampling is algorithm._SeededSampling is algorithm.SeededSampling
    x0 = cproblem.x_from_gains(PAPER_GAINS)
    ck = tmp_path / CHECKPOINT
    cls = algorithm.SeededSampling
    try:  # pickle the class under its former module and name
        cls.__module__, cls.__qualname__ = "baselines.tuning.run", "_SeededSampling"
        optimise(cproblem, 8, 1, seed=0, checkpoint=ck, initial_x=x0)
    finally:
        cls.__module__, cls.__qualname__ = "baselines.tuning.algorithm", "SeededSampling"
    assert b"baselines.tuning.run" in ck.read_bytes() and b"_SeededSampling" in ck.read_bytes()
    resumed = optimise(cproblem, 8, 2, seed=0, checkpoint=ck, resume=True, initial_x=x0)
    straight = optimise(cproblem, 8, 2, seed=0, initial_x=x0)
    assert resumed.resumed_from == 1
    np.testing.assert_array_equal(resumed.F, straight.F)


def test_linear_with_noise_is_the_analysis_figure_with_the_track(cproblem):
    """One home for the linear sensor-noise RMS (analysis.sensor_noise_rms_batch): with the
    rough track it adds the rail-only figures in variance; its u is noise_rms_batch."""
    from baselines.tuning.validation import linear_with_noise

    c = cproblem.config
    g = np.stack([PAPER_GAINS.as_array(), PAPER_GAINS.as_array() * [1.2, 1.0, 0.9, 1.0, 1.1]])
    both = linear_with_noise(g, cproblem)
    rail = an.stochastic_rms_batch(g, cproblem.params, c.dt, cproblem.stochastic_track,
                                   "discrete", c.method)
    noise = an.sensor_noise_rms_batch(g, cproblem.params, c.dt, cproblem.sensors, "discrete",
                                      c.method)
    assert set(both) == {"zddot_rms", "i_rms", "gap_rms"}
    for k, v in both.items():
        np.testing.assert_allclose(v, np.hypot(rail[k], noise[k]), rtol=LINALG_RTOL, err_msg=k)
    np.testing.assert_allclose(noise["u_rms"], an.noise_rms_batch(
        g, cproblem.params, c.dt, cproblem.sensors, "discrete", c.method), rtol=LINALG_RTOL)
