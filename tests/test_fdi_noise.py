"""The detector's noise scaling: the recursion against closed forms, its three paths
(offline, loop, compiled) against each other, and the reference's fit and choice on
train / val only."""

from __future__ import annotations

import json

import numpy as np
import pytest

from training.fdi.features import (
    FEATURES,
    NOISE_LEVELS,
    NOISE_PRIOR_SAMPLES,
    NOISE_SCALED,
    NOISE_WINDOW_SAMPLES,
    STEP_FEATURES,
    History,
    history_features,
    noise_reference,
    noise_scale,
)

_F0 = len(STEP_FEATURES)
_NL = len(NOISE_LEVELS)
_LV = [STEP_FEATURES.index(x) for x in NOISE_LEVELS]
_W = NOISE_WINDOW_SAMPLES


def _white(rng, T, sd, mean=0.0):
    return (mean + rng.normal(0.0, 1.0, (T, _F0)) * sd).astype(np.float32)


def test_level_of_white_noise_is_twice_its_variance():
    """The calibrated level (mean square of first differences over the window, each
    winsorised at 3 sd) of white noise of std s is 2 s^2 (less the cap's 2.7 %): over
    many episodes, each its own window."""
    rng = np.random.default_rng(0)
    sd = np.linspace(0.1, 2.0, _F0)
    T, E = 2 * _W, 400
    x = _white(rng, T * E, sd, mean=3.0)
    starts = np.arange(E) * T
    _, lv = noise_scale(x, starts, None, levels=True)
    got = lv[starts + _W].mean(axis=0)
    assert np.allclose(got, 2.0 * sd[_LV] ** 2, rtol=0.06)
    assert np.array_equal(lv[starts + _W], lv[starts + T - 1])  # kept after the window


def test_below_the_reference_nothing_changes_bit_for_bit():
    rng = np.random.default_rng(1)
    x = _white(rng, 3000, np.full(_F0, 0.5))
    ref = np.full(_NL, 4.0 * 2.0 * 0.5 ** 2)  # the level of twice this noise
    assert np.array_equal(noise_scale(x, [0], ref), x)
    assert np.array_equal(history_features(x, [0], ref), history_features(x, [0]))


def test_more_noise_than_the_reference_is_brought_back_to_it():
    """Noise of 3x the reference's std reads, after the window, as noise near the
    reference: the factor is sqrt((P + W 9) / (P + W)) with the prior's weight P, less
    the window's estimation error and the cap's 2.7 %; the circuit residuals take their
    readings' factors (the residual the larger of two); dR is untouched."""
    rng = np.random.default_rng(2)
    base, E, T = 0.2, 200, 600
    x = _white(rng, E * T, np.full(_F0, 3.0 * base))
    starts = np.arange(E) * T
    y = noise_scale(x, starts, np.full(_NL, 2.0 * base ** 2))
    after = np.concatenate([y[a + _W:a + T] for a in starts])
    scaled = [STEP_FEATURES.index(f) for f in NOISE_SCALED]
    sd_after = after[:, scaled].std(axis=0)
    factor = np.sqrt((NOISE_PRIOR_SAMPLES + _W * 9.0 * 0.973) / (NOISE_PRIOR_SAMPLES + _W))
    assert np.allclose(sd_after, 3.0 * base / factor, rtol=0.06), sd_after / base
    dr = STEP_FEATURES.index("dR")
    assert dr not in scaled and np.array_equal(y[:, dr], x[:, dr])


def test_a_fault_after_the_window_is_never_scaled_away():
    """A noise burst of 20x after the calibration window leaves the factors as they were
    (every later value equal to the run without it, divided by the same factor), and a
    bias step inside the window moves the level by at most the cap's share."""
    rng = np.random.default_rng(3)
    T, sd = 3000, 0.3
    x = _white(rng, T, np.full(_F0, sd))
    burst = x.copy()
    burst[1000:, :] += rng.normal(0.0, 20.0 * sd, (T - 1000, _F0)).astype(np.float32)
    ref = np.full(_NL, 0.5 * 2.0 * sd ** 2)  # this noise is above the reference: scaled
    y, ly = noise_scale(x, [0], ref, levels=True)
    yb, lb = noise_scale(burst, [0], ref, levels=True)
    assert np.array_equal(ly, lb)
    f = x[1000:, 0] / y[1000:, 0]
    assert np.allclose(burst[1000:, 0] / yb[1000:, 0], f, rtol=1e-6) and f.min() > 1.2
    step = x.copy()
    step[50:, 1] += 100.0 * sd
    _, ls = noise_scale(step, [0], None, levels=True)
    _, l0 = noise_scale(x, [0], None, levels=True)
    i = NOISE_LEVELS.index(STEP_FEATURES[1])
    assert ls[_W, i] / l0[_W, i] < 1.1


def test_factors_start_at_one_and_are_kept_after_the_window():
    rng = np.random.default_rng(5)
    x = _white(rng, 3 * _W, np.full(_F0, 10.0)) + 50.0  # no zero crossings
    y = noise_scale(x, [0], np.full(_NL, 1.0))
    f = x[:, 0] / y[:, 0]
    assert f[0] == 1.0 and f[1] < f[_W]
    assert np.allclose(f[_W:], f[_W], rtol=1e-6) and f[_W] > 5.0


def test_loop_and_offline_paths_agree_with_episode_starts():
    rng = np.random.default_rng(4)
    n, T = 3, 900
    starts = {0: [0], 1: [0, 300], 2: [0, 41, 600]}
    x = (rng.normal(0.0, 1.0, (T, n, _F0)) * np.linspace(0.5, 3.0, n)[None, :, None]
         ).astype(np.float32)
    ref = np.full(_NL, 2.0)
    h = History(n, ref)
    got = np.empty((T, n, len(FEATURES)), dtype=np.float32)
    for k in range(T):
        got[k] = h.step(x[k], np.array([k in starts[j] for j in range(n)]))
    for j in range(n):
        assert np.array_equal(got[:, j], history_features(x[:, j], starts[j], ref))
    assert not np.array_equal(got[:, 2, :_F0], x[:, 2])  # the noisy env was scaled


@pytest.mark.parametrize("bad", [[1.0] * (_NL - 1), [0.0] * _NL, [np.nan] * _NL])
def test_bad_reference_is_a_clear_error(bad):
    with pytest.raises(ValueError, match="noise reference"):
        noise_reference(bad)


def _noisy_bundle(tmp_path, ref):
    import shutil

    from training.fdi.inference import SHIPPED

    d = tmp_path / "det"
    shutil.copytree(SHIPPED, d)
    cfg = json.loads((d / "config.json").read_text())
    cfg["noise_reference"] = {"features": list(NOISE_LEVELS), "levels": list(ref)}
    (d / "config.json").write_text(json.dumps(cfg))
    return d


def test_compiled_and_torch_paths_agree_under_out_of_band_noise(tmp_path):
    """With a noise reference the compiled step and the torch path take the same decisions
    under 3x sensor noise, and the reference changes what the detector sees."""
    pytest.importorskip("torch")
    from dataclasses import replace

    from maglev_gym.evaluation.rollout import rollout_vector
    from maglev_gym.scenarios import get_scenario
    from training.fdi.inference import load_detector
    from training.fdi.policy import ClassifierFTC

    base = load_detector()
    base.noise_ref = None
    sc = get_scenario("bias-current")
    noisy = replace(sc, sensors={"gap_noise": 4.5e-4, "flux_noise": 0.03,
                                 "current_noise": 0.3})  # 3x each sensor's nominal
    d = _noisy_bundle(tmp_path, np.full(_NL, 1e-6))  # everything scaled
    b = load_detector(d)
    assert b.noise_ref is not None
    ref = rollout_vector(ClassifierFTC(b, compiled=False), [noisy, sc], [0, 1])
    fast = rollout_vector(ClassifierFTC(b), [noisy, sc], [0, 1])
    for a, c in zip(ref, fast, strict=True):
        assert np.array_equal(a.action, c.action)
        assert np.array_equal(a.isolated_mask, c.isolated_mask)
        assert np.allclose(a.signals["p_fault_current"], c.signals["p_fault_current"],
                           atol=1e-5, rtol=0.0)
    plain = rollout_vector(ClassifierFTC(base), [noisy], [0])[0]
    k = min(len(plain.t), len(fast[0].t))
    assert not np.allclose(plain.signals["p_fault_current"][:k],
                           fast[0].signals["p_fault_current"][:k])


def test_a_bad_noise_reference_in_a_detector_folder_is_refused(tmp_path):
    from training.fdi.inference import load_detector
    from training.fdi.models import ModelError

    d = _noisy_bundle(tmp_path, [1.0] * _NL)
    cfg = json.loads((d / "config.json").read_text())
    cfg["noise_reference"]["features"] = ["r_me"]
    (d / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ModelError, match="noise reference for features"):
        load_detector(d)
    cfg["noise_reference"] = {"features": list(NOISE_LEVELS), "levels": [-1.0] * _NL}
    (d / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ModelError, match="bad noise reference"):
        load_detector(d)


def _arrays(split, n_ep=6, T=900, seed=0):
    from training.fdi.dataset import SplitArrays

    rng = np.random.default_rng(seed)
    sd = np.linspace(0.5, 2.0, n_ep)
    step = np.concatenate([_white(rng, T, np.full(_F0, s)) for s in sd])
    starts = np.arange(n_ep + 1) * T
    labels = np.zeros((n_ep * T, 3), dtype=np.int64)
    labels[T * (n_ep - 1) + 50:, 1] = 3  # a fault in the noisiest one's window: left out
    feats = history_features(step, starts[:-1])
    return SplitArrays(split, feats, labels, np.zeros((n_ep * T, 3)), np.zeros(n_ep * T),
                       starts, [{}] * n_ep), sd


def _window_level(x):
    """The calibrated level of one feature's episode ``x``, written out plainly."""
    kept = []
    for k in range(1, _W + 1):
        d2 = float(x[k] - x[k - 1]) ** 2
        if len(kept) >= 10:
            d2 = min(d2, 9.0 * float(np.mean(kept)))
        kept.append(d2)
    return float(np.mean(kept))


def test_reference_is_a_quantile_of_the_fault_free_training_levels():
    from training.fdi.noise import fit_noise_reference

    arrays, sd = _arrays("train")
    T = int(arrays.starts[1])
    eligible = range(len(sd) - 1)  # the last episode has a fault in its window
    want = np.array([[_window_level(arrays.features[e * T:(e + 1) * T, f]) for f in _LV]
                     for e in eligible])
    assert np.allclose(fit_noise_reference(arrays, 1.0), want.max(axis=0), rtol=1e-6)
    assert np.allclose(fit_noise_reference(arrays, 0.5), np.median(want, axis=0), rtol=1e-6)


def test_reference_is_fitted_on_train_only_and_chosen_on_val_only():
    from maglev_gym.scenarios import HeldOutSplitError
    from training.fdi.episodes import DataError
    from training.fdi.models import ModelError
    from training.fdi.noise import fit_noise_reference, tune_noise

    for split in ("val", "test"):
        with pytest.raises(DataError, match="training split only"):
            fit_noise_reference(_arrays(split)[0], 0.9)
    with pytest.raises(ModelError, match=r"quantile = 1.5; allowed"):
        fit_noise_reference(_arrays("train")[0], 1.5)
    with pytest.raises(HeldOutSplitError, match="ood"):
        tune_noise("unused", "unused", split="ood")
    with pytest.raises(ModelError, match="'val' only"):
        tune_noise("unused", "unused", split="test")
    with pytest.raises(ModelError, match="episodes"):
        tune_noise("unused", "unused", episodes=0)


def test_the_lowest_quantile_that_keeps_val_clean_and_surviving_is_chosen(tmp_path,
                                                                          monkeypatch):
    """Fitted on train, gated offline and flown on val: a quantile that raises a false
    alarm offline or survives less than no scaling is never chosen; the lowest of the
    others is, and lands in the folder's config with the report."""
    import importlib

    import training.fdi.noise as nz
    from training.fdi.decision import DecisionRule

    arrays, _ = _arrays("train")
    val = _arrays("val", seed=1)[0]

    class Bundle:
        model, norm, noise_ref = object(), None, None
        rule = DecisionRule(0.99, 4, 1.0)

    (tmp_path / "config.json").write_text(json.dumps({"rule": Bundle.rule.to_dict()}))
    inf = importlib.import_module("training.fdi.inference")
    tr = importlib.import_module("training.fdi.train")
    ev = importlib.import_module("maglev_gym.evaluation.evaluate")
    pol = importlib.import_module("training.fdi.policy")
    monkeypatch.setattr(inf, "load_detector", lambda path: Bundle())
    monkeypatch.setattr(nz, "load_arrays",
                        lambda data, split, n=None: arrays if split == "train" else val)
    monkeypatch.setattr(tr, "detector_episodes", lambda b, a: [b.noise_ref])
    refs = {q: nz.fit_noise_reference(arrays, q) for q in (0.5, 0.75, 0.9, 1.0)}

    def quantile_of(ref):
        return None if ref is None else next(k for k, v in refs.items()
                                             if np.array_equal(v, ref))

    def score(stored, rule):  # 0.5 fires in val's stored fault-free time
        return {"false_alarm_events": 2 if quantile_of(stored[0]) == 0.5 else 0,
                "correct_diagnosis_rate": 1.0}

    def fly(policy, split, episodes, vector):
        assert split == "val"
        survived = {None: 0.95, 0.5: 0.99, 0.75: 0.94, 0.9: 0.95, 1.0: 0.96}[
            quantile_of(policy.bundle.noise_ref)]
        return {"metrics": {"survived": survived, "false_alarms": 0.0,
                            "isolation_correct": 0.9}}, None

    class Policy:
        def __init__(self, bundle, controller):
            self.bundle = bundle

    monkeypatch.setattr(nz, "score_rule", score)
    monkeypatch.setattr(ev, "evaluate_split", fly)
    monkeypatch.setattr(pol, "ClassifierFTC", Policy)
    rep = nz.tune_noise(tmp_path, "data", (1.0, 0.5, 0.75, 0.9), episodes=3, progress=False)
    assert [r["quantile"] for r in rep["candidates"]] == [None, 0.5, 0.75, 0.9, 1.0]
    assert rep["chosen"] == 0.9  # 0.5 fires offline, 0.75 survives less than no scaling
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["noise_reference"]["quantile"] == 0.9
    assert np.allclose(cfg["noise_reference"]["levels"], refs[0.9])
    assert cfg["noise_tuning"]["chosen"] == 0.9
