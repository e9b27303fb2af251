"""Tests of the baseline report generator (:mod:`baselines.report`) on a tiny budget."""

from __future__ import annotations

import importlib
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from tolerances import LINALG_RTOL

from baselines import report
from baselines.analysis import Requirements, analyse, check_requirements, noise_rms_batch
from baselines.controllers import PAPER_GAINS
from baselines.report.markdown import fmt_num
from maglev_gym.evaluation import make_policy
from maglev_gym.evaluation.evaluate import NOISELESS, evaluate
from maglev_gym.evaluation.metrics import window_rms

SEEDS = 2
SCENARIOS = ["nominal-rough", "paper-gap-failure-rough"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One tiny CLI run: (markdown on stdout, data, paths)."""
    d = tmp_path_factory.mktemp("report")
    out, js = d / "sub" / "report.md", d / "report.json"
    md, data = report.main(["--seeds", str(SEEDS), "--fa-seeds", "2", "--scenarios", *SCENARIOS,
                            "--vector", "--out", str(out), "--json", str(js),
                            "--predict-calls", "50", "--predict-repeats", "2"])
    return md, data, out, js


@pytest.fixture(scope="module")
def linear():
    return analyse(PAPER_GAINS)


def _row(data, key):
    (row,) = [r for r in data["reproduction"] if r["key"] == key]
    return row


def _md_row(md, label):
    lines = [ln for ln in md.splitlines() if ln.startswith(f"| {label} |")]
    assert len(lines) == 1, (label, lines)
    return [c.strip() for c in lines[0].strip("|").split("|")]


def test_files_written_and_json_valid(run):
    md, data, out, js = run
    assert out.read_text() == md
    loaded = json.loads(js.read_text())  # strict JSON (no NaN)
    assert loaded["markdown"] == md
    cfg = loaded["config"]
    assert cfg["n_seeds"] == SEEDS and cfg["seeds"] == [0, SEEDS - 1]
    assert cfg["scenarios"] == SCENARIOS and cfg["vector"] is True
    for k in ("numpy", "gymnasium", "python"):
        assert cfg["versions"][k]
    assert cfg["date"] and cfg["wall_s"] > 0
    assert cfg["argv"][:3] == ["python", "-m", "baselines.report"]
    assert not list(out.parent.glob(".*.tmp"))


def test_sections_present(run):
    md = run[0]
    for title in ("### 1. Reproduction", "### 2. Linear vs nonlinear", "### 3. Fault tolerance",
                  "### 4. Whole catalogue", "### 5. predict() cost"):
        assert title in md
    for label in ("RMS vertical acceleration (ride quality)", "RMS air-gap variation",
                  "peak air-gap deviation", "settling time", "outer (gap) loop phase margin",
                  "inner (flux) loop bandwidth (crossover)",
                  "outer (gap) loop bandwidth (crossover)", "all Table I limits met",
                  "RMS control voltage from sensor noise (u_noise_rms)"):
        _md_row(md, label)


def test_linear_column_equals_analyse(run, linear):
    md, data, _, _ = run
    for key, label, scale in (("zddot_rms", "RMS vertical acceleration (ride quality)", 1.0),
                              ("gap_peak", "peak air-gap deviation", 1e3),
                              ("pm", "outer (gap) loop phase margin", 1.0),
                              ("inner_crossover_hz", "inner (flux) loop bandwidth (crossover)",
                               1.0),
                              ("u_noise_rms", "RMS control voltage from sensor noise "
                               "(u_noise_rms)", 1.0)):
        row = _row(data, key)
        assert row["linear"] == pytest.approx(linear[key], rel=LINALG_RTOL)
        assert _md_row(md, label)[4] == fmt_num(linear[key] * scale)
    assert data["linear"]["zddot_rms"] == pytest.approx(linear["zddot_rms"], rel=LINALG_RTOL)


def test_met_flags_follow_check_requirements(run, linear):
    _, data, _, _ = run
    seeds = list(range(SEEDS))
    pol = make_policy("paper")
    rough, _ = evaluate(pol, "nominal-rough", seeds, vector=True)
    grad, _ = evaluate(pol, "nominal-gradient", seeds, vector=True)
    figs = {k: linear[k] for k in ("pm", "inner_crossover_hz", "outer_crossover_hz",
                                   "inner_bw3db_hz", "outer_bw3db_hz")}
    figs.update({k: rough["metrics"][k] for k in ("zddot_rms", "gap_rms")})
    figs.update({k: grad["metrics"][k] for k in ("gap_peak", "u_peak", "settling_time")})
    verdict = check_requirements(figs, Requirements())
    lin_verdict = check_requirements(linear, Requirements())
    for req, (value, _, met) in verdict.items():
        (row,) = [r for r in data["reproduction"] if r["requirement"] == req]
        assert row["met"] == bool(met), req
        assert row["met_linear"] == bool(lin_verdict[req][2]), req
        assert row["value_judged"] == pytest.approx(value, rel=LINALG_RTOL), req
    # the bound is not loosened: the published controller's inner loop misses 50-100 Hz
    assert _row(data, "inner_crossover_hz")["met"] is False
    assert "**missed**" in _md_row(run[0], "inner (flux) loop bandwidth (crossover)")[-1]
    assert _row(data, "gap_peak")["nonlinear"] == pytest.approx(grad["metrics"]["gap_peak"])


def test_noiseless_and_u_noise_columns(run):
    _, data, _, _ = run
    seeds = list(range(SEEDS))
    pol = make_policy("paper")
    grad_q, _ = evaluate(pol, "nominal-gradient", seeds, vector=True, env_kwargs=NOISELESS)
    assert _row(data, "u_peak")["nonlinear_noiseless"] == pytest.approx(
        grad_q["metrics"]["u_peak"])
    _, recs = evaluate(pol, report.NO_TRACK, seeds, vector=True, keep=seeds)
    u = np.mean([window_rms(r.t, r.voltage - r.u_o) for r in recs.values()])
    assert _row(data, "u_noise_rms")["nonlinear"] == pytest.approx(u)


def test_linear_sensor_noise_rms_matches_analysis():
    figs = report.linear_sensor_noise_rms(PAPER_GAINS)
    assert figs["u_noise_rms"] == pytest.approx(float(noise_rms_batch(PAPER_GAINS)[0]),
                                                rel=LINALG_RTOL)
    assert 0 < figs["gap_rms"] < 1e-3 and 0 < figs["zddot_rms"] < 0.5


def test_agreement_rows(run, linear):
    _, data, _, _ = run
    rows = {(r["figure"], r["input"]): r for r in data["stochastic_agreement"]}
    assert len(rows) == 9
    a = rows[("gap_rms", "rail roughness only")]
    assert a["linear"] == pytest.approx(linear["gap_rms"], rel=LINALG_RTOL)
    assert a["rel_diff"] == pytest.approx((a["nonlinear_mean"] - a["linear"]) / a["linear"])
    c = rows[("zddot_rms", "rail roughness + sensor noise")]
    n = rows[("zddot_rms", "sensor noise only")]
    assert c["linear"] == pytest.approx(math.hypot(linear["zddot_rms"], n["linear"]))


def test_fault_tolerance_and_catalogue(run):
    _, data, _, _ = run
    seeds = list(range(SEEDS))
    ft = {(r["scenario"], r["controller"]): r for r in data["fault_tolerance"]}
    assert set(ft) == {(s, c) for s in report.FAILURE_SCENARIOS for c in report.CONTROLLERS}
    pol = make_policy("paper-ftc")
    res, recs = evaluate(pol, "paper-gap-failure-rough", seeds, vector=True, keep=seeds)
    _, free = evaluate(pol, "nominal-rough", seeds, vector=True, keep=seeds)
    r = ft[("paper-gap-failure-rough", "paper-ftc")]
    assert r["survived"] == res["metrics"]["survived"]
    assert r["isolation_correct"] == res["metrics"]["isolation_correct"]
    dev = max(report.max_deviation_after_onset(recs[s], free[s]) for s in seeds)
    assert r["max_dev_max"] == pytest.approx(dev)
    assert ft[("paper-gap-failure-rough", "paper")]["isolation_correct"] is None
    fa = data["false_alarms"]
    assert fa["seeds"] == [report.FA_SEED_OFFSET, report.FA_SEED_OFFSET + 1]
    assert fa["episode_seconds"] == pytest.approx(3 * 2 * 5.0, rel=1e-6)
    cat = data["catalogue"]
    assert [(c["scenario"], c["policy"]) for c in cat] == [
        (s, c) for s in SCENARIOS for c in report.CONTROLLERS]
    assert cat[-1]["metrics"]["survived"] == res["metrics"]["survived"]
    assert "| `paper-gap-failure-rough` | paper-ftc |" in run[0]


def test_predict_cost(run):
    rows = run[1]["predict_cost"]
    assert [r["controller"] for r in rows] == list(report.CONTROLLERS)
    assert all(r["us_per_call_median"] > 0 and r["repeats"] == 2 for r in rows)


def test_helpers():
    m, se = report.mean_se([1.0, 3.0])
    assert m == 2.0 and se == pytest.approx(1.0)
    assert math.isnan(report.mean_se([1.0])[1])
    assert math.isnan(report.rel_diff(1.0, 0.0))
    assert fmt_num(float("nan")) == "-" and fmt_num(1234.5) == "1234"
    with pytest.raises(report.ReportError):
        report.build_report(seeds=0)
    with pytest.raises(report.ReportError):
        report.build_report(seeds=1, scenarios=["no-such-scenario"])
    with pytest.raises(SystemExit):
        report.main(["--seeds", "0"])


# ------------------------------------------------ package: one module per job
REPORT_MODULES = ["runner", "markdown", "reproduction", "agreement", "fault_tolerance",
                  "false_alarms", "catalogue", "predict", "build", "cli"]


@pytest.mark.parametrize("module", REPORT_MODULES)
def test_report_is_a_package_of_one_module_per_job(module):
    mod = importlib.import_module(f"baselines.report.{module}")
    for name in getattr(mod, "__all__", ()):
        assert getattr(report, name) is getattr(mod, name), name


def test_report_public_names_and_module_entry_point():
    assert all(hasattr(report, name) for name in report.__all__)
    out = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-m",
                          "baselines.report", "--help"], capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout.startswith("usage: python -m baselines.report")
