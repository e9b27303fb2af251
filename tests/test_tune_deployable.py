"""The tuned controller is deployable: noise-voltage bound, nonlinear-env selection, fallback."""

from __future__ import annotations

import json

import numpy as np
import pytest

from baselines import analysis as an
from baselines.analysis.requirements import check_noise_voltage
from baselines.controllers import PAPER_GAINS, ClassicalGains, load_controller
from baselines.tuning.controller_problem import (
    CONSTRAINT_NAMES,
    PRESET_FALLBACK,
    ControllerProblem,
    published_row,
)
from baselines.tuning.deploy import CHECK_SCENARIOS, deployable_selection, nonlinear_check

# the design the tuner selects without the noise bound (docs/baseline.md): 160 V rms of
# noise-driven voltage, feasible on every linear bound, saturating on the env with noise
UNDEPLOYABLE = ClassicalGains(G_i=12259.0, t_i=0.00481, G_p=3.70, k=4.11, tau=0.0306)


def test_default_preset_has_the_noise_voltage_bound():
    assert an.Requirements().u_noise_max == 25.0
    pr = ControllerProblem()
    assert "u_noise_rms" in pr.active_constraints
    assert PRESET_FALLBACK["spec"] == "no-inner-bandwidth"
    assert "u_noise_rms" in ControllerProblem(preset="no-inner-bandwidth").active_constraints
    assert "u_noise_rms" not in ControllerProblem(preset="no-noise-bound").active_constraints
    j = CONSTRAINT_NAMES.index("u_noise_rms")
    x = pr.x_from_gains(np.stack([PAPER_GAINS.as_array(), UNDEPLOYABLE.as_array()]))
    figs = pr.figures(x)
    G = figs["G_all"][:, j]
    np.testing.assert_allclose(G, figs["u_noise_rms"] / 25.0 - 1.0 + 1e-9)
    assert G[0] < 0 < G[1]  # published 15 V meets it, the former selection (~160 V) does not
    assert figs["u_noise_rms"][1] > 100.0
    row = published_row(pr)
    assert row["met_u_noise_rms"] and row["u_noise_rms"] == pytest.approx(15.0, abs=0.1)
    # configurable, strict like the Table I checks
    loose = ControllerProblem(requirements=an.Requirements(u_noise_max=200.0))
    assert loose.figures(x)["G_all"][1, j] < 0
    assert not check_noise_voltage(25.0)[2] and check_noise_voltage(24.9)[2]
    with pytest.raises(an.AnalysisError, match="u_noise_max"):
        an.Requirements(u_noise_max=0.0)


def test_nonlinear_check_catches_the_saturating_design():
    pr = ControllerProblem(preset="no-noise-bound")
    rows = pr.rows(pr.x_from_gains(np.stack([UNDEPLOYABLE.as_array(),
                                             PAPER_GAINS.as_array()])))
    # the former selection meets every linear bound of the no-noise-bound preset but saturates
    chk = nonlinear_check(pr, [UNDEPLOYABLE, PAPER_GAINS], n_seeds=2)
    bad, good = chk
    assert not bad["passed"] and bad["saturated_steps"] > 0
    assert any("saturated_steps" in f for f in bad["failed"])
    assert good["passed"] and good["saturated_steps"] == 0
    assert set(good["scenarios"]) == set(CHECK_SCENARIOS)
    for sc in good["scenarios"].values():
        assert sc["figures"]["u_peak"]["max"] < 300.0
    # a front holding only the saturating design: nothing selected, reported
    assert rows[0]["feasible"] and rows[0]["u_noise_rms"] > 100.0
    rows[1]["feasible"] = False
    chosen, rec = deployable_selection(pr, rows, n_seeds=2)
    assert chosen is None and not rec["passed"] and rec["n_checked"] == 1
    assert not rec["checked"][0]["check"]["passed"]


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    from baselines.tune import main

    out = tmp_path_factory.mktemp("tune") / "c"
    summary = main(["controller", "--pop", "14", "--gen", "6", "--seed", "0", "--out", str(out),
                    "--seed-published", "--check-seeds", "3", "--quiet"])
    return out, summary


def test_default_run_reports_the_infeasible_bounds(default_run):
    out, summary = default_run
    fb = summary["fallback"]
    assert fb["requested_preset"] == "spec" and fb["fallback_preset"] == "no-inner-bandwidth"
    assert fb["all_bounds_feasible"] is False and fb["used"] is True
    assert "inner_bandwidth_low" in fb["least_infeasible"]["violated"]
    # stage 1 is written in full, its least-infeasible design marked as such
    s1 = json.loads((out / "all-bounds" / "selected.json").read_text())
    assert not s1["feasible"] and s1["selection"].startswith("NO FEASIBLE DESIGN")
    assert json.loads((out / "all-bounds" / "config.json").read_text())["problem"]["preset"] \
        == "spec"
    sel = json.loads((out / "selected.json").read_text())
    assert sel["fallback"]["all_bounds_feasible"] is False
    assert sel["requirement_preset"] == "no-inner-bandwidth"
    assert sel["missed_requirements"] == ["inner_bandwidth"]  # reported, not dropped
    assert sel["requirements"]["inner_bandwidth"]["met"] is False
    assert sel["requirements"]["u_noise_rms"]["met"] is True


def test_default_run_selects_a_design_without_saturation(default_run):
    out, summary = default_run
    sel = json.loads((out / "selected.json").read_text())
    assert summary["selected_passes_nonlinear_check"] is True
    nc = sel["nonlinear_check"]
    assert nc["passed"] and nc["failed"] == [] and nc["saturated_steps"] == 0
    assert sel["u_noise_rms"] < 25.0 and sel["feasible"]
    rec = json.loads((out / "selection_check.json").read_text())
    assert rec["passed"] and rec["checked"][-1]["check"]["passed"]
    # independent seeds: the selected design does not saturate on any nominal scenario
    pr = ControllerProblem(preset="no-inner-bandwidth")
    (again,) = nonlinear_check(pr, [load_controller(out / "selected.json").gains], n_seeds=3,
                               seed0=0)
    for name, sc in again["scenarios"].items():
        assert sc["checks"]["saturated_steps"]["met"], name
        assert sc["figures"]["u_peak"]["max"] < 300.0, name
        assert sc["checks"]["survived"]["met"], name


def test_no_fallback_keeps_the_infeasible_result(tmp_path):
    from baselines.tune import main

    out = tmp_path / "nf"
    s = main(["controller", "--pop", "10", "--gen", "3", "--seed", "0", "--out", str(out),
              "--no-fallback", "--check-seeds", "0", "--quiet"])
    assert "fallback" not in s and not s["selected_feasible"]
    assert not (out / "all-bounds").exists()
    sel = json.loads((out / "selected.json").read_text())
    assert sel["selection"].startswith("NO FEASIBLE DESIGN")


def test_tradeoff_writes_front_and_figure(tmp_path, default_run):
    import shutil

    from baselines.tuning.tradeoff import tradeoff

    out, _ = default_run
    d = tmp_path / "t"
    shutil.copytree(out, d)
    res = tradeoff(d, pop_size=12, n_gen=4, seed=0)
    assert (d / "tradeoff.png").stat().st_size > 10_000
    saved = json.loads((d / "tradeoff.json").read_text())
    assert saved["n_front"] == res["n_front"] > 0
    assert {"published (eq. 19)", "selected", "all-bounds least-infeasible"} <= set(res["marked"])
    u = [r["u_noise_rms"] for r in res["front"]]
    assert u == sorted(u)
    assert res["free"] == ["inner_bandwidth_low", "u_noise_rms"]
