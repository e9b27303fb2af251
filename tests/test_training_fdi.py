"""Learned residual fault classifiers: data, models, decision, metrics, policy."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("pyarrow")

from baselines.fdi import STATE_FIELDS, FaultTolerantGap, paper_ftc  # noqa: E402
from maglev_gym.evaluation import rollout_vector  # noqa: E402
from maglev_gym.evaluation.detection import (  # noqa: E402
    episode_detection,
    poisson_upper,
    roc_auc,
    summarise_detection,
)
from training.fdi.data import GenerateConfig, generate, load_split  # noqa: E402
from training.fdi.dataset import (  # noqa: E402
    LagWindows,
    Normaliser,
    SequenceCrops,
    load_arrays,
)
from training.fdi.decision import DecisionRule, isolation_trace  # noqa: E402
from training.fdi.episodes import SPLIT_OFFSETS, DataError, EpisodeConfig, episode_spec  # noqa: E402
from training.fdi.features import (  # noqa: E402
    FEATURES,
    N_CLASSES,
    SENSORS,
    STEP_FEATURES,
    history_features,
)
from training.fdi.inference import (  # noqa: E402
    StreamingDetector,
    load_detector,
    predict_episodes,
    save_detector,
)
from training.fdi.models import ModelError, build_model  # noqa: E402

SENS = ("gap", "flux", "current")


# ------------------------------------------------------------------ FDI external mode
def test_external_isolation_disables_residual_rules_but_keeps_rule_0():
    normal = paper_ftc()
    ext = paper_ftc(external_isolation=True)
    rn = rollout_vector(normal, "bias-current", [0, 1])
    re_ = rollout_vector(ext, "bias-current", [0, 1])
    assert all(r.alarm.any() for r in rn)  # the voting FDI isolates this fault
    assert not any(r.alarm.any() for r in re_)  # external mode: nothing isolates by itself
    fdi = FaultTolerantGap(external_isolation=True)
    st = fdi.initial_state(2)
    out = np.empty((2, 2))
    obs = np.array([[0.015, np.nan, 10.0], [0.015, 1.0, 10.0]])
    fdi.step_into(obs, np.full(2, 100.0), st, out)
    assert fdi.isolated_mask(st).tolist() == [[False, True, False], [False, False, False]]


def test_isolate_adds_sensors_latches_and_raises_failsafe_on_two():
    fdi = FaultTolerantGap(external_isolation=True)
    st = fdi.initial_state(3)
    out = np.empty((3, 2))
    fdi.step_into(np.tile([0.015, 1.0, 10.0], (3, 1)), np.full(3, 100.0), st, out)
    fdi.isolate(st, np.array([[False, True, False], [False, False, False], [True, False, True]]))
    d = fdi.diagnosis(st)
    assert d.alarm.tolist() == [True, False, True]
    assert d.isolated.tolist() == [1, -1, 0]
    assert fdi.failsafe(st).tolist() == [False, False, True]
    assert st[0, STATE_FIELDS.index("alarm_step")] == 0.0
    fdi.isolate(st, np.zeros((3, 3), dtype=bool))  # nothing removed
    assert fdi.isolated_mask(st)[0].tolist() == [False, True, False]
    with pytest.raises(Exception, match="mask must have shape"):
        fdi.isolate(st, np.zeros((2, 3), dtype=bool))


# ------------------------------------------------------------------ episodes and data
def test_episode_specs_are_deterministic_and_splits_disjoint():
    cfg = EpisodeConfig()
    a = episode_spec("train", 7, cfg)
    b = episode_spec("train", 7, cfg)
    assert a == b
    seeds = {s: {episode_spec(s, i, cfg).env_seed for i in range(50)} for s in SPLIT_OFFSETS}
    assert not (seeds["train"] & seeds["val"]) and not (seeds["val"] & seeds["test"])
    assert not (seeds["train"] & seeds["test"])
    test = [episode_spec("test", i, cfg) for i in range(40)]
    onsets = [s.scenario.faults[0]["onset"] for s in test if s.scenario.faults]
    assert onsets and all(2.0 <= o < 3.0 for o in onsets)  # the test split's held-out onsets
    for s in test:
        assert 0.9 <= s.r_factor <= 1.4 and all(0.5 <= v <= 2.0 for v in s.noise_scale)
    doubles = [s for s in (episode_spec("train", i, cfg) for i in range(300))
               if len(s.scenario.faults) == 2]
    assert doubles and all(d.scenario.faults[0]["sensor"] != d.scenario.faults[1]["sensor"]
                           for d in doubles)
    with pytest.raises(DataError, match="seed"):
        EpisodeConfig(seed=12)
    with pytest.raises(DataError, match="unknown split"):
        episode_spec("dev", 0, cfg)


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("fdi-data")
    cfg = GenerateConfig({"train": 6, "val": 4, "test": 3}, chunk_size=3)
    m = generate(root, cfg, progress=False)
    return root, cfg, m


def test_generation_is_byte_identical_and_resumes(tiny_data, tmp_path):
    root, cfg, m = tiny_data
    assert set(m["splits"]) == {"train", "val", "test"}
    assert m["schema"]["steps"]["fault_label_flux"] == "int8" and m["packages"]["numpy"]
    # the hashes (taken by the writer thread as it writes) are those of the files on disk
    import hashlib

    assert m["files"] == {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
                          for p in sorted(root.rglob("*.parquet"))}
    again = generate(tmp_path / "again", cfg, progress=False)
    assert again["files"] == m["files"] and again["content_hash"] == m["content_hash"]
    # a killed run: one chunk missing, one torn (only its steps file) -> resumed, same bytes
    (tmp_path / "again" / "train" / "episodes-00001.parquet").unlink()
    (tmp_path / "again" / "val" / "steps-00000.parquet").unlink()
    resumed = generate(tmp_path / "again", cfg, progress=False)
    assert resumed["content_hash"] == m["content_hash"]
    assert resumed["generated_steps_this_run"] > 0
    with pytest.raises(DataError, match="another configuration"):
        generate(tmp_path / "again", GenerateConfig({"train": 5}, chunk_size=3), progress=False)


def test_labels_follow_the_scenario_and_no_episode_is_in_two_splits(tiny_data):
    root, cfg, _ = tiny_data
    seen = {}
    for split in ("train", "val", "test"):
        st, ep = load_split(root, split)
        rows = ep.to_pylist()
        seen[split] = {r["env_seed"] for r in rows}
        step = st.column("step").to_numpy()
        epi = st.column("episode").to_numpy()
        for r in rows:
            m = epi == r["episode"]
            t = step[m] * 1e-3
            if not r["n_faults"]:
                continue
            j = SENS.index(r["fault_sensor"])
            active = st.column(f"fault_active_{SENS[j]}").to_numpy()[m]
            on = t >= r["fault_onset"] - 1e-9
            end = r["fault_onset"] + r["fault_duration"]
            expect = on & (t < end - 1e-9) if math.isfinite(end) else on
            if r["fault_type"] != "intermittent":
                assert np.array_equal(active[1:], expect[1:])
    assert not (seen["train"] & seen["val"]) and not (seen["val"] & seen["test"])


def test_normaliser_is_fitted_on_train_only(tiny_data):
    root, _, _ = tiny_data
    tr, va = load_arrays(root, "train"), load_arrays(root, "val")
    norm = Normaliser.fit(tr)
    healthy = (tr.labels == 0).all(axis=1)
    assert np.allclose(norm(tr.features[healthy]).mean(axis=0), 0.0, atol=1e-3)
    with pytest.raises(DataError, match="training split only"):
        Normaliser.fit(va)
    assert Normaliser.from_dict(norm.to_dict()).mean.tolist() == norm.mean.tolist()


def test_windows_are_causal(tiny_data):
    root, _, _ = tiny_data
    tr = load_arrays(root, "train")
    norm = Normaliser.fit(tr)
    lw = LagWindows(tr, norm, (0, 1, 5))
    sl = tr.episode(1)
    k = sl.start + 10
    x, _ = lw.gather(np.array([k]))
    assert np.array_equal(x[0, 0], lw.x[k]) and np.array_equal(x[0, 2], lw.x[k - 5])
    x0, _ = lw.gather(np.array([sl.start + 2]))
    assert np.array_equal(x0[0, 2], lw.x[sl.start])  # clamped at the episode's start
    lw.x[k + 1:] = 1e3  # the future does not enter
    x2, _ = lw.gather(np.array([k]))
    assert np.array_equal(x, x2)
    sc = SequenceCrops(tr, norm, length=64, burn_in=16)
    xs, ys, ms = sc[1]
    assert xs.shape == (64, len(FEATURES)) and ms[:16].sum() == 0 and ms[16:].all()


# ------------------------------------------------------------------ models
@pytest.mark.parametrize("kind,hp", [("mlp", {"hidden": 16, "lags": (0, 1, 3, 7)}),
                                     ("tcn", {"channels": 8, "dilations": (1, 2, 4)}),
                                     ("gru", {"hidden": 8})])
def test_models_are_causal_and_streaming_equals_batch(kind, hp, tmp_path):
    torch.manual_seed(0)
    m = build_model(kind, **hp).eval()
    T = 40
    x = torch.randn(2, T, len(FEATURES))
    with torch.no_grad():
        if kind == "mlp":
            idx = torch.clamp(torch.arange(T)[:, None] - torch.tensor(m.lags)[None, :], min=0)
            full = m(x[:, idx])
        else:
            full = m(x)
        x2 = x.clone()
        x2[:, 25:] += 5.0
        if kind == "mlp":
            changed = m(x2[:, idx])
        else:
            changed = m(x2)
    assert full.shape == (2, T, len(SENSORS), N_CLASSES)
    assert torch.allclose(full[:, :25], changed[:, :25], atol=1e-6)
    assert not torch.allclose(full[:, 25:], changed[:, 25:])
    norm = Normaliser(np.zeros(len(FEATURES), np.float32), np.ones(len(FEATURES), np.float32))
    save_detector(tmp_path, m, kind, hp, norm, DecisionRule(), {})
    # the loop's detector gets the per-step features and computes the history itself
    step = x[..., : len(STEP_FEATURES)].numpy()
    xh = torch.from_numpy(np.stack([history_features(step[e], [0]) for e in range(2)]))
    with torch.no_grad():
        full = m(xh[:, idx]) if kind == "mlp" else m(xh)
    sd = StreamingDetector(load_detector(tmp_path))
    sd.reset(2)
    stream = np.stack([sd.step(step[:, k]) for k in range(T)], axis=1)
    assert np.allclose(stream, torch.softmax(full, -1).numpy(), atol=1e-5)


@pytest.mark.filterwarnings("ignore:Detected pickle protocol:UserWarning")  # the planted pickle
def test_weights_load_without_unpickling(tmp_path):
    m = build_model("gru", hidden=4)
    norm = Normaliser(np.zeros(len(FEATURES), np.float32), np.ones(len(FEATURES), np.float32))
    save_detector(tmp_path, m, "gru", {"hidden": 4}, norm, DecisionRule(), {})

    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    (tmp_path / "model.pt").write_bytes(pickle.dumps({"x": Evil()}))
    with pytest.raises(ModelError, match="do not load"):
        load_detector(tmp_path)
    with pytest.raises(ModelError, match="unknown model kind"):
        build_model("transformer")


# ------------------------------------------------------------------ decision and metrics
def test_isolation_trace_run_length_type_and_rule_0():
    T = 10
    p = np.zeros((T, 3, N_CLASSES))
    p[..., 0] = 1.0
    p[[2, 4, 5, 6], 1, 0] = 0.05  # flux: above 0.9 at 2 (alone), then 4, 5, 6
    p[[2, 4, 5, 6], 1, 3] = 0.95  # type code 3 (gain)
    invalid = np.zeros((T, 3), dtype=bool)
    invalid[8, 2] = True
    iso, ty = isolation_trace(p, DecisionRule(0.9, 3), invalid)
    assert iso[:, 1].tolist() == [False] * 6 + [True] * 4  # 3 in a row at 4, 5, 6
    assert ty[6, 1] == 3 and ty[5, 1] == 0
    assert iso[:, 2].tolist() == [False] * 8 + [True] * 2
    assert not iso[:, 0].any()
    with pytest.raises(ValueError, match="threshold"):
        DecisionRule(1.5, 2)


def test_evidence_path_is_a_cusum_of_the_fault_logit():
    T = 60
    p = np.zeros((T, 3, N_CLASSES))
    p[..., 0] = 0.99  # healthy: logit(0.01) = -4.6
    p[..., 2] = 0.01
    p[20:, 0, 0] = 0.3  # gap: p_fault 0.7 from sample 20, never above 0.9
    p[20:, 0, 2] = 0.7
    rule = DecisionRule(0.9, 3, 1.0, 0.5, 6.0)
    lg = math.log(0.7 / 0.3) - 0.5  # 0.347 per sample
    iso, ty = isolation_trace(p, rule)
    k = int(np.argmax(iso[:, 0]))
    assert k == 20 + math.floor(6.0 / lg)  # the first n with (n - 19) lg > 6
    assert ty[k, 0] == 2 and not iso[:, 1:].any()
    off = isolation_trace(p, DecisionRule(0.9, 3))[0]
    assert not off.any()  # without the evidence path the noisy 0.7 never isolates
    d = rule.to_dict()
    assert DecisionRule.from_dict(d) == rule
    assert DecisionRule().to_dict()["evidence_threshold"] is None
    assert DecisionRule.from_dict(DecisionRule().to_dict()) == DecisionRule()
    with pytest.raises(ValueError, match="evidence_threshold"):
        DecisionRule(0.9, 3, 1.0, 0.0, -1.0)


def test_without_second_isolation_the_first_is_final():
    T = 50
    p = np.zeros((T, 3, N_CLASSES))
    p[..., 0] = 0.99
    p[..., 2] = 0.01
    p[10:, 2, 0], p[10:, 2, 3] = 0.0, 1.0  # current fires from sample 10
    p[30:, 0, 0], p[30:, 0, 1] = 0.0, 1.0  # then the gap from sample 30
    p[10:, 1, 0], p[10:, 1, 4] = 0.0, 1.0  # flux fires with the current (same sample)
    both = isolation_trace(p, DecisionRule(0.9, 2))[0]
    assert both[11, 1] and both[11, 2] and both[31, 0]  # default: the gap added later
    iso, ty = isolation_trace(p, DecisionRule(0.9, 2, second_isolation=False))
    assert iso[11, 1] and iso[11, 2] and not iso[:, 0].any()  # together, then final
    assert ty[-1, 2] == 3 and ty[-1, 0] == 0
    inv = np.zeros((T, 3), dtype=bool)
    inv[40:, 0] = True  # an invalid reading still isolates its sensor (rule 0)
    assert isolation_trace(p, DecisionRule(0.9, 2, second_isolation=False), inv)[0][40, 0]
    r = DecisionRule(0.9, 2, second_isolation=False)
    assert DecisionRule.from_dict(r.to_dict()) == r
    assert DecisionRule.from_dict({"threshold": 0.9, "persistence": 2}).second_isolation
    with pytest.raises(ValueError, match="second_isolation"):
        DecisionRule(0.9, 2, second_isolation=1)


def _truth(T, onset, sensor, code=1):
    fa = np.zeros((T, 3), dtype=bool)
    fa[onset:, sensor] = True
    return fa, fa.astype(np.int64) * code


def test_episode_detection_definitions():
    t = np.arange(100) * 1e-3
    fa, lab = _truth(100, 40, 1, code=2)
    iso = np.zeros((100, 3), dtype=bool)
    iso[45:, 1] = True
    ty = np.where(iso, 2, 0)
    r = episode_detection(t, fa, lab, iso, ty, SENS)
    assert r.detected and r.delay == pytest.approx(0.005) and r.first_correct
    assert r.first_type_correct and r.final_correct and r.false_alarm_events == 0
    assert r.fault_free_time == pytest.approx(0.040) and r.group == "drift-flux"
    iso2 = np.zeros((100, 3), dtype=bool)
    iso2[30:, 0] = True  # before the onset: a false alarm, detection undefined
    r2 = episode_detection(t, fa, lab, iso2, None, SENS)
    assert not r2.detected and math.isnan(r2.delay) and r2.false_alarm_events == 1
    iso3 = np.zeros((100, 3), dtype=bool)
    iso3[42:, 0] = True
    iso3[60:, 1] = True  # first wrong (gap), finally gap+flux: final not correct either
    r3 = episode_detection(t, fa, lab, iso3, None, SENS)
    assert r3.detected and not r3.first_correct and not r3.final_correct
    assert r3.first_type_correct is None
    s = summarise_detection([r, r2, r3])
    assert s["detection_rate"] == pytest.approx(2 / 3)
    assert s["correct_diagnosis_rate"] == pytest.approx(0.5)
    assert math.isnan(summarise_detection([r2])["detection_delay_median"])
    assert s["by_fault"]["drift-flux"]["faulty_episodes"] == 3


def test_poisson_upper_and_auc_against_closed_forms():
    assert poisson_upper(0, 10.0) == pytest.approx(-math.log(0.05) / 10.0, rel=1e-9)
    assert math.isnan(poisson_upper(0, 0.0))
    rng = np.random.default_rng(0)
    pos, neg = rng.normal(1.0, 1.0, 4000), rng.normal(0.0, 1.0, 4000)
    from scipy.stats import norm

    assert roc_auc(pos, neg)["auc"] == pytest.approx(norm.cdf(1 / math.sqrt(2)), abs=0.015)
    assert roc_auc(np.ones(3), np.zeros(3))["auc"] == 1.0
    assert math.isnan(roc_auc(np.array([]), np.zeros(3))["auc"])


def test_predict_episodes_matches_per_episode_forward(tiny_data):
    root, _, _ = tiny_data
    va = load_arrays(root, "val")
    torch.manual_seed(1)
    m = build_model("gru", hidden=8).eval()
    norm = Normaliser.fit(load_arrays(root, "train"))
    probs = predict_episodes(m, va, norm, batch=3)
    e = va.n_episodes - 1
    with torch.no_grad():
        one = torch.softmax(m(torch.from_numpy(norm(va.features[va.episode(e)]))[None]), -1)
    assert np.allclose(probs[e], one[0].numpy(), atol=1e-5)


# ------------------------------------------------------------------ shipped model, registry
def test_shipped_model_loads_safely_and_reproduces_its_card():
    import json

    from maglev_gym.evaluation.registry import make_policy, policy_label
    from training.fdi.inference import SHIPPED
    from training.fdi.policy import ClassifierFTC
    from training.fdi.ship import reproduce

    card = json.loads((SHIPPED / "card.json").read_text())
    b = load_detector(SHIPPED)
    assert b.kind == card["kind"] and b.rule == DecisionRule.from_dict(card["rule"])
    assert card["train_wall_s"] < 20 * 60  # trains within the 20-minute budget
    p = make_policy("clf-ftc")
    assert isinstance(p, ClassifierFTC) and policy_label("clf-ftc") == "clf-ftc"
    # torch and the Kalman gains (a Riccati solve) differ in their last digits between CPUs,
    # which can move a threshold crossing by one sample: the first alarm within one sample,
    # the isolated sensor and the survival exactly
    got = reproduce(SHIPPED)
    assert sorted(got) == sorted(card["reproduce"])
    for sc, rows in card["reproduce"].items():
        for (alarm, isolated, survived), (g_alarm, g_isolated, g_survived) in zip(
                rows, got[sc], strict=True):
            assert (g_alarm == -1) == (alarm == -1) and abs(g_alarm - alarm) <= 1, sc
            assert (g_isolated, g_survived) == (isolated, survived), sc
    figs = card["test_split"]["figures"]
    learned = figs[next(k for k in figs if k != "voting")]
    assert learned["correct_diagnosis_rate"] >= figs["voting"]["correct_diagnosis_rate"]


def test_clf_scheme_errors_are_typed(tmp_path):
    from maglev_gym.evaluation.registry import PolicyError, make_policy

    with pytest.raises(PolicyError, match="not a detector folder"):
        make_policy(f"clf-ftc:{tmp_path}")


def test_clf_i_ftc_is_registered_and_flies_the_integral_design(tmp_path):
    from baselines.integral import IntegralFTCController
    from maglev_gym.evaluation.registry import PolicyError, make_policy, policy_label
    from training.fdi.registration import register

    register()  # what the entry point calls
    p = make_policy("clf-i-ftc")
    assert isinstance(p.ctrl, IntegralFTCController) and p.ctrl.fdi.external_isolation
    assert policy_label("clf-i-ftc") == "clf-i-ftc"
    with pytest.raises(PolicyError, match="clf-i-ftc:.*not a detector folder"):
        make_policy(f"clf-i-ftc:{tmp_path}")
    rec = rollout_vector(p, "bias-current", [0])[0]
    assert rec.isolated[-1] == 2 and rec.truncated and not rec.terminated
    assert rec.t[int(np.argmax(rec.alarm))] >= 1.0


def test_clf_ftc_diagnosis_and_signals_in_the_loop():
    from training.fdi.policy import ClassifierFTC

    rec = rollout_vector(ClassifierFTC(), "bias-current", [0])[0]
    assert rec.alarm.any() and rec.isolated[-1] == 2  # the current sensor
    k = int(np.argmax(rec.alarm))
    assert rec.t[k] >= 1.0  # not before the fault's onset
    assert rec.fault_type[-1] in (1, -1)  # bias (code 1), or unknown if rule 0 fired
    assert "p_fault_current" in rec.signals and rec.signals["p_fault_current"][k] > 0.5


@pytest.mark.slow
def test_train_from_scratch_small(tmp_path):
    from training.fdi.train import Args, train

    root = tmp_path / "data"
    generate(root, GenerateConfig({"train": 160, "val": 64, "test": 0}, chunk_size=64),
             progress=False)
    a = Args(data=str(root), out=str(tmp_path / "m"), model="mlp", hidden=32, epochs=8,
             patience=8, mlp_rows_per_epoch=100_000, progress=False, threads=1)
    cfg = train(a)
    first = cfg["best_val_loss"]
    b = load_detector(tmp_path / "m")
    assert b.kind == "mlp" and cfg["epochs_run"] == 8
    import csv

    rows = list(csv.DictReader(open(tmp_path / "m" / "progress.csv")))
    assert float(rows[-1]["train_loss"]) < float(rows[0]["train_loss"])
    # it learned: on val, the trained detector (its rule tuned there) finds and isolates
    # far more faults correctly than the same family untrained, tuned the same way
    from training.fdi.decision import tune_rule
    from training.fdi.train import detector_episodes

    va = load_arrays(root, "val")
    norm = Normaliser.fit(load_arrays(root, "train"))
    torch.manual_seed(0)
    _, untrained = tune_rule(detector_episodes(build_model("mlp", hidden=32), va, norm))

    def right(v):
        return (v["detection_rate"] or 0.0) * (v["correct_diagnosis_rate"] or 0.0)

    trained = cfg["tuning"]["val"]
    assert right(trained) > 0.5 and right(trained) > right(untrained["val"]) + 0.2, \
        (trained, untrained["val"])
    # resume: two more epochs from the checkpoint, same arguments except epochs refused
    a2 = Args(**{**a.__dict__, "resume": True})
    cfg2 = train(a2)
    assert cfg2["best_val_loss"] <= first + 1e-9


def test_robustness_table_for_any_policies():
    from baselines.fdi.robustness import CASES, results, table_policies

    name = next(n for n in CASES if "nan" in n.lower() or "dropout" in n.lower())
    res = results(["paper", "paper-ftc"], seeds=2, select=name)
    assert [c["case"] for c in res["cases"]] == [name] and res["policies"] == ["paper",
                                                                                 "paper-ftc"]
    assert "false_alarm_episodes" not in res["cases"][0]["results"]["paper"]  # no detector
    lines = table_policies(["paper", "paper-ftc"], seeds=2, select=name).splitlines()
    head = next(i for i, r in enumerate(lines) if r.startswith("| case |"))
    assert lines[head].startswith("| case | paper: survived | paper: false-alarm episodes")
    assert f"`{name}`" in lines[head + 2] and len(lines) == head + 3
    cells = [c.strip() for c in lines[head + 2].strip("|").split("|")]
    assert cells[2] == "-" and cells[6] in {"0", "1", "2"}  # paper has no detector


def test_training_never_reads_the_test_split(tiny_data, tmp_path, monkeypatch):
    """Normalisation and the decision rule are fitted on train/val only."""
    import training.fdi.train as tr

    root, _, _ = tiny_data
    asked = []
    real = tr.load_arrays

    def spy(r, split, *a, **k):
        asked.append(split)
        return real(r, split, *a, **k)

    monkeypatch.setattr(tr, "load_arrays", spy)
    cfg = tr.train(tr.Args(data=str(root), out=str(tmp_path / "m"), model="mlp", hidden=8,
                           epochs=1, mlp_rows_per_epoch=2000, progress=False, threads=1))
    assert sorted(set(asked)) == ["train", "val"]
    assert cfg["tuning"]["val"]["fault_free_hours"] > 0  # the rule was tuned on val


# ------------------------------------------------------------------ classes by name
def _detector_copy(tmp_path, edit_config=None, permutation=None):
    """A copy of the shipped detector folder, its config edited and its output classes
    (the last layer's rows of every sensor head) put in ``permutation`` order."""
    import json
    import shutil

    from maglev_gym.io import dumps_json
    from training.fdi.inference import SHIPPED

    out = tmp_path / "detector"
    shutil.copytree(SHIPPED, out)
    cfg = json.loads((out / "config.json").read_text())
    if permutation is not None:
        cfg["classes"] = [cfg["classes"][c] for c in permutation]
        state = torch.load(out / "model.pt", weights_only=True)
        n_c = len(permutation)
        rows = [s * n_c + c for s in range(len(SENSORS)) for c in permutation]
        state["net.4.weight"] = state["net.4.weight"][rows].clone()
        state["net.4.bias"] = state["net.4.bias"][rows].clone()
        torch.save(state, out / "model.pt")
    if edit_config is not None:
        edit_config(cfg)
    (out / "config.json").write_text(dumps_json(cfg) + "\n")
    return out


def test_shipped_detector_names_its_classes_and_survives_a_new_fault_type(user_fault_type,
                                                                          tmp_path):
    from maglev_gym.faults import FAULT_TYPE_IDS, FAULT_TYPES
    from training.fdi.inference import SHIPPED
    from training.fdi.policy import ClassifierFTC

    assert FAULT_TYPE_IDS[user_fault_type] == len(FAULT_TYPES) + 1
    b = load_detector(SHIPPED)
    assert b.classes == ("healthy", *FAULT_TYPES)
    assert b.class_codes.tolist() == [0] + [FAULT_TYPE_IDS[c] for c in FAULT_TYPES]
    scenarios, seeds = ["bias-current", "gain-flux"], [0]
    ref = [rollout_vector(ClassifierFTC(b), sc, seeds)[0] for sc in scenarios]
    assert ref[0].isolated[-1] == 2 and ref[0].fault_type[-1] in (FAULT_TYPE_IDS["bias"], -1)
    # the same network with its classes stored in another order diagnoses the same
    perm = [0, *range(len(b.classes) - 1, 0, -1)]
    shuffled = load_detector(_detector_copy(tmp_path, permutation=perm))
    assert shuffled.classes == tuple(b.classes[c] for c in perm)
    for sc, r in zip(scenarios, ref, strict=True):
        got = rollout_vector(ClassifierFTC(shuffled), sc, seeds)[0]
        for name in ("alarm", "isolated", "fault_type"):
            np.testing.assert_array_equal(getattr(got, name), getattr(r, name))
    # a model trained with the new type among its classes maps it to the env's code
    def rename_last(cfg):
        cfg["classes"][-1] = user_fault_type

    b2 = load_detector(_detector_copy(tmp_path / "2", rename_last))
    assert b2.class_codes[-1] == FAULT_TYPE_IDS[user_fault_type]


@pytest.mark.parametrize("edit, match", [
    (lambda c: c["classes"].__setitem__(3, "warp"), "fault types \\['warp'\\]"),
    (lambda c: c.pop("classes"), "names no output classes"),
    (lambda c: c["classes"].pop(), "weights do not load"),
    (lambda c: c.__setitem__("features", c["features"][:-1]), "trained on 76 features"),
    (lambda c: c.__setitem__("sensors", ["gap", "flux"]), "trained for sensors"),
    (lambda c: c["classes"].__setitem__(0, "bias"), "must start with 'healthy'"),
])
def test_detector_trained_on_other_classes_or_features_is_a_typed_error(edit, match,
                                                                         tmp_path):
    with pytest.raises(ModelError, match=match):
        load_detector(_detector_copy(tmp_path, edit))
