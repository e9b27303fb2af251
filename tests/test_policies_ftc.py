"""Fault tolerance for any classical controller: ``ftc_controller`` and ``ftc:`` policy specs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from baselines.calibrate_fdi import calibrate
from baselines.calibrate_fdi import main as calibrate_main
from baselines.controllers import PAPER_GAINS, ClassicalGains, ControllerError
from baselines.fdi import FDIThresholds, FTCController, ftc_controller, paper_ftc
from maglev_gym.evaluation import PolicyError, make_policy, policy_label, rollout_vector

TUNED = ClassicalGains(G_i=12258.619189635469, t_i=0.004809832288780936, G_p=3.7030236947716024,
                       k=4.1098414364891225, tau=0.030591230416668093)
"""The tuned design of ``python -m baselines.tune controller`` (high inner gain)."""


@pytest.fixture()
def tuned_json(tmp_path):
    path = tmp_path / "selected.json"
    path.write_text(json.dumps({"gains": TUNED.to_dict(), "stable": True}))
    return path


def _obs(n: int = 4, steps: int = 50) -> np.ndarray:
    rng = np.random.default_rng(0)
    base = np.array([0.015, 1.0, 20.0])
    return base * (1.0 + 0.01 * rng.standard_normal((steps, n, 3)))


def _run(pol, obs: np.ndarray) -> np.ndarray:
    st = pol.initial_state(obs.shape[1])
    acts = []
    for o in obs:
        a, st = pol.predict(o, st)
        acts.append(a)
    return np.array(acts)


def test_paper_ftc_is_ftc_controller_with_paper_gains():
    a = paper_ftc()
    b = ftc_controller(PAPER_GAINS)
    c = ftc_controller("paper")
    assert a.gains == b.gains == c.gains == PAPER_GAINS
    obs = _obs(n=3, steps=40)
    ref = _run(a, obs)
    np.testing.assert_array_equal(ref, _run(b, obs))
    np.testing.assert_array_equal(ref, _run(c, obs))


def test_ftc_controller_gains_and_kwargs(tuned_json):
    pol = ftc_controller(tuned_json, suspect_exclusion=False, u_span=200.0)
    assert isinstance(pol, FTCController) and pol.gains == TUNED
    assert pol.fdi.suspect_exclusion is False and pol.u_span == 200.0
    assert ftc_controller(TUNED).gains == TUNED
    with pytest.raises(ControllerError, match="neither a known name"):
        ftc_controller("no/such/file.json")
    with pytest.raises(ControllerError, match="got int"):
        ftc_controller(3)


def test_make_policy_ftc_prefix(tuned_json):
    spec = f"ftc:{tuned_json}"
    pol = make_policy(spec, dt=1e-3)
    assert isinstance(pol, FTCController) and pol.gains == TUNED
    assert policy_label(spec) == "ftc:selected"
    assert policy_label("ftc:results/tune-controller/selected.json") == "ftc:selected"
    assert policy_label("ftc:paper") == "ftc:paper"
    # ftc:paper is the registered paper-ftc
    obs = _obs(n=2, steps=30)
    np.testing.assert_array_equal(_run(make_policy("ftc:paper"), obs),
                                  _run(make_policy("paper-ftc"), obs))
    # the plain JSON is the same gains without FDI
    assert not isinstance(make_policy(str(tuned_json)), FTCController)


def test_make_policy_ftc_thresholds_file(tuned_json, tmp_path):
    th = FDIThresholds.load().to_dict()
    th["h_u"] = 9.5
    path = tmp_path / "my_thresholds.json"
    path.write_text(json.dumps({"thresholds": th}))
    spec = f"ftc:{tuned_json}@{path}"
    pol = make_policy(spec)
    assert pol.fdi.thresholds.h_u == 9.5 and pol.gains == TUNED
    assert policy_label(spec) == "ftc:selected@my_thresholds"
    assert make_policy(f"ftc:{tuned_json}").fdi.thresholds == FDIThresholds.load()


@pytest.mark.parametrize("spec, match", [
    ("ftc:", "expected 'ftc:"),
    ("ftc:paper@", "expected 'ftc:"),
    ("ftc:no/such.json", "controller file 'no/such.json' does not exist"),
    ("ftc:paper@no/such.json", "thresholds file 'no/such.json' does not exist"),
])
def test_make_policy_ftc_errors(spec, match):
    with pytest.raises(PolicyError, match=match):
        make_policy(spec)


def test_ftc_bad_files_raise_policy_error(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"gains": {"G_i": -1.0}}))
    with pytest.raises(PolicyError, match="cannot build policy"):
        make_policy(f"ftc:{bad}")
    th = tmp_path / "th.json"
    th.write_text(json.dumps({"thresholds": {"h_xx": 1.0}}))
    with pytest.raises(PolicyError, match="unknown threshold key"):
        make_policy(f"ftc:paper@{th}")


def test_tuned_ftc_fault_free_and_gap_failure(tuned_json):
    """The tuned design with the paper-calibrated thresholds: quiet fault-free, and it
    survives the source's gap-sensor failure with the gap isolated."""
    pol = make_policy(f"ftc:{tuned_json}")
    seeds = list(range(8))
    for rec in rollout_vector(pol, "nominal-rough", seeds, record_signals=False):
        m = rec.metrics()
        assert m["survived"] and m["false_alarms"] == 0
    recs = rollout_vector(pol, "paper-gap-failure-gradient", seeds[:4], record_signals=False)
    for rec in recs:
        m = rec.metrics()
        assert m["survived"] and m["isolation_correct"]


def test_calibrate_with_controller(tuned_json, tmp_path):
    res = calibrate(seeds=2, n_steps=300, verbose=False, controller=tuned_json)
    assert res["inputs"]["controller"] == str(tuned_json)
    assert res["inputs"]["gains"] == TUNED.to_dict()
    assert res["validation"]["total"]["alarms"] == 0
    assert calibrate(seeds=1, n_steps=50, verbose=False)["inputs"]["controller"] == "paper"
    # another design's thresholds never go to the shared default file implicitly
    with pytest.raises(SystemExit) as exc:
        calibrate_main(["--seeds", "1", "--controller", str(tuned_json)])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:  # nor the paper's: never into the package by default
        calibrate_main(["--seeds", "1"])
    assert exc.value.code == 2
    out = tmp_path / "th.json"
    assert calibrate_main(["--seeds", "1", "--controller", "no/such.json",
                           "--out", str(out)]) == 2
    assert not out.exists()
