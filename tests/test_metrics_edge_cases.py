"""Scoring edge cases: detection delay, isolation of several faulty sensors, the RMS
window (the metrics, streamed and recorded alike)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fake_records import FakeRecord, sample_times

from maglev_gym.evaluation import Diagnosis, as_diagnosis, rollout, rollout_stream
from maglev_gym.evaluation import metrics as m
from maglev_gym.scenarios import Scenario, get_scenario

QUIET = {"gap_noise": 0.0, "flux_noise": 0.0, "current_noise": 0.0, "accel_noise": 0.0}



_t = sample_times
Rec = FakeRecord


def _rec(**kw) -> Rec:
    t = kw.pop("t", _t())
    base = dict(t=t, gap=0.015 + 1e-4 * np.sin(7 * t), zddot=0.1 * np.sin(3 * t),
                current=10.0 + 0.1 * np.cos(5 * t), voltage=np.full_like(t, 100.0))
    base.update(kw)
    return Rec(**base)


def _streamed(rec: Rec, transient=None) -> dict:
    meta = [{"G_o": rec.G_o, "I_eq": rec.I_eq, "u_o": rec.u_o,
             "gradient_start": rec.gradient_start, "fault_onset": rec.fault_onset,
             "fault_sensors": rec.fault_sensors,
             "fault_sensor_onsets": rec.fault_sensor_onsets}]
    diag = rec.alarm is not None or rec.isolated is not None or rec.isolated_mask is not None
    sm = m.StreamingMetrics(meta, diag, transient)
    n = rec.t.size
    for k in range(n):
        alarm = None if rec.alarm is None else rec.alarm[k:k + 1]
        iso = (np.full(1, -1) if rec.isolated is None else rec.isolated[k:k + 1]) if diag \
            else None
        mask = None if rec.isolated_mask is None else rec.isolated_mask[k:k + 1]
        sm.add(np.ones(1, dtype=bool), rec.t[k:k + 1], rec.gap[k:k + 1], rec.zddot[k:k + 1],
               rec.current[k:k + 1], rec.voltage[k:k + 1],
               alarm if alarm is not None else (np.zeros(1, bool) if diag else None),
               iso, mask)
    return sm.result(0, rec.terminated, rec.truncated)


def _both(rec: Rec, **kw) -> tuple[dict, dict]:
    return m.episode_metrics(rec, **kw), _streamed(rec, kw.get("transient"))


# ---------------------------------------------------------- detection delay
@pytest.mark.parametrize("raised_at", [0.2, 0.5, 0.999])
def test_alarm_latched_before_the_onset_is_a_false_alarm_not_a_zero_delay(raised_at):
    # the R_factor 1.1 + gap failure case: the FDI alarms before the onset and stays latched
    t = _t(2.0)
    alarm = t >= raised_at
    rec = _rec(t=t, alarm=alarm, isolated=np.where(alarm, 0, -1), fault_onset=1.0,
               fault_sensors=(0,))
    for res in _both(rec):
        assert math.isnan(res["detection_delay"])
        assert res["false_alarms"] >= 1
        assert res["isolation_correct"] is True


def test_alarm_that_drops_and_rises_after_the_onset_is_a_detection():
    t = _t(2.0)
    alarm = ((t >= 0.3) & (t < 0.6)) | (t >= 1.25)
    rec = _rec(t=t, alarm=alarm, isolated=np.full(t.size, -1), fault_onset=1.0,
               fault_sensors=(0,))
    for res in _both(rec):
        assert res["detection_delay"] == pytest.approx(0.25)
        assert res["false_alarms"] == 1


# ---------------------------------------------------------- isolation
def test_one_of_two_faulty_sensors_isolated_is_not_correct():
    # gap failure + current bias; a single-int diagnoser isolates the gap sensor
    t = _t(2.0)
    iso = np.where(t >= 1.1, 0, -1)
    rec = _rec(t=t, alarm=t >= 1.1, isolated=iso, fault_onset=1.0, fault_sensors=(0, 2))
    for res in _both(rec):
        assert res["isolation_correct"] is False
    # the other one alone: still not correct
    rec = _rec(t=t, alarm=t >= 1.1, isolated=np.where(t >= 1.1, 2, -1), fault_onset=1.0,
               fault_sensors=(0, 2))
    assert all(r["isolation_correct"] is False for r in _both(rec))


@pytest.mark.parametrize("last_row, expected", [
    ([True, False, True], True),
    ([True, False, False], False),
    ([False, False, True], False),
    ([True, True, True], False),
    ([False, False, False], False),
])
def test_isolated_mask_is_scored_as_a_set(last_row, expected):
    t = _t(1.5)
    mask = np.zeros((t.size, 3), dtype=bool)
    mask[-1] = last_row
    rec = _rec(t=t, alarm=t >= 1.1, isolated=np.full(t.size, 0), isolated_mask=mask,
               fault_onset=1.0, fault_sensors=(0, 2))
    for res in _both(rec):
        assert res["isolation_correct"] is expected


def test_fault_starting_after_the_episode_is_not_in_the_faulty_set():
    t = _t(2.0)
    iso = np.where(t >= 1.1, 0, -1)
    # the current fault would start at 3 s: only the gap is faulty within the episode
    rec = _rec(t=t, alarm=t >= 1.1, isolated=iso, fault_onset=1.0, fault_sensors=(0, 2),
               fault_sensor_onsets=(1.0, 3.0))
    assert all(r["isolation_correct"] is True for r in _both(rec))
    rec = _rec(t=t, alarm=t >= 1.1, isolated=iso, fault_onset=1.0, fault_sensors=(0, 2),
               fault_sensor_onsets=(1.0, 1.5))
    assert all(r["isolation_correct"] is False for r in _both(rec))


@pytest.mark.parametrize("iso_last, sensors, in_ep, expected", [
    (0, (0,), True, True), (1, (0,), True, False), (-1, (0,), True, False),
    (-1, (), False, True), (2, (), False, False), (-1, (0,), False, True),
])
def test_single_fault_results_unchanged(iso_last, sensors, in_ep, expected):
    iso = [-1, -1, iso_last]
    assert m.isolation_correct(iso, sensors, in_ep) is expected


def test_diagnosis_isolated_mask_field_and_as_diagnosis():
    d = Diagnosis(np.zeros(2, bool), np.full(2, -1), np.zeros(2, np.int64))
    assert d.isolated_mask is None
    d3 = as_diagnosis((np.zeros(2, bool), np.full(2, -1), np.zeros(2)), 2)
    assert d3.isolated_mask is None
    mask = np.array([[1, 0, 1], [0, 0, 0]], dtype=bool)
    d4 = as_diagnosis(Diagnosis(np.ones(2, bool), np.array([0, -1]), np.zeros(2), mask), 2)
    np.testing.assert_array_equal(d4.isolated_mask, mask)
    with pytest.raises(TypeError, match="isolated_mask"):
        as_diagnosis((np.ones(2, bool), np.zeros(2), np.zeros(2), np.zeros((3, 3), bool)), 2)


class _MaskDiagnoser:
    """Holds the voltage; isolates gap and current from ``t >= 0.02`` s."""

    def __init__(self, with_mask: bool) -> None:
        self.with_mask = with_mask

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.atleast_2d(observation)
        k = 0 if state is None or (episode_start is not None and np.all(episode_start)) \
            else state + 1
        return np.zeros((obs.shape[0], 1)), k

    def diagnosis(self, state):
        n = 1 if not hasattr(self, "_n") else self._n
        on = state * 1e-3 >= 0.02
        iso = np.full(n, 0 if on else -1)
        alarm = np.full(n, on)
        if not self.with_mask:
            return Diagnosis(alarm, iso, np.zeros(n, np.int64))
        mask = np.zeros((n, 3), dtype=bool)
        mask[:, [0, 2]] = on
        return Diagnosis(alarm, iso, np.zeros(n, np.int64), mask)


@pytest.mark.parametrize("with_mask", [False, True])
def test_rollout_records_the_mask_and_scores_two_sensor_faults(with_mask):
    sc = Scenario("two-sensors", 1, "gap and current faults", {"mode": "none"},
                  ({"type": "bias", "sensor": "gap", "onset": 0.01},
                   {"type": "bias", "sensor": "current", "onset": 0.01}), duration=0.04)
    pol = _MaskDiagnoser(with_mask)
    rec = rollout(pol, sc, seed=0, env_kwargs={"sensors": QUIET})
    assert (rec.isolated_mask is not None) is with_mask
    assert rec.fault_sensors == (0, 2) and rec.fault_sensor_onsets == (0.01, 0.01)
    assert rec.metrics()["isolation_correct"] is with_mask
    pol._n = 2
    sums, _ = rollout_stream(pol, sc, [0, 1], env_kwargs={"sensors": QUIET})
    assert [s.metrics["isolation_correct"] for s in sums] == [with_mask, with_mask]


# ---------------------------------------------------------- transient
@pytest.mark.parametrize("transient", [5.001, 10.0, 1e6])
def test_transient_longer_than_the_episode_is_rejected(transient):
    rec = _rec()
    with pytest.raises(m.MetricsError, match=r"transient.*longer than the episode.*5"):
        m.episode_metrics(rec, transient=transient)
    with pytest.raises(m.MetricsError, match=r"transient.*longer than the episode"):
        _streamed(rec, transient)


def test_transient_within_the_episode_and_the_lenient_cases():
    rec = _rec()
    a, b = _both(rec, transient=5.0)
    assert math.isfinite(a["zddot_rms"]) and a["zddot_rms"] == pytest.approx(b["zddot_rms"])
    # an episode ended by termination may end before the window: NaN, no error
    early = _rec(t=_t(0.3), truncated=False, terminated=True)
    for res in _both(early, transient=0.5):
        assert math.isnan(res["zddot_rms"])
    # the default transient on a short episode: NaN, no error (as before)
    short = _rec(t=_t(0.2))
    for res in _both(short):
        assert math.isnan(res["zddot_rms"])
    # values unchanged by the check
    assert m.episode_metrics(rec) == m.episode_metrics(rec, transient=m.TRANSIENT)


def test_cli_rejects_a_transient_longer_than_the_episode(capsys, tmp_path):
    from maglev_gym.evaluation.evaluate import main

    with pytest.raises(SystemExit):
        main(["--scenario", "nominal-rough", "--policy", "paper", "--seeds", "1",
              "--transient", "10"])
    err = capsys.readouterr().err
    assert "--transient 10" in err and "5 s" in err
    path = tmp_path / "short.json"
    sc = get_scenario("nominal-rough").replace(name="short", duration=0.2)
    path.write_text(sc.to_json())
    with pytest.raises(SystemExit):
        main(["--scenario", str(path), "--policy", "paper", "--seeds", "1",
              "--transient", "0.3"])
    assert "0.2 s" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--split", "test", "--episodes", "1", "--policy", "paper", "--transient", "6"])



def test_rfactor_gap_failure_run_never_scores_a_latched_alarm_as_a_detection():
    """End to end (R_factor 1.1 + gap failure): whatever the FDI does, a delay is only
    ever measured from an alarm that rises at or after the onset."""
    from maglev_gym.evaluation.registry import make_policy
    from maglev_gym.evaluation.rollout import rollout_vector

    sc = get_scenario("paper-gap-failure-rough")
    sc = sc.replace(name="rf-gap", params={"R_factor": 1.1}, duration=1.6)
    recs = rollout_vector(make_policy("paper-ftc"), sc, [0, 1, 2, 3])
    for rec in recs:
        res = rec.metrics()
        a = rec.alarm
        rising = a & ~np.concatenate(([False], a[:-1]))
        after = np.flatnonzero(rising & (rec.t >= rec.fault_onset))
        if after.size:
            assert res["detection_delay"] == pytest.approx(rec.t[after[0]] - rec.fault_onset)
        else:
            assert math.isnan(res["detection_delay"])
        assert res["false_alarms"] == int(np.count_nonzero(rising & (rec.t < rec.fault_onset)))
        if a[rec.t < rec.fault_onset].any() and a[rec.t >= rec.fault_onset].all():
            assert math.isnan(res["detection_delay"]) and res["false_alarms"] >= 1
