"""A trained detector on disk: saving, safe loading, batch and streaming inference.

A model folder holds ``model.pt`` (the ``state_dict``: tensors only, loaded
with ``torch.load(..., weights_only=True)``, so a file from elsewhere cannot
run code), ``config.json`` (family and hyperparameters, the training split's
normalisation, the decision rule tuned on val, the feature names, the sensors and
the output classes of each sensor's head by name, the training arguments, package
versions) and ``card.md`` / ``card.json`` (the model card).

:func:`predict_episodes` gives the class probabilities of whole episodes at
once (the offline evaluation); :class:`StreamingDetector` steps a batch of
envs one sample at a time with per-env state (the loop).
"""

from __future__ import annotations

import io
import json
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch

from maglev_gym.faults import FAULT_TYPE_IDS
from maglev_gym.io import atomic_path, write_json
from training.fdi.dataset import LagWindows, Normaliser, SplitArrays
from training.fdi.decision import DecisionRule
from training.fdi.features import CLASSES, FEATURES, NOISE_LEVELS, SENSORS, History, noise_reference
from training.fdi.models import MLPDetector, ModelError, build_model

__all__ = ["SHIPPED", "DetectorBundle", "class_codes", "load_detector", "save_detector",
           "predict_episodes", "StreamingDetector"]

SHIPPED = Path(__file__).resolve().parent / "shipped"
"""The shipped model's folder."""


class DetectorBundle:
    """A model with its normaliser, decision rule and configuration.

    Attributes:
        classes: Names of the model's output classes per sensor (``"healthy"`` first).
        class_codes: The env's fault type code of each output class
            (:data:`maglev_gym.faults.FAULT_TYPE_IDS`, 0 healthy), mapped by name.
    """

    def __init__(self, model: torch.nn.Module, kind: str, hp: dict[str, Any],
                 norm: Normaliser, rule: DecisionRule, config: dict[str, Any],
                 classes: tuple[str, ...] = CLASSES) -> None:
        self.model, self.kind, self.hp = model.eval(), kind, hp
        self.norm, self.rule, self.config = norm, rule, config
        self.card: dict[str, Any] | None = None  # the model card, when loaded from a folder
        self.classes = tuple(classes)
        self.class_codes = class_codes(self.classes)
        self.noise_ref = bundle_noise_reference(config)


def bundle_noise_reference(config: dict[str, Any]) -> np.ndarray | None:
    """The noise scaling's reference levels of a detector's configuration
    (``config["noise_reference"]``: ``{"features": NOISE_LEVELS, "levels": [...]}``), or
    ``None`` where it has none (:func:`~training.fdi.features.noise_row`).

    Raises:
        ModelError: other features, or levels that are not finite and positive.
    """
    nr = config.get("noise_reference")
    if nr is None:
        return None
    if not isinstance(nr, dict) or list(nr.get("features") or []) != list(NOISE_LEVELS):
        got = nr.get("features") if isinstance(nr, dict) else nr
        raise ModelError(f"noise reference for features {got}; this version scales "
                         f"{list(NOISE_LEVELS)}")
    try:
        return noise_reference(nr.get("levels"))
    except (TypeError, ValueError) as exc:
        raise ModelError(f"bad noise reference: {exc}") from exc


def class_codes(classes: tuple[str, ...] | list[str], where: str = "detector") -> np.ndarray:
    """The env's fault type code of each named class (``"healthy"`` first, code 0).

    Raises:
        ModelError: the first class is not ``"healthy"``, a name repeats, or a fault
            type the env does not know.
    """
    names = list(classes)
    if not names or names[0] != "healthy" or len(set(names)) != len(names):
        raise ModelError(f"{where}: classes {names} must start with 'healthy' and not repeat")
    unknown = [c for c in names[1:] if c not in FAULT_TYPE_IDS or c == "none"]
    if unknown:
        raise ModelError(f"{where}: trained on fault types {unknown} that this version does "
                         f"not know; known: {sorted(set(FAULT_TYPE_IDS) - {'none'})}")
    return np.array([0] + [FAULT_TYPE_IDS[c] for c in names[1:]], dtype=np.int64)


def save_detector(out: str | Path, model: torch.nn.Module, kind: str, hp: dict[str, Any],
                  norm: Normaliser, rule: DecisionRule, extra: dict[str, Any]) -> Path:
    """Write ``model.pt`` and ``config.json`` into ``out`` (atomically)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    torch.save(model.state_dict(), buf)
    with atomic_path(out / "model.pt") as tmp:
        tmp.write_bytes(buf.getvalue())
    write_json({"kind": kind, "hyperparameters": hp, "normaliser": norm.to_dict(),
                "rule": rule.to_dict(), "features": list(FEATURES), "sensors": list(SENSORS),
                "classes": list(CLASSES), **extra},
               out / "config.json")
    return out


def load_detector(path: str | Path = SHIPPED) -> DetectorBundle:
    """Load a model folder (module docstring); weights only, no unpickling.

    Raises:
        ModelError: missing files, other features or sensors, classes the env does
            not know, or weights that do not fit.
    """
    path = Path(path)
    cfg_path, w_path = path / "config.json", path / "model.pt"
    if not cfg_path.is_file() or not w_path.is_file():
        raise ModelError(f"{path} is not a detector folder (needs config.json and model.pt)")
    cfg = json.loads(cfg_path.read_text())
    if cfg.get("features") != list(FEATURES):
        got = list(cfg.get("features") or [])
        i = next((i for i, (a, b) in enumerate(zip(got, FEATURES, strict=False)) if a != b),
                 min(len(got), len(FEATURES)))
        raise ModelError(f"{path}: trained on {len(got)} features, this version computes "
                         f"{len(FEATURES)} (they differ from column {i} on: "
                         f"{got[i] if i < len(got) else 'none'!r} against "
                         f"{FEATURES[i] if i < len(FEATURES) else 'none'!r}); retrain it "
                         "with python -m training.fdi train")
    if cfg.get("sensors") != list(SENSORS):
        raise ModelError(f"{path}: trained for sensors {cfg.get('sensors')}, this version "
                         f"diagnoses {list(SENSORS)}")
    if not isinstance(cfg.get("classes"), list):
        raise ModelError(f"{path}: config.json names no output classes ('classes')")
    classes = tuple(cfg["classes"])
    class_codes(classes, str(path))
    hp = dict(cfg["hyperparameters"])
    for k, v in hp.items():
        if isinstance(v, list):
            hp[k] = tuple(v)
    model = build_model(cfg["kind"], **hp, n_classes=len(classes))
    try:
        state = torch.load(w_path, map_location="cpu", weights_only=True)
        model.load_state_dict(state)
    except (RuntimeError, ValueError, KeyError, EOFError, pickle.UnpicklingError) as exc:
        raise ModelError(f"{w_path}: weights do not load into a {cfg['kind']} model ({exc})"
                         ) from exc
    r = cfg["rule"]
    try:
        rule = DecisionRule.from_dict(r)
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"{cfg_path}: bad decision rule {r!r} ({exc})") from exc
    bundle = DetectorBundle(model, cfg["kind"], hp, Normaliser.from_dict(cfg["normaliser"]),
                            rule, cfg, classes)
    card = path / "card.json"
    bundle.card = json.loads(card.read_text()) if card.is_file() else None
    return bundle


@torch.inference_mode()
def predict_episodes(bundle_or_model: Any, arrays: SplitArrays, norm: Normaliser | None = None,
                     batch: int = 64) -> list[np.ndarray]:
    """Class probabilities ``(T_e, S, C)`` of every episode of ``arrays`` (causal)."""
    if isinstance(bundle_or_model, DetectorBundle):
        model, norm = bundle_or_model.model, bundle_or_model.norm
        arrays = arrays.with_noise_reference(bundle_or_model.noise_ref)
    else:
        model = bundle_or_model
    assert norm is not None
    model.eval()
    out: list[np.ndarray] = []
    if isinstance(model, MLPDetector):
        lw = LagWindows(arrays, norm, model.lags)
        for e in range(arrays.n_episodes):
            sl = arrays.episode(e)
            x, _ = lw.gather(np.arange(sl.start, sl.stop))
            out.append(torch.softmax(model(torch.from_numpy(x)), -1).numpy())
        return out
    x_all = norm(arrays.features)
    for a in range(0, arrays.n_episodes, batch):
        eps = range(a, min(a + batch, arrays.n_episodes))
        lens = [arrays.starts[e + 1] - arrays.starts[e] for e in eps]
        x = np.zeros((len(lens), max(lens), x_all.shape[1]), dtype=np.float32)
        for i, e in enumerate(eps):
            x[i, : lens[i]] = x_all[arrays.episode(e)]
        p = torch.softmax(model(torch.from_numpy(x)), -1).numpy()
        out += [p[i, : lens[i]] for i in range(len(lens))]
    return out


class _NumpyMLPStream:
    """The lag-window MLP step by step in numpy (float32): a ring buffer of past features
    per env and three small matrix products; torch's per-call overhead dominates such a
    tiny network at one env. Equal to :meth:`MLPDetector.stream_step` (tested)."""

    def __init__(self, model: MLPDetector) -> None:
        lin = [m for m in model.net if isinstance(m, torch.nn.Linear)]
        # torch's matmul (numpy's OpenBLAS threads and torch's OpenMP threads in one
        # process oversubscribe the cores: 8 ms instead of 0.3 ms per product measured)
        self.w = [m.weight.detach().T.contiguous() for m in lin]
        self.b = [m.bias.detach().clone() for m in lin]
        self.lags = np.asarray(model.lags, dtype=np.int64)
        self.L = int(self.lags.max()) + 1

    def stream_init(self, n: int) -> dict[str, Any]:
        nf = int(self.w[0].shape[0]) // len(self.lags)
        return {"buf": np.zeros((n, self.L, nf), dtype=np.float32), "k": 0,
                "fresh": np.ones(n, dtype=bool)}

    @torch.inference_mode()
    def stream_step(self, x: torch.Tensor, st: dict[str, Any]) -> tuple[np.ndarray, Any]:
        x = x.numpy() if isinstance(x, torch.Tensor) else x
        buf, k, fresh = st["buf"], st["k"], st["fresh"]
        if fresh.any():  # an empty buffer is filled with the first sample
            buf[fresh] = x[fresh][:, None, :]
            fresh[:] = False
        k = (k + 1) % self.L
        buf[:, k] = x
        h = torch.from_numpy(buf[:, (k - self.lags) % self.L].reshape(len(x), -1))
        h = torch.relu(torch.addmm(self.b[0], h, self.w[0]))
        h = torch.relu(torch.addmm(self.b[1], h, self.w[1]))
        logits = torch.addmm(self.b[2], h, self.w[2]).numpy().reshape(len(x), len(SENSORS), -1)
        st["k"] = k
        return logits, st


class StreamingDetector:
    """Per-sample inference for ``n`` envs with per-env model state.

    Args:
        bundle: The loaded detector.
    """

    def __init__(self, bundle: DetectorBundle) -> None:
        self.bundle = bundle
        self.model = _NumpyMLPStream(bundle.model) if isinstance(bundle.model, MLPDetector) \
            else bundle.model
        self.mean = torch.from_numpy(bundle.norm.mean)
        self.std = torch.from_numpy(bundle.norm.std)
        self.state: Any = None
        self.n = 0
        self.history = History(0, bundle.noise_ref)
        self._restart = np.ones(0, dtype=bool)

    def reset(self, n: int, rows: np.ndarray | None = None) -> None:
        """Fresh state for all ``n`` envs, or only for the env ``rows`` (bool ``(n,)``)."""
        fresh = self.model.stream_init(n)
        if rows is None or self.state is None or self.n != n:
            self.state, self.n = fresh, n
            self.history = History(n, self.bundle.noise_ref)
            self._restart = np.ones(n, dtype=bool)
            return
        self._restart[np.asarray(rows, dtype=bool)] = True
        m = torch.from_numpy(np.asarray(rows, dtype=bool))
        if isinstance(self.model, _NumpyMLPStream):
            self.state["fresh"][np.asarray(rows, dtype=bool)] = True
        elif isinstance(self.state, dict):  # TCN: zero the env's past inputs (approximate:
            # training pads the hidden layers, not the input, before an episode's start)
            self.state["buf"][m] = 0.0
        elif self.state.dim() == 3 and self.state.shape[0] == 1:  # GRU (1, n, H)
            self.state[:, m] = fresh[:, m]
        else:  # MLP buffer (n, L, F)
            self.state[m] = fresh[m]

    @torch.inference_mode()
    def step(self, step_features: np.ndarray) -> np.ndarray:
        """Probabilities ``(n, S, C)`` for the per-step features ``(n, F0)`` of this sample
        (:func:`~training.fdi.features.feature_matrix`; the history features are computed
        here, :class:`~training.fdi.features.History`)."""
        if self.state is None or len(self._restart) != len(step_features):
            self.reset(len(step_features))
        features = self.history.step(step_features, self._restart)
        self._restart[:] = False
        if isinstance(self.model, _NumpyMLPStream):
            x = (np.asarray(features, dtype=np.float32) - self.bundle.norm.mean) \
                / self.bundle.norm.std
            logits, self.state = self.model.stream_step(x, self.state)
            z = np.exp(logits - logits.max(axis=-1, keepdims=True))
            return z / z.sum(axis=-1, keepdims=True)
        x = (torch.from_numpy(np.asarray(features, dtype=np.float32)) - self.mean) / self.std
        logits, self.state = self.model.stream_step(x, self.state)
        return torch.softmax(logits, -1).numpy()


def write_card(out: str | Path, card: dict[str, Any], text: str) -> None:
    """``card.json`` and ``card.md`` in ``out`` (atomically)."""
    out = Path(out)
    write_json(card, out / "card.json")
    with atomic_path(out / "card.md") as tmp:
        tmp.write_text(text)
