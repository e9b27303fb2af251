"""Reference bounds: privileged policies see the ground truth through the rollouts only;
the ood split is refused by every training, tuning and selection entry point."""

from __future__ import annotations

import numpy as np
import pytest

from maglev_gym.evaluation.chunks import Job, run_jobs
from maglev_gym.evaluation.interfaces import GroundTruth, PrivilegedPolicyError
from maglev_gym.evaluation.registry import (
    PolicyError,
    is_reference,
    make_policy,
    policy_label,
    register_policy,
)
from maglev_gym.evaluation.rollout import rollout, rollout_stream, rollout_vector
from maglev_gym.scenarios import HeldOutSplitError, Scenario, ScenarioSampler

# a short faulty episode: a flux bias at 0.1 s
SHORT = Scenario("short-bias-flux", 1, "", {"mode": "none"},
                 ({"type": "bias", "sensor": "flux", "onset": 0.1},), duration=0.25)


def test_oracle_specs_are_references():
    for spec in ("oracle-ftc", "oracle-i-ftc", "oracle-ftc:150", "oracle-i-ftc:0.5"):
        pol = make_policy(spec)
        assert pol.privileged is True and is_reference(spec)
    assert make_policy("oracle-ftc:150").delay == pytest.approx(0.15)
    assert policy_label("oracle-ftc:150") == "oracle-ftc:150"
    for spec in ("paper", "paper-ftc", "paper-i-ftc"):
        assert not is_reference(spec)


@pytest.mark.parametrize("delay", ["-5", "abc", "nan", "inf", " "])
def test_bad_oracle_delay_is_a_typed_error_naming_it(delay):
    with pytest.raises(PolicyError, match="delay|expected") as err:
        make_policy(f"oracle-ftc:{delay}")
    if delay.strip():
        assert repr(delay) in str(err.value)


def test_privileged_policy_refuses_to_act_without_ground_truth():
    pol = make_policy("oracle-ftc")
    with pytest.raises(PrivilegedPolicyError, match="ground truth"):
        pol.predict(np.array([0.01, 0.9, 10.0]))


def test_only_a_reference_may_be_privileged():
    class Sneaky:
        privileged = True

        def observe_truth(self, truth):
            pass

        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.zeros((len(np.atleast_2d(observation)), 1)), state

    register_policy("test-sneaky-privileged", lambda p, dt: Sneaky(), overwrite=True)
    with pytest.raises(PrivilegedPolicyError, match="not registered as a reference"):
        make_policy("test-sneaky-privileged")


class _Spy:
    """Records what the rollout hands it."""

    def __init__(self, privileged: bool):
        self.privileged = privileged
        self.truths: list[GroundTruth] = []
        self.calls = 0

    def observe_truth(self, truth):
        self.truths.append(truth)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.calls += 1
        return np.zeros((np.atleast_2d(observation).shape[0], 1)), state


def test_rollout_hands_ground_truth_to_privileged_policies_only():
    plain = _Spy(privileged=False)
    rec = rollout(plain, SHORT, 0)
    assert plain.truths == [] and plain.calls == len(rec.t)
    spy = _Spy(privileged=True)
    rec = rollout(spy, SHORT, 0)
    assert [g.k for g in spy.truths] == list(range(len(rec.t)))
    flux = np.array([g.fault_active[0, 1] for g in spy.truths])
    np.testing.assert_array_equal(flux, rec.fault_active[:, 1])
    assert spy.truths[-1].fault_onset[0, 1] == pytest.approx(0.1)
    vspy = _Spy(privileged=True)
    rollout_vector(vspy, SHORT, [0, 1])
    assert vspy.truths[0].fault_active.shape == (2, 3) and len(vspy.truths) == len(rec.t)


def _first_isolation(rec, sensor=1):
    hit = np.flatnonzero(rec.isolated_mask[:, sensor])
    return rec.t[hit[0]] if hit.size else None


@pytest.mark.parametrize(("spec", "delay"), [("oracle-ftc", 0.0), ("oracle-ftc:50", 0.05),
                                              ("oracle-i-ftc:20", 0.02)])
def test_oracle_isolates_the_faulty_sensor_delay_after_onset(spec, delay):
    rec = rollout(make_policy(spec), SHORT, 0)
    assert _first_isolation(rec) == pytest.approx(0.1 + delay, abs=1.5e-3)
    assert not rec.isolated_mask[:, [0, 2]].any()  # the healthy sensors are never isolated
    assert rec.metrics()["isolation_correct"] is True
    vec = rollout_vector(make_policy(spec), SHORT, [0, 1])
    np.testing.assert_array_equal(vec[0].isolated_mask, rec.isolated_mask)
    np.testing.assert_array_equal(vec[0].gap, rec.gap)


def test_oracle_in_chunks_and_streamed_equals_one_run():
    seeds = (0, 1, 2)
    one, = run_jobs([Job("oracle-ftc:10", (SHORT,) * 3, seeds)], mode="vector",
                    progress=False)
    chunked, = run_jobs([Job("oracle-ftc:10", (SHORT,) * 3, seeds)], mode="vector",
                        chunk_size=1, progress=False)
    assert one.rows == chunked.rows
    sums, _ = rollout_stream(make_policy("oracle-ftc:10"), SHORT, list(seeds))
    for row, s in zip(one.rows, sums, strict=True):
        assert s.metrics["isolation_correct"] == row["isolation_correct"] is True
        assert s.metrics["episode_return"] == pytest.approx(row["episode_return"], rel=1e-12)


def test_episode_return_is_the_env_reward_sum():
    import gymnasium as gym

    env = gym.make("MaglevEMS-v0", max_episode_steps=250, disable_env_checker=True)
    pol = make_policy("paper-ftc")
    obs, _ = env.reset(seed=3, options={"scenario": SHORT})
    total, done, start = 0.0, False, True
    while not done:
        a, _ = pol.predict(obs, episode_start=np.array([start]))
        start = False
        obs, r, te, tr, _ = env.step(np.asarray(a, dtype=np.float32))
        total += float(r)
        done = te or tr
    env.close()
    rec = rollout(make_policy("paper-ftc"), SHORT, 3)
    assert rec.metrics()["episode_return"] == pytest.approx(total, rel=1e-12)


# ------------------------------------------------------------- the ood guard
def test_ood_split_is_refused_by_every_training_tuning_and_selection_step(tmp_path):
    from training.fdi.data import GenerateConfig
    from training.fdi.dataset import load_arrays
    from training.fdi.episodes import EpisodeConfig, episode_spec
    from training.rl.sampler import RandomisedSampler

    for call in (lambda: episode_spec("ood", 0, EpisodeConfig()),
                 lambda: GenerateConfig({"train": 2, "ood": 2}),
                 lambda: EpisodeConfig(duration={"train": 3.0, "ood": 5.0}),
                 lambda: load_arrays(tmp_path, "ood"),
                 lambda: RandomisedSampler("ood")):
        with pytest.raises(HeldOutSplitError, match="'ood'"):
            call()
    assert isinstance(HeldOutSplitError("x"), ValueError)
    ScenarioSampler("ood")  # the evaluation reads it


def test_ood_split_is_not_a_choice_of_the_training_clis(capsys):
    from training.fdi.__main__ import main as fdi_main

    with pytest.raises(SystemExit):
        fdi_main(["evaluate", "--model", "shipped", "--split", "ood"])
    assert "ood" in capsys.readouterr().err


def test_harness_scores_the_ood_split():
    from maglev_gym.evaluation.evaluate import main as evaluate_main

    (res,) = evaluate_main(["--policy", "paper-ftc", "--split", "ood", "--episodes", "2",
                            "--vector", "--no-progress"])
    assert res["scenario"] == "split:ood" and len(res["per_seed"]) == 2
    assert all(r["scenario"].startswith("sampled-ood-") for r in res["per_seed"])
