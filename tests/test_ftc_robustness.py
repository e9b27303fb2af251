"""Robustness of ``paper-ftc`` and ``paper-i-ftc``.

* invalid readings: a non-finite or out-of-range reading isolates its sensor at
  once, and no signal derived from it votes;
* several faults: a set of isolated sensors, reconfiguration from what is left,
  and a signalled fail-safe mode where the redundancy is exhausted.
"""

from __future__ import annotations

import numpy as np
import pytest

from baselines.fdi import paper_ftc
from baselines.fdi.kernel import SENSORS, STATE_INDEX
from baselines.fdi.robustness import CASES, case, fault
from maglev_gym.evaluation import Diagnosis, make_policy, rollout_stream, rollout_vector
from maglev_gym.scenarios.scenario import Scenario

SEEDS = list(range(10))


def scenario(name: str, faults, track=None, params=None) -> Scenario:
    return case(name, faults, track, params)


def survived(policy, sc: Scenario, seeds=SEEDS) -> int:
    sums, _ = rollout_stream(policy, sc, seeds)
    return sum(bool(e.metrics["survived"]) for e in sums)


# ------------------------------------------------------------ invalid readings
INVALID = {
    "nan-gap": ("gap", fault("dropout", "gap", value="nan")),
    "nan-flux": ("flux", fault("dropout", "flux", value="nan")),
    "nan-current": ("current", fault("dropout", "current", value="nan")),
    "nan-flux-50ms": ("flux", fault("dropout", "flux", value="nan") | {"duration": 0.05}),
    "range-gap-high": ("gap", fault("dropout", "gap", value=0.06)),
    "range-flux-high": ("flux", fault("dropout", "flux", value=3.0)),
    "range-current-low": ("current", fault("dropout", "current", value=-100.0)),
    "range-current-bias": ("current", fault("bias", "current", magnitude=500.0)),
}


@pytest.mark.parametrize("name", list(INVALID))
def test_invalid_reading_isolated_at_once_and_survived(name):
    sensor, spec = INVALID[name]
    sc = scenario(name, [spec])
    pol = paper_ftc()
    recs = rollout_vector(pol, sc, SEEDS[:4])
    for rec in recs:
        m = rec.metrics()
        assert m["survived"]
        assert m["detection_delay"] <= 1.5e-3  # the first invalid reading
        assert int(rec.isolated[-1]) == SENSORS.index(sensor)
        assert np.all(np.isfinite(rec.signals["gap_used"]))
    assert survived(pol, sc) == len(SEEDS)


def test_nan_current_feeds_the_measured_gap():
    """A NaN current does not drive the calculated gap to its clip, isolate the gap sensor
    and feed the loop ~57 mm: the voted gap follows the true one."""
    sc = scenario("nan-current", [INVALID["nan-current"][1]])
    rec = rollout_vector(paper_ftc(), sc, [0])[0]
    k = int(1.0 / 1e-3) + 5
    used = rec.signals["gap_used"][k:]
    assert rec.truncated and not rec.terminated
    assert np.max(np.abs(used - rec.gap[k:])) < 2e-3


def test_nan_never_worse_than_paper():
    for name in ("nan-gap", "nan-flux", "nan-current"):
        sc = scenario(name, [INVALID[name][1]])
        assert survived(paper_ftc(), sc) >= survived(make_policy("paper"), sc)


# ------------------------------------------------- several faults, fail-safe
DOUBLE_SURVIVED = ("gap-bias+current-bias", "gap-failure+current-bias",
                   "current-bias-1s+gap-failure-2s")


@pytest.mark.parametrize("name", DOUBLE_SURVIVED)
def test_double_faults_survived_and_failsafe_signalled(name):
    sc = CASES[name]
    assert survived(paper_ftc(), sc) == len(SEEDS)
    recs = rollout_vector(paper_ftc(), sc, SEEDS)
    for rec in recs:
        assert rec.alarm[-1]
        assert not rec.isolated_mask[-1][SENSORS.index("flux")]  # never the healthy flux
    # the redundancy exhausted and said so in part of the seeds (the others end with
    # one isolation, gap or current, that the residuals cannot refine)
    assert sum(rec.signals["failsafe"][-1] == 1.0 for rec in recs) >= 3


@pytest.mark.parametrize("name", ["gap-failure+current-gain", "gap-failure+flux-bias"])
def test_double_faults_without_redundancy_are_signalled(name):
    """One healthy sensor left and the two faults at once: no analytic redundancy to
    isolate the second; the gap isolation is kept (not replaced by a wrong one)."""
    recs = rollout_vector(paper_ftc(), CASES[name], SEEDS[:5])
    assert all(int(r.isolated[-1]) == SENSORS.index("gap") for r in recs)
    assert all(r.alarm[-1] for r in recs)


def test_mask_holds_several_sensors():
    sc = case("nan-gap+current", [fault("dropout", "gap", value="nan"),
                                   fault("dropout", "current", value="nan", onset=2.0)])
    pol = paper_ftc()
    rec = rollout_vector(pol, sc, [0])[0]
    k1, k2 = int(1.5 / 1e-3), len(rec.t) - 1
    assert int(rec.isolated[k1]) == SENSORS.index("gap")
    assert int(rec.isolated[k2]) == SENSORS.index("gap")  # the first isolated sensor
    assert rec.signals["failsafe"][k1] == 0.0 and rec.signals["failsafe"][k2] == 1.0
    st = pol.fdi.initial_state(1)
    st[0, STATE_INDEX["isolated_mask"]] = 5.0  # gap and current
    np.testing.assert_array_equal(pol.fdi.isolated_mask(st), [[True, False, True]])
    d = pol.fdi.diagnosis(st)
    assert isinstance(d, Diagnosis)
    np.testing.assert_array_equal(d.isolated_mask, [[True, False, True]])


# ------------------------------------------------- plant drift (R_factor, payload)
R_GUARANTEED = (0.9, 1.15, 1.4)
PAYLOAD_GUARANTEED = (-50.0, 0.0, 50.0)
TRACKS = {"rough": {"mode": "stochastic"}, "gradient": {"mode": "deterministic"}}


def _plant_batch(faults, r_factors=R_GUARANTEED, payloads=PAYLOAD_GUARANTEED,
                 seeds=range(20)):
    """One env per (track, R_factor, payload, seed), as per-env scenarios."""
    scs, sds = [], []
    for tn, tr in TRACKS.items():
        for rf in r_factors:
            for pl in payloads:
                sc = case(f"{tn}-R{rf}-pl{pl}", faults, tr, {"R_factor": rf, "payload": pl})
                for s in seeds:
                    scs.append(sc)
                    sds.append(s)
    return scs, sds


def test_no_false_alarm_over_the_stated_drift_range():
    """R_factor 0.9-1.4 and payload -50..+50 kg, rough and gradient tracks, 20 seeds:
    no alarm at all on fault-free runs."""
    scs, sds = _plant_batch([])
    sums, _ = rollout_stream(paper_ftc(), scs, sds)
    assert all(e.metrics["survived"] for e in sums)
    alarmed = [(e.scenario, e.seed) for e in sums if e.metrics["false_alarms"]]
    assert not alarmed


def test_gap_failure_survived_over_the_stated_drift_range():
    scs, sds = _plant_batch([CASES["R1.4-gap-failure-rough"].faults[0]])
    sums, _ = rollout_stream(paper_ftc(), scs, sds)
    lost = [(e.scenario, e.seed) for e in sums if not e.metrics["survived"]]
    assert not lost
    assert all(e.metrics["isolation_correct"] for e in sums)
    assert all(e.metrics["false_alarms"] == 0 for e in sums)


def test_resistance_estimate_converges():
    sc = case("R1.3", [], {"mode": "stochastic"}, {"R_factor": 1.3})
    rec = rollout_vector(paper_ftc(), sc, [0])[0]
    assert abs(rec.signals["R_estimate"][-1] - 13.0) < 0.3


# ------------------------------------------------------ never worse than no FDI
def _never_worse(scenarios, seeds):
    paper, ftc = make_policy("paper"), make_policy("paper-ftc")
    worse = []
    for sc in scenarios:
        a, _ = rollout_stream(paper, sc, list(seeds))
        b, _ = rollout_stream(ftc, sc, list(seeds))
        for ea, eb in zip(a, b, strict=True):
            if ea.metrics["survived"] and not eb.metrics["survived"]:
                worse.append((getattr(sc, "name", sc), ea.seed))
    return worse


FAST_NEVER_WORSE = ("nominal-gradient", "nominal-rough", "bias-current", "gain-current",
                    "stuck-current", "intermittent-current", "noise-flux", "bias-gap")


def test_never_worse_than_no_fdi_fast_subset():
    scs = list(FAST_NEVER_WORSE) + [CASES[n] for n in ("nan-current", "range-current",
                                                       "gap-bias+current-bias", "R1.4-rough")]
    assert _never_worse(scs, range(10)) == []


@pytest.mark.slow
def test_never_worse_than_no_fdi_catalogue_and_cases():
    """Wherever ``paper`` survives, ``paper-ftc`` survives too: the whole catalogue and
    every robustness case, 20 seeds."""
    from maglev_gym.scenarios import list_scenarios

    assert _never_worse(list_scenarios() + list(CASES.values()), range(20)) == []


# ------------------------------------------ payload (paper-i-ftc), flux/current faults
PAYLOADS_I = (-100.0, 100.0, 200.0)  # -10 %, +10 %, +20 % of the 1000 kg carriage
R_EXTREMES = (0.9, 1.4)


def test_payload_variant_no_false_alarm_and_gap_failure_survived():
    """paper-i-ftc, R_factor 0.9 / 1.4 x payload -10 / +10 / +20 %, rough and gradient,
    20 seeds: no alarm fault-free (the Kalman filter is linearised at the operating point the
    FDI learns at start-up, which a payload moves), the gap failure survived and isolated."""
    pol = make_policy("paper-i-ftc")
    scs, sds = _plant_batch([], R_EXTREMES, PAYLOADS_I)
    sums, _ = rollout_stream(pol, scs, sds)
    assert all(e.metrics["survived"] for e in sums)
    assert not [(e.scenario, e.seed) for e in sums if e.metrics["false_alarms"]]
    scs, sds = _plant_batch([CASES["R1.4-gap-failure-rough"].faults[0]], R_EXTREMES, PAYLOADS_I)
    sums, _ = rollout_stream(pol, scs, sds)
    assert not [(e.scenario, e.seed) for e in sums if not e.metrics["survived"]]
    assert all(e.metrics["isolation_correct"] for e in sums)
    assert all(e.metrics["false_alarms"] == 0 for e in sums)


def test_operating_point_learnt_under_payload():
    """The start-up window's operating point: at +20 % payload the flux and current sit
    about sqrt(1.2) above (B_o, I_o); linearised there, the Kalman gap estimate has no
    standing offset after the gradient (0.9 mm when linearised at (B_o, I_o))."""
    sc = case("pl200", [], {"mode": "deterministic"}, {"payload": 200.0})
    recs = rollout_vector(make_policy("paper-i-ftc"), sc, list(range(5)))
    late = np.array([r.signals["residual_me"][3500:].mean() for r in recs])
    assert np.all(np.abs(late) < 4.5e-4) and abs(late.mean()) < 2e-4, late


@pytest.mark.parametrize("name", ["bias-flux", "stuck-flux", "bias-current"])
def test_flux_and_current_steps_isolated(name):
    """The circuit law on low-passed signals keeps its noise far below the flux step's
    kick (N A dB) and the current bias (-R dI): bias-flux survived and isolated in every
    seed (0 of 20 with the raw-difference residual at h_u = 9.9 V), a current bias
    isolated as the current (10 of 20 before), a stuck flux survived in 19 of 20."""
    from maglev_gym.evaluation.rollout import rollout_vector as rv

    recs = rv(paper_ftc(), name, list(range(20)), record_signals=False)
    sensor = name.split("-")[1]
    iso = [int(r.isolated[-1]) for r in recs]
    surv = sum(bool(r.metrics()["survived"]) for r in recs)
    if name == "stuck-flux":
        assert surv >= 19
    else:
        assert surv == 20
        assert iso == [SENSORS.index(sensor)] * 20
