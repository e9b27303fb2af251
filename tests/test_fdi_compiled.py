"""The compiled detector step against the torch reference path (features, MLP, rule, loop)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from baselines.fdi import STATE_FIELDS  # noqa: E402
from maglev_gym.evaluation.rollout import rollout_vector  # noqa: E402
from maglev_gym.params import EMSParams  # noqa: E402
from training.fdi.compiled import CompiledMLPDetector, _features  # noqa: E402
from training.fdi.decision import DecisionRule  # noqa: E402
from training.fdi.features import (  # noqa: E402
    FEATURES,
    N_CLASSES,
    SENSORS,
    STEP_FEATURES,
    feature_matrix,
)
from training.fdi.models import build_model  # noqa: E402
from training.fdi.policy import ClassifierFTC  # noqa: E402

_IDX = {n: i for i, n in enumerate(STATE_FIELDS)}


@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
def test_features_equal_feature_matrix_bit_for_bit_incl_non_finite():
    p = EMSParams()
    rng = np.random.default_rng(0)
    n = 200
    rows = rng.normal(0.0, 1.0, (n, len(STATE_FIELDS)))
    rows[:, _IDX["gap_measured"]] = p.G_o + rng.normal(0, 2e-3, n)
    rows[:, _IDX["R_hat"]] = p.R_eff + rng.normal(0, 0.1, n)
    flux = p.B_o + rng.normal(0, 0.05, n)
    cur = p.I_o + rng.normal(0, 1.0, n)
    u = p.u_o + rng.normal(0, 50.0, n)
    rows[:5, _IDX["s_u"]] = [np.nan, np.inf, -np.inf, 1e5, -3e38]  # -> 0, 0, 0, clip, clip
    rows[5, _IDX["s_ub"]] = 1e300  # finite in float64, inf in float32 -> 0
    flux[6], cur[7] = np.nan, np.inf
    sig = {"gap_measured": rows[:, _IDX["gap_measured"]],
           "gap_estimated": rows[:, _IDX["gap_estimated"]],
           "gap_calculated": rows[:, _IDX["gap_calculated"]],
           "residual_me": rows[:, _IDX["s_me"]], "residual_mc": rows[:, _IDX["s_mc"]],
           "residual_ec": rows[:, _IDX["s_ec"]], "residual_circuit": rows[:, _IDX["s_u"]],
           "residual_circuit_flux_free": rows[:, _IDX["s_ub"]],
           "residual_circuit_current_free": rows[:, _IDX["s_ui"]],
           "R_estimate": rows[:, _IDX["R_hat"]], "flux_reading": flux,
           "current_reading": cur, "u_prev": u}
    ref = feature_matrix(sig, p)
    kc = np.array([p.G_o, p.B_o, p.I_o, p.u_o, p.R_eff])
    got = np.empty((n, len(STEP_FEATURES)), dtype=np.float32)
    for j in range(n):
        _features(rows[j], flux[j], cur[j], u[j], kc, got[j])
    assert np.array_equal(got, ref)
    assert got[0, 6] == 0.0 and got[3, 6] == 1e4 and got[4, 6] == -1e4 and got[5, 7] == 0.0


def test_compiled_mlp_stream_equals_torch_stream_step_within_1e_5():
    torch.manual_seed(0)
    m = build_model("mlp", lags=(0, 1, 3, 7), hidden=16).eval()
    n, T = 5, 30
    x = np.random.default_rng(1).normal(0.0, 2.0, (T, n, len(FEATURES))).astype(np.float32)
    cd = CompiledMLPDetector(m, np.zeros(len(FEATURES)), np.ones(len(FEATURES)),
                             DecisionRule())
    cd.reset(n)
    buf = m.stream_init(n)
    worst = 0.0
    with torch.no_grad():
        for k in range(T):
            if k == 12:  # env 2 starts a new episode: its buffer refills
                cd.fresh[2] = True
                buf = buf.clone()
                buf[2] = float("nan")
            logits, buf = m.stream_step(torch.from_numpy(x[k]), buf)
            ref = torch.softmax(logits, -1).numpy()
            got = cd.stream_probs(x[k])
            assert got.shape == (n, len(SENSORS), N_CLASSES)
            worst = max(worst, float(np.abs(got - ref).max()))
    assert worst < 1e-5


def _loop_pair(scenarios, seeds, batch_at=None):
    ref = ClassifierFTC(compiled=False)
    fast = ClassifierFTC()
    assert fast.compiled is not None and ref.compiled is None
    if batch_at is not None:
        fast.compiled.BATCH = batch_at
    return rollout_vector(ref, scenarios, seeds), rollout_vector(fast, scenarios, seeds)


@pytest.mark.parametrize("batch_at", [None, 1])  # one fused call; torch's products batched
def test_compiled_loop_takes_the_torch_paths_decisions(batch_at):
    scen = ["bias-flux", "drift-gap", "dropout-current", "nominal-rough"]
    ref, fast = _loop_pair(scen, [0, 1, 2, 3], batch_at)
    isolated_any = False
    for a, b in zip(ref, fast, strict=True):
        assert np.array_equal(a.action, b.action)
        assert np.array_equal(a.alarm, b.alarm)
        assert np.array_equal(a.isolated, b.isolated)
        assert np.array_equal(a.isolated_mask, b.isolated_mask)
        assert np.array_equal(a.fault_type, b.fault_type)
        assert np.array_equal(a.gap, b.gap)
        for s in SENSORS:
            assert np.allclose(a.signals[f"p_fault_{s}"], b.signals[f"p_fault_{s}"],
                               atol=1e-5, rtol=0.0)
        isolated_any |= bool((b.isolated >= 0).any())
    assert isolated_any  # the episodes exercise the isolation, not only the healthy path


@pytest.mark.parametrize("batch_at", [None, 1])  # one fused call; the batched stages
def test_compiled_predict_state_equals_torch_with_episode_starts(batch_at):
    rec = rollout_vector(ClassifierFTC(compiled=False), "bias-current", [0])[0]
    obs = np.repeat(rec.obs[:, None, :], 3, axis=1)  # (T, 3 envs, 3)
    obs[:, 1] *= 1.0 + 1e-3  # different rows per env
    ref, fast = ClassifierFTC(compiled=False), ClassifierFTC()
    if batch_at is not None:
        fast.compiled.BATCH = batch_at
    sr = sf = None
    T = min(len(obs), 1600)
    for k in range(T):
        es = np.array([k == 1200, False, k == 900])
        es = es if es.any() or k % 2 else None  # no flags at all: the path without starts
        ar, sr = ref.predict(obs[k], sr, es)
        af, sf = fast.predict(obs[k], sf, es)
        # the controller's and FDI's rows, run lengths and types exactly; the evidence
        # statistics (sums of logits of probabilities equal within 1e-5) closely
        assert np.array_equal(ar, af) and np.array_equal(sr[:, :-3], sf[:, :-3]), k
        assert np.allclose(sr[:, -3:], sf[:, -3:], rtol=1e-3, atol=1e-3), k
    assert ref.diagnosis().isolated.tolist() == fast.diagnosis().isolated.tolist()
    assert (fast.diagnosis().isolated >= 0).any()


def test_batched_rule_evidence_equals_the_cusum_formula_incl_where_it_skips_the_logs():
    """The batched rule's evidence statistic against ``max(0, g + fault_logit(p) - offset)``
    in numpy, on a grid of probabilities and previous statistics around the compiled
    rule's shortcut (no logarithms where the statistic stays 0) and for offsets of
    either sign; exactly 0 where the formula gives 0, equal within rounding elsewhere."""
    from baselines.fdi.kernel import STATE_INDEX
    from training.fdi.compiled import _clf_decide
    from training.fdi.decision import fault_logit

    S, C = len(SENSORS), N_CLASSES
    p_target = np.concatenate([np.linspace(0.2, 0.3, 81), [1e-12, 0.01, 0.6, 0.9, 0.999999]])
    checked_zero = checked_pos = 0
    for off in (1.5, 0.0, -0.5, 3.0):
        g_prev = np.array([0.0, max(off, 0.0), off + 0.5, off + 0.999, off + 1.0, off + 1.001,
                           off + 1.05, off + 1.1, off + 1.15, off + 1.3, off + 2.0, 7.5])
        g_prev = g_prev[g_prev >= 0.0]  # the statistic is never negative
        pp, gg = np.meshgrid(p_target, g_prev, indexing="ij")
        pp, gg = pp.ravel(), gg.ravel()
        n = pp.size
        gs0, run0 = 0, len(STATE_INDEX)
        m = run0 + 3 * S
        prev = np.zeros((n, m))
        prev[:, gs0 + STATE_INDEX["isolated"]] = -1.0
        prev[:, run0 + 2 * S:] = gg[:, None]
        new = prev.copy()
        # softmax numerators: healthy 1, each fault class r / (C - 1): P(healthy) = 1 / (1 + r)
        r = pp / (1.0 - pp)
        z = np.zeros((n, 32), dtype=np.float32)  # padded as the batched path's buffer
        for s in range(S):
            z[:, s * C] = 1.0
            z[:, s * C + 1:(s + 1) * C] = (r / (C - 1))[:, None].astype(np.float32)
        p_out = np.empty((n, S), dtype=np.float32)
        thr = np.array([2.0, 2.0], dtype=np.float32)  # nothing isolates
        rule_p = np.array([off, np.inf, 1.0])
        _clf_decide(z, prev, np.zeros(n, dtype=bool), new, gs0, run0, thr, 1e9, rule_p, p_out,
                    np.arange(C, dtype=np.int64))
        got = new[:, run0 + 2 * S:]
        ref = np.maximum(0.0, gg[:, None] + fault_logit(p_out) - off)
        assert np.array_equal(got == 0.0, ref == 0.0), off
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
        checked_zero += int((ref == 0.0).sum())
        checked_pos += int((ref > 0.0).sum())
        assert np.all(new[:, run0:run0 + S] == 0.0)  # run lengths: nothing above thr
    assert checked_zero > 100 and checked_pos > 100  # both sides of the shortcut are hit


def test_compiled_lag_windows_take_the_torch_paths_decisions(tmp_path):
    """A lagged MLP (ring buffer, lag windows) of another width: the fused per-env call
    and the batched stages equal the torch path in the loop."""
    from training.fdi.inference import load_detector, save_detector

    torch.manual_seed(3)
    m = build_model("mlp", lags=(0, 2, 5), hidden=24).eval()
    b = load_detector()
    save_detector(tmp_path, m, "mlp", {"lags": [0, 2, 5], "hidden": 24}, b.norm, b.rule, {})
    scen, seeds = ["bias-flux", "nominal-rough"], [0, 1]
    ref = rollout_vector(ClassifierFTC(tmp_path, compiled=False), scen, seeds)
    for batch_at in (None, 1):
        pol = ClassifierFTC(tmp_path)
        assert pol.compiled is not None and pol.compiled.L == 6
        if batch_at is not None:
            pol.compiled.BATCH = batch_at
        fast = rollout_vector(pol, scen, seeds)
        for a, c in zip(ref, fast, strict=True):
            assert np.array_equal(a.action, c.action)
            assert np.array_equal(a.isolated_mask, c.isolated_mask)
            assert np.array_equal(a.fault_type, c.fault_type)
            for s in SENSORS:
                assert np.allclose(a.signals[f"p_fault_{s}"], c.signals[f"p_fault_{s}"],
                                   atol=1e-5, rtol=0.0)


def test_other_families_keep_the_torch_path(tmp_path):
    from training.fdi.dataset import Normaliser
    from training.fdi.inference import save_detector

    m = build_model("gru", hidden=4)
    norm = Normaliser(np.zeros(len(FEATURES), np.float32), np.ones(len(FEATURES), np.float32))
    save_detector(tmp_path, m, "gru", {"hidden": 4}, norm, DecisionRule(), {})
    assert ClassifierFTC(tmp_path).compiled is None


# ------------------------------------------------------------------ the data loop
class _ReferenceCollector:
    """The data loop's columns through rollout_vector's observers, in plain numpy."""

    def __init__(self, ctrl, n, steps, delays, dt):
        from training.fdi.data import _FLOATS, SIGNALS

        self.ctrl, self.floats, self.signals = ctrl, _FLOATS, SIGNALS
        self.cols = {c: np.zeros((n, steps), dtype=np.float32) for c in _FLOATS}
        self.active = np.zeros((n, steps, 3), dtype=bool)
        self.label = np.zeros((n, steps, 3), dtype=np.int8)
        self.u_last = np.full(n, ctrl.params.u_o)
        self.delays, self.dt = np.asarray(delays)[:, None], dt

    def __call__(self, s):
        k, c = s.k, self.cols
        if k < c["time"].shape[1]:
            c["time"][:, k] = s.info["time"]
            for j, name in enumerate(("gap_reading", "flux_reading", "current_reading")):
                c[name][:, k] = s.obs[:, j]
            c["u_prev"][:, k] = self.u_last
            c["voltage"][:, k] = s.info["voltage"]
            c["true_gap"][:, k] = s.info["true_gap"]
            c["reward"][:, k] = s.reward
            for name in self.signals:
                c[name][:, k] = s.signals[name]
            self.active[:, k] = np.asarray(s.info["fault_active"])[:, :3]
            self.label[:, k] = np.asarray(s.info["fault_label"])[:, :3]
        self.u_last = self.ctrl.params.u_o + self.ctrl.u_span * s.action[:, 0]
        # the oracle references' rule, the one home the compiled loop must agree with
        from baselines.fdi.oracle import due_isolation

        due = due_isolation(np.full(len(self.delays), s.k * self.dt), s.info["fault_active"],
                            s.info["fault_onset"], self.delays)
        if due.any():
            self.ctrl.fdi.isolate(self.ctrl.gap_source_state(), due)


def test_compiled_data_loop_equals_the_observer_loop():
    from baselines.fdi import paper_ftc
    from training.fdi.data import _FLOATS, fly_chunk
    from training.fdi.episodes import EpisodeConfig, episode_spec

    specs = [episode_spec("train", i, EpisodeConfig()) for i in range(6)]
    steps_t, eps_t = fly_chunk(specs)
    ctrl = paper_ftc(external_isolation=True)
    steps = max(int(round(s.scenario.duration / 1e-3)) for s in specs) + 1
    col = _ReferenceCollector(ctrl, len(specs), steps, [s.oracle_delay for s in specs], 1e-3)
    recs = rollout_vector(ctrl, [s.scenario for s in specs], [s.env_seed for s in specs],
                          env_kwargs={"dt": 1e-3}, record_signals=False, observers=(col,))
    lengths = np.array([len(r.t) for r in recs])
    keep = np.arange(steps)[None, :] < lengths[:, None]
    assert steps_t.num_rows == lengths.sum()
    assert eps_t.column("lost").to_pylist() == [bool(r.terminated) for r in recs]
    for name in _FLOATS:
        assert np.array_equal(steps_t.column(name).to_numpy(), col.cols[name][keep],
                              equal_nan=True), name
    for j, s in enumerate(SENSORS):
        assert np.array_equal(steps_t.column(f"fault_active_{s}").to_numpy(),
                              col.active[..., j][keep])
        assert np.array_equal(steps_t.column(f"fault_label_{s}").to_numpy(),
                              col.label[..., j][keep])
    assert steps_t.column("fault_active_gap").to_numpy().any() or \
        steps_t.column("fault_active_flux").to_numpy().any() or \
        steps_t.column("fault_active_current").to_numpy().any()


def test_compiled_evidence_path_takes_the_torch_paths_decisions():
    from dataclasses import replace

    from training.fdi.inference import load_detector

    b = load_detector()
    b.rule = replace(b.rule, evidence_offset=0.0, evidence_threshold=30.0)
    scen = ["drift-flux", "drift-current", "nominal-rough"]
    ref = rollout_vector(ClassifierFTC(b, compiled=False), scen, [0, 1, 2])
    fast = rollout_vector(ClassifierFTC(b), scen, [0, 1, 2])
    for a, c in zip(ref, fast, strict=True):
        assert np.array_equal(a.isolated, c.isolated)
        assert np.array_equal(a.isolated_mask, c.isolated_mask)
        assert np.array_equal(a.action, c.action)
    assert any((c.isolated >= 0).any() for c in fast)


def test_compiled_first_final_rule_takes_the_torch_paths_decisions():
    """Without a second isolation (the rule's ``second_isolation=False``) the compiled and
    torch paths keep the first isolated set, on a catalogue case where the default rule
    adds a second sensor later (stuck current under the integral cascade)."""
    from dataclasses import replace

    from training.fdi.inference import load_detector

    b = load_detector()
    first = replace(b.rule, second_isolation=False)
    runs = {}
    for name, rule in (("default", b.rule), ("first", first)):
        b.rule = rule
        ref = rollout_vector(ClassifierFTC(b, compiled=False, controller="paper-i"),
                             "stuck-current", [2, 5])
        fast = rollout_vector(ClassifierFTC(b, controller="paper-i"), "stuck-current", [2, 5])
        for a, c in zip(ref, fast, strict=True):
            assert np.array_equal(a.isolated_mask, c.isolated_mask)
            assert np.array_equal(a.action, c.action)
        runs[name] = fast
    assert any(r.isolated_mask[-1].sum() == 2 for r in runs["default"])  # the case is hit
    for r in runs["first"]:
        assert r.isolated_mask[-1].tolist() == [False, False, True]
