"""The detector's history features: closed forms, causality, offline = recursive."""

from __future__ import annotations

import math

import numpy as np
import pytest

from training.fdi.features import (
    FEATURES,
    HISTORY_FEATURES,
    HISTORY_SOURCES,
    MEAN_TAUS_MS,
    NOISE_TAUS_MS,
    STEP_FEATURES,
    History,
    history_features,
)

_F0 = len(STEP_FEATURES)


def _episodes(rng, lengths):
    rows = sum(lengths)
    x = rng.normal(0.0, 1.0, (rows, _F0)).astype(np.float32)
    x[:, STEP_FEATURES.index("s_u")] += np.linspace(0.0, 3.0, rows, dtype=np.float32)
    starts = np.cumsum([0, *lengths[:-1]])
    return x, starts


def _col(name):
    return FEATURES.index(name)


def test_feature_names_are_the_step_features_then_the_history():
    assert FEATURES[:_F0] == STEP_FEATURES
    assert len(HISTORY_FEATURES) == len(HISTORY_SOURCES) * (len(MEAN_TAUS_MS)
                                                            + len(NOISE_TAUS_MS))
    assert len(set(FEATURES)) == len(FEATURES)


def test_means_and_noise_levels_against_closed_forms():
    T = 400
    x = np.zeros((T, _F0), dtype=np.float32)
    j = STEP_FEATURES.index("r_me")
    x[:, j] = 2.0
    x[100:, j] = 5.0  # a step of 3 at sample 100
    f = history_features(x, [0])
    for tau in MEAN_TAUS_MS:
        a = 1.0 - math.exp(-1e-3 / (tau * 1e-3))
        n = np.arange(T) - 99
        want = np.where(n <= 0, 2.0, 5.0 - 3.0 * (1.0 - a) ** n)
        assert np.allclose(f[:, _col(f"r_me_m{tau}")], want, rtol=1e-6, atol=1e-6)
    for tau in NOISE_TAUS_MS:  # a constant has no noise; the step's first sample: a (1-a) d^2
        sd = f[:, _col(f"r_me_sd{tau}")]
        assert np.all(sd[:100] == 0.0)
        a = 1.0 - math.exp(-1e-3 / (tau * 1e-3))
        assert sd[100] == pytest.approx(math.sqrt((1 - a) * a * 9.0), rel=1e-6)
    # a source left at 0 stays at 0
    assert np.all(f[:, _col("flux_m800")] == 0.0) and np.all(f[:, _col("flux_sd30")] == 0.0)


def test_noise_level_of_white_noise_approaches_its_std():
    rng = np.random.default_rng(3)
    x = np.zeros((20000, _F0), dtype=np.float32)
    x[:, STEP_FEATURES.index("current")] = rng.normal(0.0, 0.7, 20000)
    f = history_features(x, [0])
    assert np.mean(f[5000:, _col("current_sd200")]) == pytest.approx(0.7, rel=0.03)


def test_history_is_causal():
    rng = np.random.default_rng(0)
    x, starts = _episodes(rng, [300])
    ref = history_features(x, starts)
    for k in (0, 17, 150, 298):
        x2 = x.copy()
        x2[k + 1:] += rng.normal(0.0, 5.0, x2[k + 1:].shape).astype(np.float32)
        got = history_features(x2, starts)
        assert np.array_equal(got[: k + 1], ref[: k + 1])
        assert not np.array_equal(got[k + 1:], ref[k + 1:])


def test_each_episode_starts_afresh():
    rng = np.random.default_rng(1)
    x, starts = _episodes(rng, [120, 80, 200])
    both = history_features(x, starts)
    for a, b in zip(starts, [*starts[1:], len(x)], strict=True):
        assert np.array_equal(both[a:b], history_features(x[a:b], [0]))


def test_recursive_equals_offline_with_episode_starts_per_env():
    """The loop's recursion (one sample, many envs, each its own starts) = the offline pass."""
    rng = np.random.default_rng(2)
    n, T = 4, 500
    starts = {0: [0], 1: [0, 200], 2: [0, 37, 38, 400], 3: [0, 499]}
    x = rng.normal(0.0, 1.0, (T, n, _F0)).astype(np.float32)
    h = History(n)
    got = np.empty((T, n, len(FEATURES)), dtype=np.float32)
    for k in range(T):
        start = np.array([k in starts[j] for j in range(n)])
        got[k] = h.step(x[k], start)
    for j in range(n):
        ref = history_features(x[:, j], starts[j])
        assert np.abs(got[:, j] - ref).max() <= 1e-5
        assert np.array_equal(got[:, j, :_F0], x[:, j])


def test_bad_shape_is_a_clear_error():
    with pytest.raises(ValueError, match="expected"):
        history_features(np.zeros((5, _F0 + 1), np.float32), [0])


def test_training_and_selection_refuse_the_ood_split(tmp_path):
    from maglev_gym.scenarios import HeldOutSplitError
    from training.fdi.dataset import load_arrays

    with pytest.raises(HeldOutSplitError, match="ood"):
        load_arrays(tmp_path, "ood")


def test_in_loop_rule_selection_refuses_test_and_ood():
    from maglev_gym.scenarios import HeldOutSplitError
    from training.fdi.loop_tune import tune_loop
    from training.fdi.models import ModelError

    with pytest.raises(HeldOutSplitError, match="ood"):
        tune_loop("unused", "unused", split="ood")
    with pytest.raises(ModelError, match="'val' only"):
        tune_loop("unused", "unused", split="test")
    with pytest.raises(ModelError, match="episodes"):
        tune_loop("unused", "unused", episodes=0)


def test_in_loop_rule_selection_keeps_the_offline_val_criterion(tmp_path, monkeypatch):
    """An evidence path that fires in val's stored fault-free time is never flown nor
    chosen, however well it would survive; a clean one that survives more is chosen."""
    import importlib
    import json
    import math

    import training.fdi.loop_tune as lt
    import training.fdi.train as tr
    from training.fdi.decision import DecisionRule

    class Bundle:
        model, norm = object(), None
        rule = DecisionRule(0.99, 4, 1.0)

    (tmp_path / "config.json").write_text(json.dumps({"rule": Bundle.rule.to_dict()}))
    flown = []
    bonus = 0.0
    monkeypatch.setattr(lt, "load_detector", lambda path: Bundle())
    monkeypatch.setattr(lt, "load_arrays", lambda data, split, n=None: ("val arrays", split))
    monkeypatch.setattr(tr, "detector_episodes", lambda model, arrays, norm=None: [arrays])

    def offline(stored, rule):
        assert stored == [("val arrays", "val")]
        # offset -1: fires in the fault-free time offline
        noisy = math.isfinite(rule.evidence_threshold) and rule.evidence_offset < 0
        return {"false_alarm_events": 3 if noisy else 0}

    def fly(policy, split, episodes, vector):
        r = policy.rule
        flown.append(r)
        h = r.evidence_threshold
        survived = 0.9 if not math.isfinite(h) else (1.0 if r.evidence_offset < 0 else 0.95)
        survived += bonus if not r.second_isolation else 0.0
        return {"metrics": {"survived": survived, "false_alarms": 0.0,
                            "isolation_correct": 0.9}}, None

    ev = importlib.import_module("maglev_gym.evaluation.evaluate")
    pol = importlib.import_module("training.fdi.policy")
    monkeypatch.setattr(lt, "score_rule", offline)
    monkeypatch.setattr(ev, "evaluate_split", fly)
    monkeypatch.setattr(pol, "ClassifierFTC",
                        lambda b, controller: type("P", (), {"rule": b.rule})())
    rep = lt.tune_loop(tmp_path, "data", episodes=5, offsets=(-1.0, 1.0),
                       thresholds=(50.0,), progress=False)
    assert all(not (math.isfinite(r.evidence_threshold) and r.evidence_offset < 0)
               for r in flown)
    # the offline-tuned rule and the clean path, each +- a second, in both cascades
    assert len(flown) == 8
    assert {r.second_isolation for r in flown} == {True, False}
    assert rep["chosen"]["rule"]["evidence_offset"] == 1.0
    assert rep["chosen"]["rule"]["second_isolation"] is True  # a tie keeps the default
    assert set(rep["chosen"]["per_policy"]) == {"clf-ftc", "clf-i-ftc"}
    noisy = [c for c in rep["candidates"] if c["rule"]["evidence_offset"] == -1.0]
    assert noisy and "survived" not in noisy[0] and noisy[0]["offline_false_alarm_events"] == 3
    assert json.loads((tmp_path / "config.json").read_text())["rule"] == rep["chosen"]["rule"]
    bonus = 0.01  # a first-final rule that survives more in the loop is chosen
    rep = lt.tune_loop(tmp_path, "data", episodes=5, offsets=(-1.0, 1.0),
                       thresholds=(50.0,), progress=False)
    assert rep["chosen"]["rule"]["second_isolation"] is False
    assert rep["chosen"]["rule"]["evidence_offset"] == 1.0
