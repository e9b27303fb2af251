"""The shipped detector family in the loop, compiled: features, MLP, decision rule in one step.

:class:`CompiledMLPDetector` runs, per env and sample, what ``clf-ftc``
(:class:`training.fdi.policy.ClassifierFTC`) does after the FDI's step, in one
numba call without torch: the features of the FDI's signals
(:func:`training.fdi.features.feature_matrix`, the same formulas, float32, and the
history recursion :func:`training.fdi.features.history_row` itself), the normalisation,
the lag-window ring buffer of :class:`~training.fdi.models.MLPDetector`'s streaming,
the three layers (float32, weights copied from the torch model), the softmax, the
decision rule (:class:`~training.fdi.decision.DecisionRule`: run lengths, fast path,
rule 0's stop) and the isolation
(:meth:`baselines.fdi.FaultTolerantGap.isolate`'s bookkeeping). torch stays the
training path and the reference: the tests check this step against
:meth:`MLPDetector.stream_step` (probabilities within 1e-5) and the loop's
isolations and actions against the torch path's on stored rollouts.

From :attr:`CompiledMLPDetector.BATCH` envs on, the same sample runs in stages over all
envs (:meth:`CompiledMLPDetector.step`): one compiled call builds every env's input row
(:func:`_clf_inputs`: features, history, normalisation, lag window, in that order per
env), the three products run batched through torch's BLAS into buffers kept from call
to call, the softmax's ``exp`` runs as one vectorised numpy call between a compiled
shift (:func:`_clf_shift`) and a compiled normalisation, rule and isolation
(:func:`_clf_decide`). The per-env helpers are inlined into these calls, and the kernels
divide under IEEE rules (``error_model="numpy"``: no per-division zero check, so the
normalisation vectorises; no divisor here is 0).

The kernel reads the FDI's state rows through :data:`baselines.fdi.kernel.STATE_INDEX`
and the decision state (run lengths, types) from the ``clf-ftc`` state row's
columns after the controller's and the FDI's.

Only the MLP family is compiled; the GRU and TCN run through torch
(:class:`~training.fdi.inference.StreamingDetector`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from numba import njit

from baselines.fdi.kernel import STATE_INDEX, isolate_row
from maglev_gym.params import EMSParams
from training.fdi.decision import DecisionRule
from training.fdi.features import (
    FEATURES,
    N_HISTORY_STATE,
    N_NOISE_STATE,
    SENSORS,
    STEP_FEATURES,
    f32_clip,
    history_row,
    noise_reference,
    noise_row,
)
from training.fdi.models import MLPDetector, ModelError

__all__ = ["CompiledMLPDetector", "mlp_stream_step"]

_S = len(SENSORS)
_F = len(FEATURES)

# FDI state columns the features and the isolation read (baselines.fdi.kernel layout)
_GM = STATE_INDEX["gap_measured"]
_GE = STATE_INDEX["gap_estimated"]
_GC = STATE_INDEX["gap_calculated"]
_SME = STATE_INDEX["s_me"]
_SMC = STATE_INDEX["s_mc"]
_SEC = STATE_INDEX["s_ec"]
_SU = STATE_INDEX["s_u"]
_SUB = STATE_INDEX["s_ub"]
_SUI = STATE_INDEX["s_ui"]
_RHAT = STATE_INDEX["R_hat"]
_MASK = STATE_INDEX["isolated_mask"]

# feature coefficient vector (operating point and nominal resistance)
_K_GO, _K_BO, _K_IO, _K_UO, _K_R = range(5)

assert STEP_FEATURES == ("r_me", "r_mc", "r_ec", "s_me", "s_mc", "s_ec", "s_u", "s_ub", "s_ui",
                    "gap", "flux", "current", "u", "dR")  # the order _features writes


@njit(cache=True, error_model="numpy", inline="always")
def _features(gs, flux, current, u_prev, kc, out):  # pragma: no cover - numba
    """The :data:`STEP_FEATURES` of one env from its FDI row ``gs`` (feature_matrix's formulas)."""
    mm = 1e3
    gm = gs[_GM]
    ge = gs[_GE]
    gc = gs[_GC]
    out[0] = f32_clip((gm - ge) * mm)
    out[1] = f32_clip((gm - gc) * mm)
    out[2] = f32_clip((ge - gc) * mm)
    out[3] = f32_clip(gs[_SME] * mm)
    out[4] = f32_clip(gs[_SMC] * mm)
    out[5] = f32_clip(gs[_SEC] * mm)
    out[6] = f32_clip(gs[_SU])
    out[7] = f32_clip(gs[_SUB])
    out[8] = f32_clip(gs[_SUI])
    out[9] = f32_clip((gm - kc[_K_GO]) * mm)
    out[10] = f32_clip(flux - kc[_K_BO])
    out[11] = f32_clip(current - kc[_K_IO])
    out[12] = f32_clip((u_prev - kc[_K_UO]) / 10.0)
    out[13] = f32_clip(gs[_RHAT] - kc[_K_R])


@njit(cache=True, error_model="numpy", inline="always")
def _mlp_row(x, w1, b1, w2, b2, w3, b3, h1, h2, logits):  # pragma: no cover - numba
    """The MLP's logits for one lag window ``x`` (flattened ``(n_lags * F,)``)."""
    H1 = b1.shape[0]
    H2 = b2.shape[0]
    NO = b3.shape[0]
    for o in range(H1):
        h1[o] = b1[o]
    for i in range(x.shape[0]):
        xv = x[i]
        for o in range(H1):
            h1[o] += xv * w1[i, o]
    for o in range(H2):
        h2[o] = b2[o]
    for i in range(H1):
        v = h1[i]
        if v > 0.0:  # ReLU: a zero unit adds nothing
            for o in range(H2):
                h2[o] += v * w2[i, o]
    for o in range(NO):
        logits[o] = b3[o]
    for i in range(H2):
        v = h2[i]
        if v > 0.0:
            for o in range(NO):
                logits[o] += v * w3[i, o]


@njit(cache=True, error_model="numpy", inline="always")
def _softmax(logits, s, nc, probs):  # pragma: no cover - numba
    """Softmax of sensor ``s``'s ``nc`` logits into ``probs`` (float32)."""
    m = logits[s * nc]
    for c in range(1, nc):
        if logits[s * nc + c] > m:
            m = logits[s * nc + c]
    for c in range(nc):
        probs[c] = np.float32(np.exp(logits[s * nc + c] - m))
    _normalise(probs, 0, nc, probs)


@njit(cache=True, error_model="numpy", inline="always")
def _normalise(z, o, nc, probs):  # pragma: no cover - numba
    """The softmax's last step: ``probs[c] = z[o + c] / sum(z[o:o + nc])`` (float32)."""
    tot = np.float32(0.0)
    for c in range(nc):
        tot += z[o + c]
    for c in range(nc):
        probs[c] = z[o + c] / tot


@njit(cache=True, error_model="numpy", inline="always")
def _push_window(x, refill, buf, k, fresh, lags, j, window):  # pragma: no cover - numba
    """Write env ``j``'s features ``x`` into its ring buffer at row ``k`` (the whole buffer
    where it is empty: the stream's clamping at an episode's start) and gather its lag
    window into ``window`` (``(n_lags * F,)``, lag-major as the MLP's input).

    ``buf`` is ``(L, n, F)``: a sample's rows of all envs lie together, so a step reads
    ``n_lags`` contiguous blocks instead of ``n_lags`` scattered rows per env."""
    nf = buf.shape[2]
    L = buf.shape[0]
    if L == 1:  # no lags: the window is the sample (the buffer is never read)
        for f in range(nf):
            window[f] = x[f]
        fresh[j] = False
        return
    if refill or fresh[j]:
        for r in range(L):
            for f in range(nf):
                buf[r, j, f] = x[f]
        fresh[j] = False
    else:
        for f in range(nf):
            buf[k, j, f] = x[f]
    for li in range(lags.shape[0]):
        slot = (k - lags[li]) % L
        for f in range(nf):
            window[li * nf + f] = buf[slot, j, f]


@njit(cache=True, error_model="numpy")
def mlp_stream_step(x, buf, kpos, fresh, lags, w1, b1, w2, b2, w3, b3, probs):  # pragma: no cover
    """:meth:`MLPDetector.stream_step` and the softmax for normalised features ``x (n, F)``.

    ``buf (L, n, F)`` float32 ring buffers, ``kpos`` ``(1,)`` int64 the newest row (shared
    by all envs), ``fresh (n,)`` bool envs whose buffer is empty; writes ``probs (n, S, C)``.
    """
    L = buf.shape[0]
    k = (kpos[0] + 1) % L
    kpos[0] = k
    window = np.empty(w1.shape[0], dtype=np.float32)
    h1 = np.empty(b1.shape[0], dtype=np.float32)
    h2 = np.empty(b2.shape[0], dtype=np.float32)
    logits = np.empty(b3.shape[0], dtype=np.float32)
    nc = probs.shape[2]
    for j in range(x.shape[0]):
        _push_window(x[j], False, buf, k, fresh, lags, j, window)
        _mlp_row(window, w1, b1, w2, b2, w3, b3, h1, h2, logits)
        for s in range(probs.shape[1]):
            _softmax(logits, s, nc, probs[j, s])


@njit(cache=True, error_model="numpy", inline="always")
def _input_row(obs, prev, start, new, ucol, gs0, mean, std, kc, hist, nstate, nref, buf, k,
               fresh, lags, j, feat, window):  # pragma: no cover - numba
    """Env ``j``'s features (:func:`_raw_row`), normalised, into its ring buffer, its lag
    window into ``window``."""
    _raw_row(obs, prev, start, new, ucol, gs0, kc, hist, nstate, nref, fresh, j, feat)
    _standardise(feat, mean, std)
    _push_window(feat, start[j], buf, k, fresh, lags, j, window)


@njit(cache=True, error_model="numpy", inline="always")
def _raw_row(obs, prev, start, new, ucol, gs0, kc, hist, nstate, nref, fresh, j,
             feat):  # pragma: no cover - numba
    """Env ``j``'s features before the normalisation: per-step, the noise scaling on
    ``nstate[j]`` with reference levels ``nref`` (empty: none), then the history recursion
    on ``hist[j]`` (both restarted at an episode's first sample or an empty buffer)."""
    u_prev = kc[_K_UO] if start[j] else prev[j, ucol]
    _features(new[j, gs0:], obs[j, 1], obs[j, 2], u_prev, kc, feat)
    noise_row(feat, nstate[j], start[j] or fresh[j], nref)
    history_row(feat, hist[j], start[j] or fresh[j])


@njit(cache=True, error_model="numpy", inline="always")
def _standardise(feat, mean, std):  # pragma: no cover - numba
    """The training split's normalisation ``(x - mean) / std``, in place."""
    for f in range(feat.shape[0]):
        feat[f] = (feat[f] - mean[f]) / std[f]


@njit(cache=True, error_model="numpy", inline="always")
def _decide_row(logits, prev, start, new, gs0, run0, thr, persistence, rule_p, j, probs,
                best, p_out, codes):  # pragma: no cover - numba
    """Env ``j``'s softmax of its ``logits (S * C,)``, then :func:`_rule_row`."""
    nc = probs.shape[1]
    for s in range(p_out.shape[1]):
        _softmax(logits, s, nc, probs[s])
    bits = _rule_row(probs, prev, start, new, gs0, run0, thr, persistence, rule_p, j, best,
                     p_out, codes)
    if bits:
        isolate_row(new[j, gs0:], bits)


@njit(cache=True, error_model="numpy", inline="always")
def _rule_row(probs, prev, start, new, gs0, run0, thr, persistence, rule_p, j, best, p_out,
              codes):  # pragma: no cover - numba
    """Env ``j``'s decision rule from its probabilities ``probs (S, C)``: the sensors to
    isolate now (a bit set for :func:`~baselines.fdi.kernel.isolate_row`, which the caller
    applies; their types are written); ``codes (C,)`` the env's fault type code of each
    output class; ``rule_p``
    ``[evidence_offset, evidence_threshold, second_isolation]`` (the evidence path's, its
    statistic at ``run0 + 2 S``; ``second_isolation`` 1.0 or 0.0:
    :class:`~training.fdi.decision.DecisionRule`)."""
    S = _S  # a constant: the loops over the sensors unroll
    nc = probs.shape[1]
    st = start[j]
    mask = int(np.rint(new[j, gs0 + _MASK]))
    rule0 = False
    for s in range(S):
        p = np.float32(1.0) - probs[s, 0]
        p_out[j, s] = p
        run = 0.0 if st else prev[j, run0 + s]
        run = run + 1.0 if p > thr[0] else 0.0
        new[j, run0 + s] = run
        # the evidence path: CUSUM of the fault logit (decision.fault_logit's clipping)
        q = min(max(np.float64(p), 1e-9), 1.0 - 1e-9)
        g = 0.0 if st else prev[j, run0 + 2 * S + s]
        if q < 0.25 and g <= rule_p[0] + 1.0:
            # the logit is below log(1/3) < -1: the sum is negative and the statistic 0,
            # as below, without the two logarithms (the healthy path's usual case)
            new[j, run0 + 2 * S + s] = 0.0
        else:
            new[j, run0 + 2 * S + s] = max(0.0, g + (np.log(q) - np.log1p(-q)) - rule_p[0])
        ty = 0.0 if st else prev[j, run0 + S + s]
        new[j, run0 + S + s] = ty
        if (mask >> s) & 1 and ty <= 0.0:
            rule0 = True  # rule 0 isolated this sensor: the detector isolates nothing more
        b = 1
        for c in range(2, nc):
            if probs[s, c] > probs[s, b]:
                b = c
        best[s] = b
    if rule0:
        return 0
    if mask != 0 and rule_p[2] < 0.5:
        return 0  # one sensor isolated and no second isolation by the rule
    bits = 0
    for s in range(S):
        if (mask >> s) & 1:
            continue
        if new[j, run0 + s] >= persistence or p_out[j, s] > thr[1] \
                or new[j, run0 + 2 * S + s] > rule_p[1]:
            bits |= 1 << s
            new[j, run0 + S + s] = float(codes[best[s]])
    return bits


@njit(cache=True, error_model="numpy")
def _clf_step(obs, prev, start, new, p_out, ucol, gs0, run0, mean, std, kc, hist, nstate, nref,
              buf, kpos, fresh, lags, w1, b1, w2, b2, w3, b3, thr, persistence, rule_p, codes
              ):  # pragma: no cover - numba
    """The detector's sample for every env, after the controller's and the FDI's step.

    ``obs (n, >= 3)`` readings; ``prev (n, m)`` the state rows before this sample
    (the voltage applied over the last period at column ``ucol`` and the run lengths,
    the types, then the evidence statistics at ``run0``; ignored where ``start``);
    ``new (n, m)`` the rows after the FDI's step, whose FDI columns (from ``gs0``) the
    isolation updates and whose run lengths / types / evidence this writes. ``thr``
    float32 ``[threshold, fast_threshold]``;
    ``p_out (n, S)`` float32 fault probabilities ``1 - P(healthy)``.
    """
    L = buf.shape[0]
    S = p_out.shape[1]
    k = (kpos[0] + 1) % L
    kpos[0] = k
    feat = np.empty(mean.shape[0], dtype=np.float32)
    window = np.empty(w1.shape[0], dtype=np.float32)
    h1 = np.empty(b1.shape[0], dtype=np.float32)
    h2 = np.empty(b2.shape[0], dtype=np.float32)
    logits = np.empty(b3.shape[0], dtype=np.float32)
    probs = np.empty((S, b3.shape[0] // S), dtype=np.float32)
    best = np.empty(S, dtype=np.int64)
    for j in range(obs.shape[0]):
        _input_row(obs, prev, start, new, ucol, gs0, mean, std, kc, hist, nstate, nref, buf, k,
                   fresh, lags, j, feat, window)
        _mlp_row(window, w1, b1, w2, b2, w3, b3, h1, h2, logits)
        _decide_row(logits, prev, start, new, gs0, run0, thr, persistence, rule_p, j, probs,
                    best, p_out, codes)


@njit(cache=True, error_model="numpy")
def _clf_inputs(obs, prev, start, new, ucol, gs0, mean, std, kc, hist, nstate, nref, buf, kpos,
                fresh, lags, windows):  # pragma: no cover - numba
    """The batched path's first half: every env's lag window into ``windows (n, n_lags * F)``."""
    k = (kpos[0] + 1) % buf.shape[0]
    kpos[0] = k
    if buf.shape[0] == 1:  # no lags: each env's window is its features (_input_row's)
        for j in range(obs.shape[0]):
            w = windows[j]
            _raw_row(obs, prev, start, new, ucol, gs0, kc, hist, nstate, nref, fresh, j, w)
            _standardise(w, mean, std)
            fresh[j] = False
        return
    feat = np.empty(mean.shape[0], dtype=np.float32)
    for j in range(obs.shape[0]):
        _input_row(obs, prev, start, new, ucol, gs0, mean, std, kc, hist, nstate, nref, buf, k,
                   fresh, lags, j, feat, windows[j])


@njit(cache=True, error_model="numpy")
def _clf_shift(logits, S, nc):  # pragma: no cover - numba
    """The batched softmax's first step, in place on ``logits (n, >= S * nc)``: each sensor's
    ``nc`` logits minus their maximum (:func:`_softmax`'s; their ``exp``, one vectorised call
    over all envs, are the numerators :func:`_clf_decide` normalises); columns from
    ``S * nc`` on (padding) are set to 0."""
    for j in range(logits.shape[0]):
        for s in range(S):
            o = s * nc
            m = logits[j, o]
            for c in range(1, nc):
                if logits[j, o + c] > m:
                    m = logits[j, o + c]
            for c in range(nc):
                logits[j, o + c] = logits[j, o + c] - m
        for c in range(S * nc, logits.shape[1]):
            logits[j, c] = 0.0


@njit(cache=True, error_model="numpy")
def _clf_decide(z, prev, start, new, gs0, run0, thr, persistence, rule_p, p_out,
                codes):  # pragma: no cover - numba
    """The batched path's last step: each env's probabilities from the softmax numerators
    ``z (n, >= S * C)`` (``exp`` of :func:`_clf_shift`'s; ``C = len(codes)``, the columns
    after ``S * C`` are padding), the rule and the isolation."""
    S = p_out.shape[1]
    nc = codes.shape[0]
    probs = np.empty((S, nc), dtype=np.float32)
    best = np.empty(S, dtype=np.int64)
    bits = np.zeros(z.shape[0], dtype=np.int64)
    any_bits = False
    for j in range(z.shape[0]):
        zj = z[j]
        for s in range(S):
            _normalise(zj, s * nc, nc, probs[s])
        bits[j] = _rule_row(probs, prev, start, new, gs0, run0, thr, persistence, rule_p, j,
                            best, p_out, codes)
        any_bits |= bits[j] != 0
    if any_bits:  # the isolations after the rule's loop, which then stays free of calls
        for j in range(z.shape[0]):
            if bits[j]:
                isolate_row(new[j, gs0:], bits[j])


def _mlp_weights(model: MLPDetector) -> tuple[np.ndarray, ...]:
    lin = [m for m in model.net if isinstance(m, torch.nn.Linear)]
    if len(lin) != 3:
        raise ModelError(f"the compiled MLP has three linear layers, this model {len(lin)}")
    out: list[np.ndarray] = []
    for m in lin:
        out.append(np.ascontiguousarray(m.weight.detach().numpy().T, dtype=np.float32))
        out.append(np.ascontiguousarray(m.bias.detach().numpy(), dtype=np.float32))
    return tuple(out)


class CompiledMLPDetector:
    """``clf-ftc``'s per-sample detector for an :class:`MLPDetector`, compiled (module docstring).

    From :attr:`BATCH` envs on, the network's three products run batched through torch
    (the same ``addmm`` calls as the torch path, into buffers kept from call to call) and
    the softmax's ``exp`` through one vectorised numpy call, the rest compiled.

    Args:
        model: The trained MLP (its weights are copied).
        mean, std: The training split's normalisation (:class:`~training.fdi.dataset.Normaliser`).
        rule: The decision rule.
        params: Nominal plant parameters (the features' operating point).
        class_codes: The env's fault type code of each output class
            (:attr:`~training.fdi.inference.DetectorBundle.class_codes`; ``None``: the
            class index).
        noise_ref: The noise scaling's reference levels
            (:func:`~training.fdi.features.noise_row`; ``None``: none).
    """

    BATCH: int = 32
    """Envs from which the products run batched through torch."""

    def __init__(self, model: MLPDetector, mean: np.ndarray, std: np.ndarray,
                 rule: DecisionRule, params: EMSParams | None = None,
                 class_codes: np.ndarray | None = None,
                 noise_ref: np.ndarray | None = None) -> None:
        p = params or EMSParams()
        self.nref = noise_reference(noise_ref)
        self.lags = np.asarray(model.lags, dtype=np.int64)
        self.L = int(self.lags.max()) + 1
        self.weights = _mlp_weights(model)
        self.n_features = self.weights[0].shape[0] // len(self.lags)
        self.mean = np.ascontiguousarray(mean, dtype=np.float32)
        self.std = np.ascontiguousarray(std, dtype=np.float32)
        self.kc = np.array([p.G_o, p.B_o, p.I_o, p.u_o, p.R_eff], dtype=np.float64)
        # the torch path compares float32 probabilities with the thresholds cast to float32
        self.thr = np.array([rule.threshold, rule.fast_threshold], dtype=np.float32)
        self.persistence = float(rule.persistence)
        self.rule_p = np.array([rule.evidence_offset, rule.evidence_threshold,
                                1.0 if rule.second_isolation else 0.0])
        n_classes = self.weights[-1].shape[0] // len(SENSORS)
        self.codes = (np.arange(n_classes, dtype=np.int64) if class_codes is None
                      else np.ascontiguousarray(class_codes, dtype=np.int64))
        self.n = 0
        if self.n_features != len(FEATURES):
            raise ModelError(f"the model reads {self.n_features} features per lag, this "
                             f"version computes {len(FEATURES)} ({FEATURES[0]}..)")
        self.buf = np.zeros((self.L, 0, self.n_features), dtype=np.float32)
        self.hist = np.zeros((0, N_HISTORY_STATE))
        self.nstate = np.zeros((0, N_NOISE_STATE))
        self.kpos = np.zeros(1, dtype=np.int64)
        self.fresh = np.ones(0, dtype=bool)
        # the batched products' weights: the output layer padded with zero columns to a
        # multiple of 16 (BLAS runs 32 outputs faster than 27; the padding is never read)
        w3, b3 = self.weights[4:]
        n_pad = -(-w3.shape[1] // 16) * 16
        w3p = np.zeros((w3.shape[0], n_pad), dtype=np.float32)
        w3p[:, : w3.shape[1]] = w3
        b3p = np.zeros(n_pad, dtype=np.float32)
        b3p[: b3.shape[0]] = b3
        self._torch = tuple(torch.from_numpy(w) for w in (*self.weights[:4], w3p, b3p))
        self._batch: tuple[Any, ...] = ()
        self._layout = (0, 0, 0)
        self._bind()

    def reset(self, n: int) -> None:
        """Empty buffers for ``n`` envs."""
        self.n = int(n)
        self.buf = np.zeros((self.L, self.n, self.n_features), dtype=np.float32)
        self.hist = np.zeros((self.n, N_HISTORY_STATE))
        self.nstate = np.zeros((self.n, N_NOISE_STATE))
        self.kpos[0] = 0
        self.fresh = np.ones(self.n, dtype=bool)
        self._bind()

    def stream_probs(self, x: np.ndarray) -> np.ndarray:
        """Probabilities ``(n, S, C)`` for normalised features ``x (n, F)`` (one sample)."""
        x = np.ascontiguousarray(x, dtype=np.float32)
        if x.shape[0] != self.n:
            self.reset(x.shape[0])
        probs = np.empty((self.n, _S, self.codes.shape[0]), dtype=np.float32)
        mlp_stream_step(x, self.buf, self.kpos, self.fresh, self.lags, *self.weights, probs)
        return probs

    def layout(self, ucol: int, gs0: int, run0: int) -> None:
        """The state rows' layout :meth:`step` reads (see :func:`_clf_step`)."""
        self._layout = (int(ucol), int(gs0), int(run0))
        self._bind()

    def _bind(self) -> None:
        # the compiled call's constant arguments, gathered once (per-call Python costs
        # as much as the network at one env)
        self._args = (*self._layout, self.mean, self.std, self.kc, self.hist, self.nstate,
                      self.nref, self.buf,
                      self.kpos, self.fresh, self.lags, *self.weights, self.thr, self.persistence,
                      self.rule_p, self.codes)

    def _batch_buffers(self, n: int) -> tuple[Any, ...]:
        """The batched path's arrays for ``n`` envs: lag windows, the two hidden layers
        and the logits (float32, numpy and the torch tensors sharing their memory)."""
        arrs = [np.empty((n, w.shape[0]), dtype=np.float32) for w in self._torch[1::2]]
        arrs.insert(0, np.empty((n, self.weights[0].shape[0]), dtype=np.float32))
        return (*arrs, *(torch.from_numpy(a) for a in arrs))

    def step(self, obs: np.ndarray, prev: np.ndarray, start: np.ndarray, new: np.ndarray,
             p_out: np.ndarray) -> None:
        """One sample for every env in place on ``new`` (see :func:`_clf_step`; the layout
        set by :meth:`layout`); unchecked.

        Below :attr:`BATCH` envs one compiled call does it all; from there on the three
        matrix products run batched through torch (its BLAS beats a per-env loop) and the
        softmax's ``exp`` through numpy (vectorised), between compiled calls that build the
        lag windows (:func:`_clf_inputs`), shift the logits (:func:`_clf_shift`) and
        normalise them and apply the rule (:func:`_clf_decide`).
        """
        if obs.shape[0] < self.BATCH:
            _clf_step(obs, prev, start, new, p_out, *self._args)
            return
        self.batch_inputs(obs, prev, start, new)
        self.batch_products()
        self.batch_softmax()
        self.batch_rule(prev, start, new, p_out)

    # the batched path's stages, in order (:meth:`step`; apart so that a profile can time
    # each, ``benchmarks/fdi_speed.py --profile``)
    def batch_inputs(self, obs: np.ndarray, prev: np.ndarray, start: np.ndarray,
                     new: np.ndarray) -> None:
        """Features, history, normalisation and lag windows of every env (:func:`_clf_inputs`)."""
        n = obs.shape[0]
        if not self._batch or self._batch[0].shape[0] != n:
            self._batch = self._batch_buffers(n)
        _clf_inputs(obs, prev, start, new, self._layout[0], self._layout[1], self.mean,
                    self.std, self.kc, self.hist, self.nstate, self.nref, self.buf, self.kpos,
                    self.fresh, self.lags,
                    self._batch[0])

    def batch_products(self) -> None:
        """The network's three layers on the lag windows (torch's ``addmm``, ReLU in place)."""
        _, _, _, _, t_win, t_h1, t_h2, t_z = self._batch
        w1, b1, w2, b2, w3, b3 = self._torch  # no autograd: none of them requires grad
        torch.addmm(b1, t_win, w1, out=t_h1).relu_()
        torch.addmm(b2, t_h1, w2, out=t_h2).relu_()
        torch.addmm(b3, t_h2, w3, out=t_z)

    def batch_softmax(self) -> None:
        """The softmax's numerators in place on the logits (:func:`_clf_shift`, ``np.exp``)."""
        z = self._batch[3]
        _clf_shift(z, _S, self.codes.shape[0])
        np.exp(z, out=z)

    def batch_rule(self, prev: np.ndarray, start: np.ndarray, new: np.ndarray,
                   p_out: np.ndarray) -> None:
        """Probabilities, decision rule and isolation of every env (:func:`_clf_decide`)."""
        _clf_decide(self._batch[3], prev, start, new, self._layout[1], self._layout[2],
                    self.thr, self.persistence, self.rule_p, p_out, self.codes)
