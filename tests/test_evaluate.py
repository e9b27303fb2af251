"""Rollout, policy registry and evaluation CLI (fast)."""

from __future__ import annotations

import importlib
import json
import math

import numpy as np
import pytest

from baselines.controllers import load_controller
from maglev_gym.evaluation import (
    Diagnoser,
    PolicyError,
    SignalProvider,
    make_policy,
    rollout,
    rollout_vector,
)
from maglev_gym.evaluation import registry as policies
from maglev_gym.evaluation.evaluate import main as evaluate_main
from maglev_gym.evaluation.metrics import METRIC_KEYS
from maglev_gym.scenarios import ScenarioError

evaluate = importlib.import_module("maglev_gym.evaluation.evaluate")  # the module


class ThresholdDiagnoser:
    """Paper controller + a toy diagnoser: alarm while the gap reading is below 5 mm."""

    def __init__(self) -> None:
        self.inner = load_controller("paper")
        self._obs: np.ndarray | None = None

    def reset(self) -> None:
        self.inner.reset()

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation, dtype=float).reshape(-1, 3)
        self._obs = obs
        inner = None if state is None else state[:, :-1]
        action, new = self.inner.predict(obs, state=inner, episode_start=episode_start)
        latched = np.zeros(obs.shape[0]) if state is None else state[:, -1].copy()
        if episode_start is not None:
            latched[np.asarray(episode_start, dtype=bool)] = 0.0
        latched = np.maximum(latched, (obs[:, 0] < 0.005).astype(float))
        return action, np.column_stack([new, latched])

    def diagnosis(self, state):
        alarm = self._obs[:, 0] < 0.005
        isolated = np.where(state[:, -1] > 0, 0, -1)
        return alarm, isolated

    def signals(self, state):
        o = self._obs
        return {"gap_calculated": 0.015 * o[:, 2] / (10.0 * o[:, 1]), "gap_used": o[:, 0]}


@pytest.fixture(scope="module")
def paper():
    return make_policy("paper")


def _same(a: dict, b: dict) -> bool:
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, float) and math.isnan(x):
            if not (isinstance(y, float) and math.isnan(y)):
                return False
        elif x != y:
            return False
    return set(a) == set(b)


# ----------------------------------------------------------- physics checks
@pytest.mark.parametrize("scenario", ["nominal-gradient", "nominal-rough"])
def test_paper_survives_nominal(paper, scenario):
    out = rollout(paper, scenario, 0).metrics()
    assert out["survived"] is True
    assert out["gap_peak"] < 7.5e-3
    assert out["zddot_rms"] < 0.5
    assert out["u_peak"] < 300.0
    if scenario == "nominal-gradient":
        assert 0 < out["settling_time"] < 3.0
    else:
        assert math.isnan(out["settling_time"])


def test_paper_loses_suspension_on_gap_failure(paper):
    rec = rollout(paper, "paper-gap-failure-gradient", 0)
    out = rec.metrics()
    assert out["survived"] is False
    assert rec.terminated and rec.termination_reason in ("contact", "lift_lost")
    assert out["duration"] > 1.0  # the fault starts at 1 s
    assert rec.fault_onset == 1.0 and rec.fault_sensors == (0,)


def test_record_contents(paper):
    rec = rollout(paper, "nominal-rough", 1)
    n = rec.t.size
    assert n == 5001 and rec.truncated and not rec.terminated
    assert rec.obs.shape == (n, 3) and rec.fault_active.shape == (n, 3)
    assert rec.alarm is None and rec.isolated is None and rec.signals == {}
    assert rec.I_eq == pytest.approx(10.0) and rec.G_o == 0.015 and rec.u_o == 100.0
    assert rec.gradient_start is None and rec.fault_onset == math.inf
    assert np.nanmax(np.abs(rec.calculated_gap - rec.gap)) < 5e-3
    slim = rollout(paper, "nominal-rough", 1, record_signals=False)
    assert slim.obs is None and _same(slim.metrics(), rec.metrics())


# --------------------------------------------------------------- vector
@pytest.mark.parametrize("scenario", ["paper-gap-failure-gradient", "nominal-rough"])
def test_vector_rollout_equals_single(paper, scenario):
    seeds = [0, 1]
    vec = rollout_vector(paper, scenario, seeds)
    for s, rv in zip(seeds, vec, strict=True):
        r1 = rollout(paper, scenario, s)
        assert _same(rv.metrics(), r1.metrics())
        for k in ("t", "gap", "zddot", "current", "voltage", "obs", "action", "fault_active"):
            np.testing.assert_array_equal(getattr(rv, k), getattr(r1, k), err_msg=k)
        assert rv.termination_reason == r1.termination_reason


# ------------------------------------------------------------- diagnoser
def test_diagnoser_interface_is_recorded():
    pol = ThresholdDiagnoser()
    assert isinstance(pol, Diagnoser) and isinstance(pol, SignalProvider)
    rec = rollout(pol, "paper-gap-failure-gradient", 0)
    out = rec.metrics()
    assert rec.alarm is not None and rec.alarm.dtype == bool
    assert set(rec.signals) == {"gap_calculated", "gap_used"}
    assert 0.0 <= out["detection_delay"] < 0.01
    assert out["false_alarms"] == 0
    assert out["isolation_correct"] is True
    assert rollout(make_policy("paper"), "nominal-rough", 0).metrics()["false_alarms"] is None
    vec = rollout_vector(pol, "paper-gap-failure-gradient", [0, 1])
    assert _same(vec[0].metrics(), out)
    np.testing.assert_array_equal(vec[0].signals["gap_used"], rec.signals["gap_used"])
    healthy = rollout(pol, "nominal-rough", 0).metrics()
    assert healthy["false_alarms"] == 0 and healthy["isolation_correct"] is True
    assert math.isnan(healthy["detection_delay"])


# -------------------------------------------------------------- registry
def test_registry_and_errors(tmp_path, monkeypatch):
    monkeypatch.setattr(policies, "_NAMES", dict(policies._NAMES))  # undo after the test
    assert "paper" in policies.registered_policies()
    policies.register_policy("toy-diag", lambda params=None, dt=1e-3: ThresholdDiagnoser(),
                             overwrite=True)
    assert isinstance(make_policy("toy-diag"), ThresholdDiagnoser)
    with pytest.raises(PolicyError, match="paper"):
        make_policy("no-such-controller")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(PolicyError, match="bad.json"):
        make_policy(str(bad))
    good = tmp_path / "mine.json"
    good.write_text(json.dumps({"gains": {"G_i": 1164.2, "t_i": 0.0052, "G_p": 3.98,
                                          "k": 5.42, "tau": 0.0244}}))
    assert make_policy(str(good)).gains.G_p == 3.98
    with pytest.raises(ScenarioError, match="unknown scenario"):
        rollout(make_policy("paper"), "no-such-scenario", 0)


# ------------------------------------------------------------------- CLI
def test_cli_json(tmp_path, capsys):
    path = tmp_path / "out.json"
    evaluate_main(["--controller", "paper", "--scenario", "nominal-rough", "--seeds", "2",
                   "--json", str(path)])
    (data,) = json.loads(path.read_text())  # strict JSON (NaN written as null), a list
    assert data["policy"] == "paper" and data["scenario"] == "nominal-rough"
    assert data["seeds"] == [0, 1]
    assert set(METRIC_KEYS) | {"n_seeds", "n_per_figure"} == set(data["metrics"])
    assert set(data["metrics"]["n_per_figure"]) == set(METRIC_KEYS)
    n = data["metrics"]["n_per_figure"]
    assert n["zddot_rms"] == 2 and n["settling_time"] == 0  # no gradient: no settling time
    assert data["metrics"]["n_seeds"] == 2 and data["metrics"]["survived"] == 1.0
    assert data["metrics"]["settling_time"] is None
    assert [r["seed"] for r in data["per_seed"]] == [0, 1]
    assert set(METRIC_KEYS) <= set(data["per_seed"][0])
    out = capsys.readouterr().out
    assert "nominal-rough" in out and "zddot_rms" in out


def test_cli_several_vector_and_plots(tmp_path, capsys):
    path = tmp_path / "out.json"
    plots = tmp_path / "plots"
    evaluate_main(["--controller", "paper", "--controller", "paper", "--scenario",
                   "paper-gap-failure-gradient", "--seeds", "2", "--vector", "--json",
                   str(path), "--plots", str(plots)])
    data = json.loads(path.read_text())
    assert isinstance(data, list) and len(data) == 2
    assert data[0]["metrics"]["survived"] == 0.0
    out = capsys.readouterr().out
    for name in ("deterministic_response.png", "paper_gap_signals_failure.png",
                 "paper_fault_vs_nominal.png", "paper_gap_errors.png"):
        assert (plots / name).stat().st_size > 1000, name
        assert name in out
    assert "note:" in out  # the paper controller exposes no estimate
    assert not list(tmp_path.rglob("*.tmp"))


@pytest.mark.parametrize("argv, what", [
    (["--controller", "paper", "--scenario", "nominal-rogh"], "nominal-rough"),
    (["--controller", "nope", "--scenario", "nominal-rough"], "unknown policy"),
    (["--controller", "paper", "--scenario", "nominal-rough", "--seeds", "0"], "--seeds"),
])
def test_cli_errors(argv, what, capsys):
    with pytest.raises(SystemExit) as exc:
        evaluate_main(argv)
    assert exc.value.code == 2
    assert what in capsys.readouterr().err


def test_package_exports_the_protocol_api():
    """``maglev_gym.evaluation`` gives the protocol's functions, also after every
    submodule (whose names ``rollout`` and ``evaluate`` share) has been imported."""
    import importlib
    import subprocess
    import sys

    import maglev_gym.evaluation as E

    for mod in ("interfaces", "registry", "rollout", "evaluate", "metrics", "leaderboard",
                "chunks", "classification", "detection"):
        importlib.import_module(f"maglev_gym.evaluation.{mod}")
    for name in E.__all__:
        assert getattr(E, name) is not None
    assert callable(E.rollout) and E.rollout.__module__ == "maglev_gym.evaluation.rollout"
    assert callable(E.evaluate) and E.evaluate.__module__ == "maglev_gym.evaluation.evaluate"
    assert E.make_policy is make_policy
    # a fresh interpreter importing only the package (no import cycle), then one episode
    code = ("from maglev_gym.evaluation import make_policy, rollout, evaluate\n"
            "rec = rollout(make_policy('paper'), 'nominal-rough', 0)\n"
            "res, _ = evaluate(make_policy('paper'), 'nominal-rough', [0])\n"
            "print(rec.t.size > 1, len(res['per_seed']))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "1"]
