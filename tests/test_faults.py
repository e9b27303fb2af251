"""Tests of maglev_gym.faults: each fault type's effect, windows, labels, specs, FaultSet."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import ClassVar

import numpy as np
import pytest

from maglev_gym.faults import (
    DEFAULT_MAGNITUDES,
    FAULT_REGISTRY,
    FAULT_TYPE_IDS,
    FAULT_TYPES,
    BiasFault,
    Fault,
    FaultError,
    FaultSet,
    fault_type_id,
    fault_type_name,
    make_fault,
    make_faults,
    register_fault,
)
from maglev_gym.sensors import SENSOR_NAMES

DT = 1e-3
SENSORS3 = ("gap", "flux", "current")


def run(fault: Fault, t: np.ndarray, y: np.ndarray, seed: int = 0):
    """Apply ``fault`` over a time history; return outputs, labels, window flags."""
    rng = np.random.default_rng(seed)
    fault.reset(rng)
    out = np.empty_like(y)
    label = np.empty(t.shape, dtype=bool)
    active = np.empty(t.shape, dtype=bool)
    for k in range(t.size):
        out[k] = fault.apply(float(t[k]), float(y[k]), rng)
        label[k] = fault.label(float(t[k]))
        active[k] = fault.window_active(float(t[k]))
    return out, label, active


def grid(n: int = 3000) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) * DT
    return t, 0.015 + 0.002 * t  # a ramp, so stuck/drift/gain are distinguishable


def window(t: np.ndarray, onset: float, duration: float | None) -> np.ndarray:
    end = math.inf if duration is None else onset + duration
    return (t >= onset) & (t < end)


# ------------------------------------------------------------ deterministic types
@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ({"type": "bias", "magnitude": 0.002}, lambda t, y: y + 0.002),
        ({"type": "drift", "magnitude": 0.01}, lambda t, y: y + 0.01 * (t - 1.0)),
        ({"type": "gain", "magnitude": 0.8}, lambda t, y: 0.8 * y),
        ({"type": "dropout"}, lambda t, y: np.zeros_like(y)),
        ({"type": "dropout", "value": 0.007}, lambda t, y: np.full_like(y, 0.007)),
    ],
    ids=["bias", "drift", "gain", "dropout", "dropout-value"],
)
@pytest.mark.parametrize("duration", [None, 0.5])
def test_deterministic_faults_exact_inside_window_only(spec, expected, duration):
    t, y = grid()
    fault = make_fault({**spec, "sensor": "gap", "onset": 1.0, "duration": duration})
    out, label, active = run(fault, t, y)
    w = window(t, 1.0, duration)
    assert w.sum() == (2000 if duration is None else 500)
    np.testing.assert_allclose(out[w], expected(t, y)[w], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(out[~w], y[~w])
    np.testing.assert_array_equal(active, w)
    np.testing.assert_array_equal(label, w)


def test_dropout_nan():
    t, y = grid()
    fault = make_fault({"type": "dropout", "sensor": "flux", "onset": 1.0, "value": "NaN"})
    assert fault.to_dict()["value"] == "nan"
    out, label, _ = run(fault, t, y)
    w = window(t, 1.0, None)
    assert np.isnan(out[w]).all()
    assert not np.isnan(out[~w]).any()
    np.testing.assert_array_equal(label, w)


def test_stuck_holds_last_pre_onset_value_then_recovers():
    t, y = grid()
    fault = make_fault({"type": "stuck", "sensor": "current", "onset": 1.0, "duration": 0.5})
    out, label, _ = run(fault, t, y)
    w = window(t, 1.0, 0.5)
    first = np.flatnonzero(w)[0]
    np.testing.assert_array_equal(out[w], np.full(w.sum(), y[first - 1]))
    np.testing.assert_array_equal(out[~w], y[~w])
    np.testing.assert_array_equal(label, w)


def test_stuck_from_first_step_holds_first_reading_and_reset_clears():
    t, y = grid(100)
    fault = make_fault({"type": "stuck", "sensor": "gap", "onset": 0.0})
    out, _, _ = run(fault, t, y)
    np.testing.assert_array_equal(out, np.full(100, y[0]))
    out2, _, _ = run(fault, t, y + 1.0)  # run() resets: the old held value is gone
    np.testing.assert_array_equal(out2, np.full(100, y[0] + 1.0))


# ----------------------------------------------------------------- random types
def test_noise_has_requested_std_inside_window_only():
    n = 40000
    t = np.arange(n) * DT
    y = np.full(n, 10.0)
    fault = make_fault({"type": "noise", "sensor": "current", "onset": 5.0, "magnitude": 0.5})
    out, label, _ = run(fault, t, y, seed=3)
    w = window(t, 5.0, None)
    err = out[w] - 10.0
    assert abs(err.std() - 0.5) < 0.03 * 0.5
    assert abs(err.mean()) < 4 * 0.5 / math.sqrt(w.sum())
    np.testing.assert_array_equal(out[~w], y[~w])
    np.testing.assert_array_equal(label, w)


def test_coloured_zero_stationary_std_mean_and_autocorrelation():
    n = 100_000
    t = np.arange(n) * DT
    y = np.full(n, 0.015)
    sigma, level, fc = 1e-3, 0.002, 20.0
    fault = make_fault({"type": "coloured_zero", "sensor": "gap", "onset": 0.0,
                        "magnitude": sigma, "level": level, "cutoff_hz": fc})
    out, label, _ = run(fault, t, y, seed=11)
    assert label.all()
    x = out - level
    phi = math.exp(-2 * math.pi * fc * DT)
    assert fault.ar_coefficient(DT) == pytest.approx(phi)
    assert abs(x.std() - sigma) < 0.05 * sigma
    assert abs(x.mean()) < 0.1 * sigma
    rho = np.corrcoef(x[:-1], x[1:])[0, 1]
    assert rho == pytest.approx(phi, abs=0.01)
    # The output ignores the healthy reading.
    out2, _, _ = run(fault, t, y + 5.0, seed=11)
    np.testing.assert_array_equal(out, out2)


def test_coloured_zero_starts_from_stationary_distribution_and_only_in_window():
    rng = np.random.default_rng(5)
    firsts = []
    for _ in range(3000):
        f = make_fault({"type": "coloured_zero", "sensor": "flux", "onset": 0.002})
        f.reset(rng)
        assert f.apply(0.001, 1.0, rng) == 1.0  # before onset: healthy
        firsts.append(f.apply(0.002, 1.0, rng))
    firsts = np.array(firsts)
    sigma = DEFAULT_MAGNITUDES["coloured_zero"]["flux"]
    assert abs(firsts.std() - sigma) < 0.06 * sigma
    assert abs(firsts.mean()) < 0.1 * sigma  # level defaults to 0


def test_intermittent_on_fraction_and_dropout_to_zero():
    n = 200_000
    t = np.arange(n) * DT
    y = np.full(n, 1.0)
    fault = make_fault({"type": "intermittent", "sensor": "flux", "onset": 1.0,
                        "mean_on": 0.05, "mean_off": 0.2})
    out, label, active = run(fault, t, y, seed=2)
    w = window(t, 1.0, None)
    np.testing.assert_array_equal(active, w)
    assert label[np.flatnonzero(w)[0]]  # starts "on" at the onset
    np.testing.assert_array_equal(out == 0.0, label)
    assert not label[~w].any()
    frac = label[w].mean()
    assert fault.on_fraction == pytest.approx(0.2)
    assert frac == pytest.approx(0.2, abs=0.03)
    # Mean "on" dwell about mean_on.
    edges = np.diff(label[w].astype(int))
    n_on_runs = (edges == 1).sum() + 1
    assert label[w].sum() * DT / n_on_runs == pytest.approx(0.05, rel=0.2)


@pytest.mark.parametrize("ftype", FAULT_TYPES)
def test_same_seed_same_output(ftype):
    t, y = grid(2000)
    a, la, _ = run(make_fault({"type": ftype, "sensor": "gap", "onset": 0.5}), t, y, seed=7)
    b, lb, _ = run(make_fault({"type": ftype, "sensor": "gap", "onset": 0.5}), t, y, seed=7)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(la, lb)
    if ftype in ("noise", "coloured_zero", "intermittent"):
        c, _, _ = run(make_fault({"type": ftype, "sensor": "gap", "onset": 0.5}), t, y, seed=8)
        assert not np.array_equal(a, c)


def test_time_going_backwards_raises():
    rng = np.random.default_rng(0)
    f = make_fault({"type": "coloured_zero", "sensor": "gap", "onset": 0.0})
    f.apply(0.5, 0.015, rng)
    with pytest.raises(FaultError, match=r"t=0\.4.*non-decreasing"):
        f.apply(0.4, 0.015, rng)


# ---------------------------------------------------------------- specs & registry
def test_registry_matches_fault_types_and_ids_are_stable():
    assert tuple(FAULT_REGISTRY)[: len(FAULT_TYPES)] == FAULT_TYPES
    assert FAULT_TYPES == ("bias", "drift", "gain", "stuck", "noise", "dropout",
                           "intermittent", "coloured_zero")
    assert fault_type_id("none") == 0
    for k, name in enumerate(FAULT_TYPES, start=1):
        assert FAULT_TYPE_IDS[name] == k == fault_type_id(name)
        assert fault_type_name(k) == name
    with pytest.raises(FaultError, match="unknown fault type 'spike'"):
        fault_type_id("spike")
    with pytest.raises(FaultError, match=r"id 99.*0\.\.8"):
        fault_type_name(99)


@pytest.mark.parametrize("ftype", sorted(FAULT_REGISTRY))
@pytest.mark.parametrize("sensor", SENSOR_NAMES)
def test_every_fault_round_trips_through_its_dict(ftype, sensor):
    f = make_fault({"type": ftype, "sensor": sensor, "onset": 0.25, "duration": 1.5})
    d = f.to_dict()
    assert d["type"] == ftype and d["sensor"] == sensor
    assert set(d) == set(type(f).allowed_keys())
    g = make_fault(json.loads(json.dumps(d)))
    assert type(g) is type(f)
    assert g == f
    assert g.to_dict() == d
    assert type(f).from_dict(d) == f
    assert d["magnitude"] == DEFAULT_MAGNITUDES[ftype][sensor]


def test_make_fault_copies_a_fault_object():
    f = make_fault({"type": "stuck", "sensor": "gap", "onset": 1.0})
    g = make_fault(f)
    assert g == f and g is not f


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ({"type": "spike", "sensor": "gap"}, r"unknown fault type 'spike'; registered: .*bias"),
        ({"sensor": "gap"}, r"lacks 'type'"),
        ({"type": "bias"}, r"lacks 'sensor'"),
        ({"type": "bias", "sensor": "gap", "size": 1}, r"unknown key\(s\) \['size'\].*allowed"),
        ({"type": "bias", "sensor": "speed"}, r"sensor = 'speed' unknown; allowed: .*'gap'"),
        ({"type": "bias", "sensor": "gap", "onset": -1.0}, r"onset = -1\.0 must be >= 0"),
        ({"type": "bias", "sensor": "gap", "onset": math.inf}, r"onset = inf must be finite"),
        ({"type": "bias", "sensor": "gap", "duration": 0.0}, r"duration = 0\.0 must be > 0"),
        ({"type": "bias", "sensor": "gap", "magnitude": math.nan}, r"magnitude = nan must be"),
        ({"type": "bias", "sensor": "gap", "magnitude": "big"}, r"magnitude must be a real"),
        ({"type": "bias", "sensor": "gap", "onset": True}, r"onset must be a real number"),
        ({"type": "noise", "sensor": "gap", "magnitude": -0.1}, r"magnitude = -0\.1 must be >= 0"),
        ({"type": "dropout", "sensor": "gap", "value": "zero"}, r"value = 'zero' must be"),
        ({"type": "intermittent", "sensor": "gap", "mean_on": 0}, r"mean_on = 0\.0 must be > 0"),
        ({"type": "coloured_zero", "sensor": "gap", "cutoff_hz": -5}, r"cutoff_hz = -5\.0"),
        ({"type": "coloured_zero", "sensor": "gap", "level": math.nan}, r"level = nan"),
    ],
)
def test_bad_specs_raise_informative_fault_error(spec, match):
    with pytest.raises(FaultError, match=match):
        make_fault(spec)


def test_bad_spec_containers():
    with pytest.raises(FaultError, match="must be a dict"):
        make_fault(["bias", "gap"])
    with pytest.raises(FaultError, match="must be a list"):
        make_faults({"type": "bias", "sensor": "gap"})
    with pytest.raises(FaultError, match=r"fault #1: .*unknown fault type"):
        make_faults([{"type": "bias", "sensor": "gap"}, {"type": "zap", "sensor": "gap"}])
    assert make_faults(None) == []
    with pytest.raises(FaultError, match="does not match class"):
        BiasFault.from_dict({"type": "gain", "sensor": "gap"})


def test_register_fault_rejects_a_taken_name():
    with pytest.raises(FaultError, match="'bias' already registered"):
        @register_fault
        @dataclasses.dataclass(kw_only=True)
        class OtherBias(Fault):
            type_name: ClassVar[str] = "bias"

            def apply(self, t, value, rng):
                return value


# --------------------------------------------------------------------- FaultSet
def test_faultset_chains_faults_on_one_sensor_in_list_order():
    specs = [{"type": "bias", "sensor": "gap", "onset": 1.0, "magnitude": 0.002},
             {"type": "gain", "sensor": "gap", "onset": 2.0, "magnitude": 0.5}]
    fs = FaultSet.from_specs(specs, SENSORS3)
    rng = np.random.default_rng(0)
    fs.reset(rng)
    y = np.array([0.015, 1.0, 10.0])
    np.testing.assert_array_equal(fs.apply(0.5, y, rng), y)
    np.testing.assert_allclose(fs.apply(1.5, y, rng), [0.017, 1.0, 10.0])
    np.testing.assert_allclose(fs.apply(2.5, y, rng), [0.5 * 0.017, 1.0, 10.0])
    rev = FaultSet.from_specs(specs[::-1], SENSORS3)
    np.testing.assert_allclose(rev.apply(2.5, y, rng), [0.5 * 0.015 + 0.002, 1.0, 10.0])
    # The label is the first active fault in list order.
    assert fs.labels(1.5).tolist() == [FAULT_TYPE_IDS["bias"], 0, 0]
    assert fs.labels(2.5).tolist() == [FAULT_TYPE_IDS["bias"], 0, 0]
    assert rev.labels(2.5).tolist() == [FAULT_TYPE_IDS["gain"], 0, 0]
    np.testing.assert_array_equal(fs.onsets, [1.0, np.nan, np.nan])
    assert fs.to_list() == [make_fault(s).to_dict() for s in specs]
    np.testing.assert_array_equal(y, [0.015, 1.0, 10.0])  # input not modified


def test_faultset_faults_on_two_sensors_labels_and_flags():
    specs = [{"type": "stuck", "sensor": "current", "onset": 0.002},
             {"type": "dropout", "sensor": "flux", "onset": 0.003, "duration": 0.002}]
    fs = FaultSet.from_specs(specs, SENSORS3)
    assert bool(fs) and len(fs) == 2
    rng = np.random.default_rng(1)
    fs.reset(rng)
    outs, labels, types, active = [], [], [], []
    for k in range(7):
        t = k * DT
        outs.append(fs.apply(t, np.array([0.015, 1.0, 10.0 + k]), rng))
        labels.append(fs.labels(t))
        types.append(fs.fault_types(t))
        active.append(fs.active(t))
    outs = np.array(outs)
    np.testing.assert_array_equal(outs[:, 2], [10, 11, 11, 11, 11, 11, 11])
    np.testing.assert_array_equal(outs[:, 1], [1, 1, 1, 0, 0, 1, 1])
    np.testing.assert_array_equal(outs[:, 0], np.full(7, 0.015))
    stuck, drop = FAULT_TYPE_IDS["stuck"], FAULT_TYPE_IDS["dropout"]
    np.testing.assert_array_equal(np.array(labels)[:, 1], [0, 0, 0, drop, drop, 0, 0])
    np.testing.assert_array_equal(np.array(labels)[:, 2], [0, 0] + [stuck] * 5)
    assert types[3] == ("none", "dropout", "stuck")
    assert types[0] == ("none", "none", "none")
    np.testing.assert_array_equal(np.array(active), np.array(labels) > 0)
    np.testing.assert_array_equal(fs.onsets, [np.nan, 0.003, 0.002])


def test_faultset_affected_tracks_intermittent_state():
    fs = FaultSet.from_specs([{"type": "intermittent", "sensor": "gap", "onset": 0.0}], SENSORS3)
    rng = np.random.default_rng(4)
    fs.reset(rng)
    for k in range(2000):
        out = fs.apply(k * DT, np.array([0.015, 1.0, 10.0]), rng)
        assert fs.affected(k * DT)[0] == (out[0] == 0.0)
        assert fs.labels(k * DT)[0] == FAULT_TYPE_IDS["intermittent"]


def test_faultset_reset_makes_runs_repeatable():
    fs = FaultSet.from_specs([{"type": "coloured_zero", "sensor": "gap", "onset": 0.0},
                              {"type": "noise", "sensor": "flux", "onset": 0.0}], SENSORS3)

    def episode(seed):
        rng = np.random.default_rng(seed)
        fs.reset(rng)
        return np.array([fs.apply(k * DT, np.array([0.015, 1.0, 10.0]), rng)
                         for k in range(200)])

    a, b = episode(9), episode(9)
    np.testing.assert_array_equal(a, b)
    assert a[:, 0].std() > 1e-4 and a[:, 1].std() > 1e-2
    np.testing.assert_array_equal(a[:, 2], 10.0)


def test_empty_faultset_fast_path():
    fs = FaultSet([], SENSORS3)
    assert not fs and len(fs) == 0
    y = np.array([0.015, 1.0, 10.0])
    rng = np.random.default_rng(0)
    assert fs.apply(1.0, y, rng) is y
    assert fs.labels(1.0).tolist() == [0, 0, 0]
    assert not fs.active(1.0).any()
    assert fs.fault_types(1.0) == ("none",) * 3
    assert np.isnan(fs.onsets).all()
    assert fs.to_list() == []
    assert rng.random() == np.random.default_rng(0).random()  # no draws consumed


def test_faultset_rejects_unobserved_sensor_and_bad_input():
    with pytest.raises(FaultError, match=r"sensor 'accel', which is not observed.*'current'"):
        FaultSet.from_specs([{"type": "bias", "sensor": "accel"}], SENSORS3)
    fs4 = FaultSet.from_specs([{"type": "bias", "sensor": "accel"}], SENSOR_NAMES)
    assert fs4.labels(0.0).tolist() == [0, 0, 0, FAULT_TYPE_IDS["bias"]]
    with pytest.raises(FaultError, match="sensor_names"):
        FaultSet([], ("gap", "speed"))
    fs = FaultSet.from_specs([{"type": "bias", "sensor": "gap"}], SENSORS3)
    with pytest.raises(FaultError, match=r"shape \(4,\) must be \(3,\)"):
        fs.apply(0.0, np.zeros(4), np.random.default_rng(0))
