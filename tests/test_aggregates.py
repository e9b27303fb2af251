"""Normalised scores and their aggregates against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from maglev_gym.evaluation.aggregates import (
    AggregateError,
    bootstrap_ci,
    iqm,
    normalise,
    performance_profile,
    plot_performance_profiles,
    probability_of_improvement,
    scenario_family,
    score_summary,
)
from maglev_gym.scenarios import Scenario, get_scenario


def test_iqm_of_a_known_set():
    # sorted -50, 1, 2, 3, 4, 5, 6, 100: the lowest 2 and highest 2 are cut, mean of 2..5
    assert iqm([100, 1, 2, 3, 4, 5, 6, -50]) == pytest.approx(3.5)
    assert iqm([0.0, 1.0, 2.0]) == pytest.approx(1.0)  # fewer than 4: nothing trimmed
    with pytest.raises(AggregateError, match="empty"):
        iqm([])
    with pytest.raises(AggregateError, match="non-finite"):
        iqm([1.0, np.nan])


def test_bootstrap_ci_of_a_constant_is_the_constant():
    est, lo, hi = bootstrap_ci([np.full(5, 0.7), np.full(3, 0.7), np.array([0.7])])
    assert est == lo == hi == pytest.approx(0.7)


def test_bootstrap_ci_contains_the_estimate_and_is_seeded():
    tasks = [np.array([0.0, 1.0, 1.0, 0.0]), np.array([1.0, 1.0, 0.0]), np.array([0.2, 0.9]),
             np.array([0.5])]
    est, lo, hi = bootstrap_ci(tasks)
    # IQM of the task means (0.5, 2/3, 0.55, 0.5): the middle two, 0.5 and 0.55
    assert est == pytest.approx(0.525)
    assert lo <= est <= hi and lo < hi
    assert bootstrap_ci(tasks) == (est, lo, hi)  # the same draws every time
    # stratified: a task's mean only ranges over its own resamples
    assert lo >= 0.25 - 1e-12 and hi <= 5 / 6 + 1e-12


def test_normalise_maps_references_to_0_and_1_and_leaves_out_ties():
    low = {"a": [0.0, 0.0], "b": [1.0, 1.0], "c": [10.0, 20.0]}
    high = {"a": [1.0, 1.0], "b": [1.0, 1.0], "c": [30.0, 30.0]}
    pol = {"a": [1.0, 0.0], "b": [0.0, 1.0], "c": [15.0, 45.0]}
    kept, left = normalise(pol, low, high)
    assert set(kept) == {"a", "c"} and list(left) == ["b"]
    np.testing.assert_allclose(kept["a"], [1.0, 0.0])
    np.testing.assert_allclose(kept["c"], [0.0, 2.0])  # (x - 15) / (30 - 15)
    k_low, _ = normalise(low, low, high)
    k_high, _ = normalise(high, low, high)
    assert np.mean(k_low["c"]) == pytest.approx(0.0) and np.mean(k_high["c"]) == 1.0
    with pytest.raises(AggregateError, match="no reference"):
        normalise({"z": [1.0]}, low, high)


def test_probability_of_improvement_of_known_sets():
    # task 1: x always above y -> 1; task 2: 2 of 4 pairs above, 1 tie -> (2 + 0.5) / 4
    x = [np.array([2.0, 3.0]), np.array([1.0, 0.0])]
    y = [np.array([0.0, 1.0]), np.array([0.0, 1.0])]
    est, lo, hi = probability_of_improvement(x, y)
    # task 2 pairs: (1>0) yes, (1=1) tie, (0=0) tie, (0<1) no: (1 + 0.5 + 0.5) / 4 = 0.5
    assert est == pytest.approx((1.0 + 0.5) / 2)
    assert lo <= est <= hi
    same = [np.array([1.0, 1.0])]
    assert probability_of_improvement(same, same)[0] == pytest.approx(0.5)
    with pytest.raises(AggregateError, match="same tasks"):
        probability_of_improvement(x, y[:1])


def test_performance_profile_of_two_known_score_sets():
    taus = [-0.5, 0.0, 0.5, 1.0]
    a = [0.0, 0.25, 0.75, 1.0]
    b = [1.0, 1.0, 1.0, 1.0]
    np.testing.assert_allclose(performance_profile(a, taus), [1.0, 0.75, 0.5, 0.0])
    np.testing.assert_allclose(performance_profile(b, taus), [1.0, 1.0, 1.0, 0.0])


def test_profile_plot_is_written(tmp_path):
    path = plot_performance_profiles({"a": [0.0, 0.5], "b": [1.0]}, np.linspace(-1, 2, 31),
                                     tmp_path / "p.png", title="t")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_score_summary_scores_references_and_lists_left_out_tasks():
    figs = {
        "paper": {"a": [0.0, 0.0], "b": [1.0, 1.0]},
        "oracle": {"a": [1.0, 1.0], "b": [1.0, 1.0]},
        "m": {"a": [1.0, 0.0], "b": [1.0, 1.0]},
        "base": {"a": [0.0, 0.0], "b": [1.0, 1.0]},
    }
    s = score_summary(figs, "paper", "oracle", "base", n_resamples=200)
    assert s["tasks"] == ["a"] and list(s["left_out"]) == ["b"]
    assert s["policies"]["paper"]["iqm"] == 0.0 and s["policies"]["oracle"]["iqm"] == 1.0
    assert s["policies"]["m"]["iqm"] == pytest.approx(0.5)
    assert s["policies"]["m"]["mean"]["estimate"] == pytest.approx(0.5)
    # m's episodes (1, 0) against base's (0, 0): pairs 1>0 twice, 0=0 twice -> 0.75
    assert s["policies"]["m"]["p_improvement"]["estimate"] == pytest.approx(0.75)
    assert s["policies"]["base"]["p_improvement"] is None
    with pytest.raises(AggregateError, match="not scored"):
        score_summary({"m": figs["m"]}, "paper", "oracle", None)


def test_scenario_family():
    assert scenario_family(get_scenario("drift-flux")) == "drift-flux"
    sc = Scenario("x", 1, "", {"mode": "none"},
                  ({"type": "bias", "sensor": "gap", "onset": 2.0},
                   {"type": "drift", "sensor": "flux", "onset": 1.0}))
    assert scenario_family(sc) == "drift-flux+bias-gap"
    assert scenario_family(Scenario("y", 1, "", {"mode": "none"}, ())) == "fault-free"
