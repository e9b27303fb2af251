"""Closed-form checks of maglev_gym.evaluation.metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fake_records import FakeRecord, sample_times

from maglev_gym.evaluation import metrics as m

_t = sample_times


def _record(**kw) -> FakeRecord:
    t = kw.pop("t", _t())
    base = dict(t=t, gap=np.full_like(t, 0.015), zddot=np.zeros_like(t),
                current=np.full_like(t, 10.0), voltage=np.full_like(t, 100.0))
    base.update(kw)
    return FakeRecord(**base)


# ------------------------------------------------------------------ RMS
def test_sine_rms_is_amplitude_over_sqrt2():
    t = _t(5.0)
    A = 0.3
    x = A * np.sin(2 * np.pi * 2.0 * t)  # whole periods after 0.5 s
    assert m.zddot_rms(t, x, transient=0.5) == pytest.approx(A / math.sqrt(2), rel=1e-3)


def test_rms_excludes_transient_and_uses_deviation():
    t = _t(2.0)
    cur = np.where(t < 0.5, 100.0, 10.0 + 2.0)  # huge start-up, then constant +2 A
    assert m.i_rms(t, cur, I_eq=10.0, transient=0.5) == pytest.approx(2.0)
    gap = 0.015 + np.where(t < 0.5, 0.01, 0.001)
    assert m.gap_rms(t, gap, G_o=0.015) == pytest.approx(0.001)
    assert m.gap_rms(t, gap, G_o=0.015, transient=0.0) > 0.001


def test_rms_empty_window_is_nan():
    t = _t(0.3)
    assert math.isnan(m.zddot_rms(t, np.ones_like(t), transient=0.5))


def test_peaks():
    t = _t(1.0)
    gap = 0.015 + 0.004 * np.sin(2 * np.pi * t) - 0.001
    assert m.gap_peak(gap, 0.015) == pytest.approx(0.005, rel=1e-4)
    u = 100.0 + np.where(t > 0.5, -250.0, 30.0)
    assert m.u_peak(u, 100.0) == pytest.approx(250.0)


def test_bad_shapes_and_transient_raise():
    with pytest.raises(m.MetricsError, match="shape"):
        m.window_rms(np.arange(3.0), np.arange(4.0))
    with pytest.raises(m.MetricsError, match="transient"):
        m.window_rms(np.arange(3.0), np.arange(3.0), transient=-1.0)


# ------------------------------------------------------------- settling
def test_settling_of_exponential_decay():
    # dG = P exp(-(t - t0)/tau) after t0: enters the 2 % band at t0 + tau ln(50).
    t = _t(10.0)
    t0, tau, P = 0.5, 0.4, 0.005
    dev = np.where(t < t0, 0.0, P * np.exp(-(t - t0) / tau))
    expected = tau * math.log(50.0)
    st = m.settling_time(t, dev, t0, settle_frac=0.02, settle_floor=0.0)
    assert st == pytest.approx(expected, abs=2e-3)
    # With a 1 mm floor (> 2 % of 5 mm) the band is 1 mm: tau ln(5).
    st = m.settling_time(t, dev, t0, settle_floor=1e-3)
    assert st == pytest.approx(tau * math.log(5.0), abs=2e-3)


def test_settling_step_and_special_cases():
    t = _t(3.0)
    dev = np.where((t >= 1.0) & (t < 2.0), 0.005, 0.0)  # out from 1.0 to 2.0 s
    # last outside sample is t = 1.999 -> settles at 2.0 s; from start 0.5 -> 1.5 s
    assert m.settling_time(t, dev, 0.5, settle_floor=0.0) == pytest.approx(1.5)
    assert math.isnan(m.settling_time(t, dev, None))
    assert m.settling_time(t, np.where(t > 2.5, 0.005, 0.0), 0.5, settle_floor=0.0) == math.inf
    assert m.settling_time(t, np.zeros_like(t), 0.5, settle_floor=0.0) == 0.0
    # inside the floor band all the time -> 0
    assert m.settling_time(t, np.full_like(t, 5e-4), 0.5, settle_floor=1e-3) == 0.0
    with pytest.raises(m.MetricsError, match="settle_frac"):
        m.settling_time(t, dev, 0.5, settle_frac=1.5)


# ------------------------------------------------------------ alarms
def test_detection_delay_and_false_alarms():
    t = np.arange(11) * 0.1  # 0.0 .. 1.0
    alarm = np.array([0, 1, 1, 0, 1, 0, 0, 0, 1, 1, 1], dtype=bool)
    onset = 0.55
    # first alarm at/after 0.55 s: t = 0.8
    assert m.detection_delay(t, alarm, onset) == pytest.approx(0.25)
    # rising edges at t = 0.1 and 0.4 (before onset) and 0.8 (after)
    assert m.false_alarms(t, alarm, onset) == 2
    assert m.false_alarms(t, alarm) == 3
    # alarm already on at the onset sample counts with zero delay
    assert m.detection_delay(t, alarm, 0.4) == pytest.approx(0.0)


def test_detection_nan_cases():
    t = np.arange(11) * 0.1
    alarm = np.array([0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0], dtype=bool)
    assert math.isnan(m.detection_delay(t, alarm, 0.5))       # missed
    assert math.isnan(m.detection_delay(t, alarm, math.inf))  # no fault
    assert math.isnan(m.detection_delay(t, alarm, 2.0))       # onset after the episode
    assert m.false_alarms(t, np.ones(11, dtype=bool)) == 1    # one edge, at k = 0


def test_isolation_correct():
    assert m.isolation_correct([-1, 0, 0], (0,), True) is True
    assert m.isolation_correct([-1, 0, 1], (0,), True) is False
    assert m.isolation_correct([-1, -1, -1], (0,), True) is False
    assert m.isolation_correct([-1, 2, -1], (), False) is True
    assert m.isolation_correct([-1, 2, 2], (), False) is False
    # scored against the set of faulty sensors: one of two is not correct
    assert m.isolation_correct([1], (0, 1), True) is False
    assert m.isolation_correct(None, (0, 1), True, isolated_mask=[[0, 0, 0], [1, 1, 0]]) is True
    assert m.isolation_correct(None, (0, 1), True, isolated_mask=[[1, 1, 1]]) is False


# ------------------------------------------------------------ episode
def test_episode_metrics_keys_and_values():
    t = _t(5.0)
    rec = _record(t=t, zddot=0.2 * np.sin(2 * np.pi * 4 * t))
    out = m.episode_metrics(rec)
    assert tuple(out) == m.METRIC_KEYS
    assert out["zddot_rms"] == pytest.approx(0.2 / math.sqrt(2), rel=1e-3)
    assert out["i_rms"] == 0.0 and out["gap_peak"] == 0.0 and out["u_peak"] == 0.0
    assert math.isnan(out["settling_time"])
    assert out["survived"] is True
    assert math.isnan(out["detection_delay"])
    assert out["false_alarms"] is None  # no detector: the figure does not exist
    assert out["isolation_correct"] is None
    assert out["duration"] == pytest.approx(5.0)


def test_episode_metrics_with_diagnoser_and_termination():
    t = _t(2.0)
    alarm = (t >= 1.05) | ((t >= 0.3) & (t < 0.31))
    isolated = np.where(t >= 1.1, 0, -1)
    rec = _record(t=t, alarm=alarm, isolated=isolated, fault_onset=1.0, fault_sensors=(0,),
                  truncated=False, terminated=True, gradient_start=0.5,
                  gap=np.where(t > 1.9, 0.03, 0.015))
    out = m.episode_metrics(rec)
    assert out["detection_delay"] == pytest.approx(0.05, abs=1e-9)
    assert out["false_alarms"] == 1
    assert out["isolation_correct"] is True
    assert out["survived"] is False
    assert out["settling_time"] == math.inf


def test_aggregate():
    rows = [
        {"zddot_rms": 0.2, "survived": True, "detection_delay": 0.1, "false_alarms": 1,
         "isolation_correct": True, "settling_time": math.nan},
        {"zddot_rms": 0.4, "survived": False, "detection_delay": math.nan, "false_alarms": 0,
         "isolation_correct": False, "settling_time": math.nan},
        {"zddot_rms": 0.6, "survived": True, "detection_delay": 0.3, "false_alarms": 2,
         "isolation_correct": None, "settling_time": math.nan},
    ]
    a = m.aggregate(rows)
    assert a["zddot_rms"] == pytest.approx(0.4)
    assert a["survived"] == pytest.approx(2 / 3)
    assert a["detection_delay"] == pytest.approx(0.2)
    assert a["false_alarms"] == pytest.approx(1.0)
    assert a["isolation_correct"] == pytest.approx(0.5)
    assert math.isnan(a["settling_time"])
    assert a["n_seeds"] == 3
    assert m.aggregate([{"isolation_correct": None}])["isolation_correct"] is None
    with pytest.raises(m.MetricsError):
        m.aggregate([])


def test_settling_instants_is_the_one_rule():
    """The batched rule equals the per-episode figure, row by row, and its edge cases."""
    t = np.arange(6) * 0.1
    dev = np.array([[0.0, 5e-3, 2e-3, 5e-4, 1e-4, 0.0],    # leaves the 1 mm band last at t=0.2
                    [0.0, 1e-4, 2e-4, 1e-4, 0.0, 0.0],     # never outside the 1 mm floor
                    [0.0, 1e-3, 2e-3, 3e-3, 4e-3, 5e-3],   # still outside at the end
                    [0.0, np.nan, 0.0, 0.0, 0.0, 0.0]])    # non-finite
    inst = m.settling_instants(t, np.abs(dev))
    assert inst[0] == pytest.approx(0.3) and inst[1] == -np.inf
    assert inst[2] == np.inf and inst[3] == np.inf
    for row, want in zip(dev, (0.3 - 0.05, 0.0, np.inf, np.inf), strict=True):
        assert m.settling_time(t, row, 0.05) == pytest.approx(want)


# ------------------------------------------------------------ not reached
def _lost_at(t_lost: float, **kw) -> FakeRecord:
    """An FDI episode terminated at ``t_lost`` that never alarmed or isolated."""
    t = _t(t_lost)
    return _record(t=t, alarm=np.zeros(t.size, bool), isolated=np.full(t.size, -1),
                   truncated=False, terminated=True, **kw)


def test_episode_lost_before_the_onset_has_no_fault_figures():
    """Lost at 0.2 s, fault at 2 s: the fault figures were never reached (not True, not 0)."""
    out = m.episode_metrics(_lost_at(0.2, fault_onset=2.0, fault_sensors=(0,)))
    assert out["isolation_correct"] is None and out["false_alarms"] is None
    assert math.isnan(out["detection_delay"]) and out["survived"] is False
    assert math.isnan(out["zddot_rms"])  # before the RMS window too
    # lost after the onset: the figures exist (nothing isolated: wrong, no alarm: missed)
    after = m.episode_metrics(_lost_at(2.5, fault_onset=2.0, fault_sensors=(0,)))
    assert after["isolation_correct"] is False and after["false_alarms"] == 0
    assert math.isnan(after["detection_delay"])
    # a full-length episode whose fault would start after its end is a fault-free episode
    full = m.episode_metrics(_record(t=_t(1.0), alarm=np.zeros(1001, bool),
                                     isolated=np.full(1001, -1), fault_onset=2.0,
                                     fault_sensors=(0,)))
    assert full["isolation_correct"] is True and full["false_alarms"] == 0
    # a fault-free scenario's lost episode: its window is the episode, the figures exist
    free = m.episode_metrics(_lost_at(0.2))
    assert free["isolation_correct"] is True and free["false_alarms"] == 0


def test_episode_lost_before_the_gradient_has_no_settling_time():
    assert math.isnan(m.episode_metrics(_lost_at(0.2, gradient_start=0.5))["settling_time"])
    assert m.episode_metrics(_lost_at(0.8, gradient_start=0.5,
                                      gap=np.full(801, 0.03)))["settling_time"] == math.inf


def test_streaming_agrees_on_not_reached():
    recs = [_lost_at(0.2, fault_onset=2.0, fault_sensors=(0,), gradient_start=0.5),
            _lost_at(2.5, fault_onset=2.0, fault_sensors=(0,))]
    keys = ("G_o", "I_eq", "u_o", "gradient_start", "fault_onset", "fault_sensors")
    for r in recs:
        sm = m.StreamingMetrics([{k: getattr(r, k) for k in keys}], diagnoser=True)
        for k in range(r.t.size):
            sm.add(np.ones(1, bool), r.t[k:k + 1], r.gap[k:k + 1], r.zddot[k:k + 1],
                   r.current[k:k + 1], r.voltage[k:k + 1], r.alarm[k:k + 1],
                   r.isolated[k:k + 1])
        got, want = sm.result(0, True, False), m.episode_metrics(r)
        for key in ("isolation_correct", "false_alarms", "detection_delay", "settling_time"):
            assert (got[key] is None) == (want[key] is None), key
            if want[key] is not None:
                assert got[key] == pytest.approx(want[key], nan_ok=True), key


def test_aggregate_states_its_denominators():
    rows = [m.episode_metrics(_lost_at(0.2, fault_onset=2.0, fault_sensors=(0,))),
            m.episode_metrics(_lost_at(2.5, fault_onset=2.0, fault_sensors=(0,))),
            m.episode_metrics(_record(t=_t(3.0), alarm=_t(3.0) >= 2.01,
                                      isolated=np.where(_t(3.0) >= 2.01, 0, -1),
                                      fault_onset=2.0, fault_sensors=(0,)))]
    a = m.aggregate(rows)
    n = a["n_per_figure"]
    assert a["n_seeds"] == 3 and set(n) == set(m.METRIC_KEYS)
    # isolation over the two episodes that reached the fault: one right, one wrong
    assert a["isolation_correct"] == pytest.approx(0.5) and n["isolation_correct"] == 2
    assert a["false_alarms"] == 0.0 and n["false_alarms"] == 2
    assert a["detection_delay"] == pytest.approx(0.01) and n["detection_delay"] == 1
    assert n["zddot_rms"] == 2 and n["survived"] == 3  # RMS over those with a window
    ci = m.confidence_intervals(rows)
    assert all(ci[k]["n"] == n[k] for k in ci if ci[k] is not None)


def test_tables_print_the_denominator_below_the_episode_count():
    from maglev_gym.evaluation.evaluate import format_table
    from maglev_gym.evaluation.leaderboard import _cell

    metrics = {"zddot_rms": 0.25, "survived": 0.5, "isolation_correct": None,
               "n_seeds": 4,
               "n_per_figure": {"zddot_rms": 2, "survived": 4, "isolation_correct": 0}}
    table = format_table([{"scenario": "s", "policy": "p", "metrics": metrics}])
    row = next(ln for ln in table.splitlines() if ln.startswith("s ")).split()
    assert "0.25" in row and "(2)" in row and row[row.index("0.25") + 1] == "(2)"
    assert "0.50" in row and row[row.index("0.50") + 1] != "(4)"
    fig = {"mean": 0.25, "low": 0.2, "high": 0.3, "n": 2}
    assert _cell(fig, 1.0, 4).endswith(" (2)") and not _cell(fig, 1.0, 2).endswith(")")
    assert _cell(None, 1.0, 4) == "-"
