"""The fault-free closed-loop check of the learned detector, on test-like and ood episodes."""

from __future__ import annotations

import numpy as np
import pytest

from maglev_gym.scenarios.sampler import OOD_RANGES
from maglev_gym.scenarios.scenario import EPISODE_DURATION
from maglev_gym.sensors import SensorSpec
from training.fdi.evaluate import fault_free_episodes, fault_free_loop, main
from training.fdi.inference import SHIPPED


def test_ood_fault_free_episodes_are_the_ood_distribution_without_faults():
    scen, seeds = fault_free_episodes("ood", 0.1)
    assert len(scen) == int(np.ceil(0.1 * 3600 / EPISODE_DURATION)) == len(seeds)
    assert len(set(seeds)) == len(seeds) and min(seeds) >= 500_000
    base = SensorSpec()
    lo, hi = OOD_RANGES["noise_scale"]
    for s in scen:
        assert s.faults == () and s.duration == EPISODE_DURATION
        assert OOD_RANGES["speed"][0] <= s.track["speed"] < OOD_RANGES["speed"][1]
        assert OOD_RANGES["R_factor"][0] <= s.params["R_factor"] < OOD_RANGES["R_factor"][1]
        for k in ("gap", "flux", "current"):
            f = s.sensors[f"{k}_noise"] / getattr(base, f"{k}_noise")
            assert lo <= f < hi
    # deterministic, and not the leaderboard's fixed ood list (sampler seed 0)
    again, _ = fault_free_episodes("ood", 0.1)
    assert [s.description for s in again] == [s.description for s in scen]
    from maglev_gym.scenarios.sampler import ScenarioSampler

    board = ScenarioSampler("ood", seed=0, fault_prob=0.0).samples(3)
    assert [s.description for s in board] != [s.description for s in scen[:3]]


def test_test_like_fault_free_episodes_have_no_faults():
    scen, seeds = fault_free_episodes("test", 0.01)
    assert scen and all(s.faults == () for s in scen)
    assert seeds == sorted(set(seeds))


def test_fault_free_loop_counts_time_and_events_on_ood():
    res = fault_free_loop(SHIPPED, 2 * EPISODE_DURATION / 3600.0, "ood")
    assert set(res) == {"paper-ftc", "cusum-ftc", "clf-ftc"}
    for r in res.values():
        assert r["episodes"] == 2
        assert 0.0 < r["hours"] <= 2 * EPISODE_DURATION / 3600.0 + 1e-9
        assert r["false_isolations"] >= 0 and 0 <= r["lost"] <= 2
        assert r["per_hour_upper95"] >= r["per_hour"]


@pytest.mark.parametrize("flag", ["--fault-free-hours", "--fault-free-ood-hours"])
@pytest.mark.parametrize("value", ["-1", "nan", "1e9"])
def test_bad_hours_are_refused_with_the_range(flag, value, tmp_path, capsys):
    assert main(["--json", str(tmp_path / "x.json"), flag, value]) == 2
    err = capsys.readouterr().err
    assert flag in err and "[0, 1000]" in err
    assert not (tmp_path / "x.json").exists()


def test_ood_factor_runs_change_one_field_of_the_test_draws():
    from maglev_gym.scenarios.sampler import OOD_FACTORS
    from training.fdi.evaluate import OOD_FACTOR_RUNS

    assert OOD_FACTOR_RUNS == ("none", *OOD_FACTORS)
    ood, _ = fault_free_episodes("ood", 0.02)
    base, _ = fault_free_episodes("ood", 0.02, only="none")
    for f in OOD_FACTORS:
        got, _ = fault_free_episodes("ood", 0.02, only=f)
        for g, b, o in zip(got, base, ood, strict=True):
            assert getattr(g, f) == getattr(o, f)
            for other in set(OOD_FACTORS) - {f}:
                assert getattr(g, other) == getattr(b, other)
            assert g.faults == ()
    assert all(b.params == {} and b.sensors == {} for b in base)  # test draws: nominal


def test_ood_factor_of_another_split_or_unknown_is_refused():
    from training.fdi.episodes import DataError

    with pytest.raises(DataError, match="'ood'"):
        fault_free_episodes("test", 0.01, only="sensors")
    with pytest.raises(DataError, match="allowed"):
        fault_free_episodes("ood", 0.01, only="payload")
