"""Train one learned residual classifier: ``python -m training.fdi train --data DIR --out DIR``.

cleanrl-style: every option is a field of :class:`Args` (with its docstring),
seeded explicitly (torch and numpy from one :class:`numpy.random.SeedSequence`),
the arguments and package versions saved beside the results. Logs go to
TensorBoard (``OUT/tb``) and ``OUT/progress.csv``; a checkpoint
(``OUT/checkpoint.pt``: weights, optimiser, epoch, best val loss, RNG states;
tensors and plain containers only, loaded with ``weights_only=True``) is
written atomically after every epoch, and ``--resume`` continues from it.
Training stops early when the val loss has not improved for ``patience``
epochs; the best epoch's weights are kept. Then the decision rule is tuned on
the val split (:func:`training.fdi.decision.tune_rule`) and the model folder
written (:mod:`training.fdi.inference`).

The normalisation is fitted on the training split only; the test split is not
read here at all.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from maglev_gym.io import atomic_path, read_json_object, write_json
from maglev_gym.provenance import package_versions
from training.fdi.data import PACKAGES
from training.fdi.dataset import LagWindows, Normaliser, SequenceCrops, SplitArrays, load_arrays
from training.fdi.decision import tune_rule
from training.fdi.episodes import DataError
from training.fdi.features import N_CLASSES, invalid_readings
from training.fdi.inference import predict_episodes, save_detector
from training.fdi.models import MODEL_KINDS, ModelError, build_model
from training.fields import field_docs

__all__ = ["Args", "train", "detector_episodes", "main"]


@dataclass
class Args:
    """Arguments of one training run (each a ``--flag`` of the command line)."""

    data: str = "results/fdi-data"
    """Dataset folder (``python -m training.fdi generate``)."""
    out: str = "results/fdi-model"
    """Output folder: model, config, logs, checkpoint."""
    model: str = "gru"
    """Family: ``mlp`` (lag-window MLP), ``tcn`` (causal CNN) or ``gru`` (streaming GRU)."""
    hidden: int = 128
    """Hidden width (MLP, GRU) or channels (TCN)."""
    lags: str = "0,1,2,4,8,16,32,64,128,256"
    """MLP: the lags [samples] of its input window, comma-separated (0 first)."""
    seed: int = 0
    """Seed of torch and numpy (one SeedSequence)."""
    epochs: int = 30
    """Maximum epochs."""
    patience: int = 4
    """Early stopping: epochs without a better val loss."""
    lr: float = 3e-3
    """Adam learning rate."""
    batch_size: int = 32
    """Crops per batch (GRU, TCN) or samples / 128 per batch (MLP)."""
    crop: int = 1024
    """Crop length [samples] of the sequence models."""
    burn_in: int = 128
    """Loss-masked samples at the start of a mid-episode crop."""
    mlp_rows_per_epoch: int = 400_000
    """Training samples per MLP epoch (drawn without replacement)."""
    crops_per_epoch: int = 1024
    """Training crops per GRU/TCN epoch (drawn without replacement)."""
    fault_weight: float = 3.0
    """Loss weight of faulty targets against healthy ones."""
    early_weight: float = 10.0
    """Extra loss weight (MLP) of a sensor's first ``early_window`` faulty samples
    (the samples on which the detection delay is decided)."""
    early_window: int = 50
    """Samples after each onset weighted by ``early_weight``."""
    max_train_episodes: int | None = None
    """Use only the first N training episodes (quick runs)."""
    max_minutes: float = 15.0
    """Wall-clock budget of the epochs [min]; training stops after the epoch that passes it."""
    threads: int = 2
    """torch CPU threads."""
    resume: bool = False
    """Continue from ``OUT/checkpoint.pt``."""
    progress: bool = True
    """Show a progress bar."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form notes saved in the config."""


def _lags(a: Args) -> tuple[int, ...]:
    try:
        lags = tuple(int(v) for v in str(a.lags).split(","))
    except ValueError:
        lags = ()
    if not lags or lags[0] != 0 or any(v < 0 or v > 4096 for v in lags) \
            or len(set(lags)) != len(lags):
        raise ModelError(f"lags = {a.lags!r} must be distinct comma-separated integers in "
                         "[0, 4096], the first 0")
    return lags


def _hp(a: Args) -> dict[str, Any]:
    if a.model == "mlp":
        return {"hidden": a.hidden, "lags": _lags(a)}
    if a.model == "tcn":
        return {"channels": a.hidden}
    return {"hidden": a.hidden}


def _check(a: Args) -> None:
    if a.model not in MODEL_KINDS:
        raise ModelError(f"model = {a.model!r}; allowed: {tuple(MODEL_KINDS)}")
    for name, lo in (("hidden", 1), ("epochs", 1), ("batch_size", 1), ("crop", 16),
                     ("patience", 1), ("threads", 1)):
        v = getattr(a, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ModelError(f"{name} = {v!r} must be an integer >= {lo}")
    if not (a.lr > 0 and math.isfinite(a.lr)):
        raise ModelError(f"lr = {a.lr!r} must be a finite number > 0")
    _lags(a)
    if not 0 <= a.burn_in < a.crop:
        raise ModelError(f"burn_in = {a.burn_in!r} must be in [0, crop = {a.crop})")


def early_weights(labels: np.ndarray, starts: np.ndarray, window: int, weight: float
                  ) -> np.ndarray:
    """``(N, S)`` float32: ``weight`` on each sensor's first ``window`` faulty samples of
    every fault window (label rising from 0), else 1."""
    w = np.ones(labels.shape, dtype=np.float32)
    faulty = labels > 0
    rise = faulty.copy()
    rise[1:] &= ~faulty[:-1]
    rise[starts[:-1]] = faulty[starts[:-1]]
    for r, s in zip(*np.nonzero(rise), strict=True):
        e = int(starts[np.searchsorted(starts, r, side="right")])
        seg = slice(r, min(r + window, e))
        w[seg, s] = np.where(faulty[seg, s], weight, 1.0)
    return w


def _loss(logits: torch.Tensor, y: torch.Tensor, mask: torch.Tensor | None,
          fault_weight: float, extra: torch.Tensor | None = None) -> torch.Tensor:
    ce = F.cross_entropy(logits.reshape(-1, N_CLASSES), y.reshape(-1), reduction="none")
    ce = ce.reshape(y.shape)
    w = torch.where(y > 0, fault_weight, 1.0)
    if extra is not None:
        w = w * extra
    if mask is not None:
        w = w * mask[..., None]
    return (ce * w).sum() / w.sum().clamp_min(1.0)


def _save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    buf = io.BytesIO()
    torch.save(state, buf)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.getvalue())


def detector_episodes(model: Any, arrays: SplitArrays, norm: Normaliser | None = None
                      ) -> list[dict[str, Any]]:
    """The detector's (a model with ``norm``, or a loaded
    :class:`~training.fdi.inference.DetectorBundle`) per-episode probabilities on
    ``arrays``, with the labels and invalid readings
    :func:`~training.fdi.decision.tune_rule` scores them by."""
    probs = predict_episodes(model, arrays, norm)
    out = []
    from maglev_gym.sensors import SensorSpec

    spec = SensorSpec()
    ranges = (spec.gap_range, spec.flux_range, spec.current_range)
    for e, p in enumerate(probs):
        sl = arrays.episode(e)
        lab = arrays.labels[sl]
        out.append({"t": np.arange(lab.shape[0]) * 1e-3, "probs": p, "labels": lab,
                    "fault_active": lab > 0, "invalid": invalid_readings(arrays.readings[sl],
                                                                         ranges)})
    return out


def train(a: Args) -> dict[str, Any]:
    """Run :class:`Args` ``a``; returns the written config (module docstring).

    Raises:
        ModelError, DataError: bad arguments, data, or a resume that does not match.
    """
    _check(a)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    args_path = out / "args.json"
    saved = {k: v for k, v in dataclasses.asdict(a).items() if k not in ("resume", "progress")}
    if a.resume:
        if not (out / "checkpoint.pt").is_file():
            raise ModelError(f"--resume: no checkpoint in {out}")
        old = read_json_object(args_path, "training arguments", ModelError)
        if old != saved:
            diff = {k: (old.get(k), v) for k, v in saved.items() if old.get(k) != v}
            raise ModelError(f"--resume with other arguments than {args_path}: {diff}")
    else:
        write_json(saved, args_path)
    torch.set_num_threads(a.threads)
    ss = np.random.SeedSequence(a.seed)
    epoch_seeds = ss.spawn(a.epochs)  # one generator per epoch: a resumed run draws the same
    torch.manual_seed(int(ss.generate_state(1)[0]))
    t_load = time.perf_counter()
    tr = load_arrays(a.data, "train", a.max_train_episodes)
    va = load_arrays(a.data, "val")
    norm = Normaliser.fit(tr)
    load_s = time.perf_counter() - t_load
    model = build_model(a.model, **_hp(a))
    opt = torch.optim.Adam(model.parameters(), lr=a.lr)
    start_epoch, best, best_state, bad_epochs, elapsed = 0, math.inf, None, 0, 0.0
    if a.resume:
        ck = torch.load(out / "checkpoint.pt", map_location="cpu", weights_only=True)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optim"])
        start_epoch, best, bad_epochs = int(ck["epoch"]), float(ck["best"]), int(ck["bad"])
        best_state, elapsed = ck["best_model"], float(ck["elapsed"])
        torch.set_rng_state(ck["torch_rng"])
    from torch.utils.tensorboard import SummaryWriter

    tb = SummaryWriter(str(out / "tb"))
    csv_path = out / "progress.csv"
    new_csv = not csv_path.exists() or not a.resume
    csv_f = open(csv_path, "w" if new_csv else "a", newline="")
    wr = csv.writer(csv_f)
    if new_csv:
        wr.writerow(["epoch", "train_loss", "val_loss", "wall_s"])
    tr_w = early_weights(tr.labels, tr.starts, a.early_window, a.early_weight)
    if a.model == "mlp":
        tr_ds = LagWindows(tr, norm, model.lags)
        va_ds = LagWindows(va, norm, model.lags)
        va_rows = np.random.default_rng(1).choice(len(va_ds), min(len(va_ds), 100_000), False)
    else:
        tr_ds = SequenceCrops(tr, norm, a.crop, a.burn_in)
        va_ds = SequenceCrops(va, norm, a.crop, a.burn_in)
    try:
        from tqdm.auto import tqdm
    except ImportError:  # pragma: no cover
        tqdm = None
    t0 = time.perf_counter() - elapsed
    epoch = start_epoch
    for epoch in range(start_epoch, a.epochs):
        model.train()
        losses = []
        np_rng = np.random.default_rng(epoch_seeds[epoch])
        if a.model == "mlp":
            rows = np_rng.permutation(len(tr_ds))[: a.mlp_rows_per_epoch]
            bs = a.batch_size * 128
            batches = [rows[i:i + bs] for i in range(0, len(rows), bs)]
        else:
            order = np_rng.permutation(len(tr_ds))[: a.crops_per_epoch]
            batches = [order[i:i + a.batch_size] for i in range(0, len(order), a.batch_size)]
        it = tqdm(batches, desc=f"epoch {epoch}", disable=not a.progress, leave=False) \
            if tqdm else batches
        for b in it:
            if a.model == "mlp":
                x, y = tr_ds.gather(b)
                logits = model(torch.from_numpy(x))
                loss = _loss(logits, torch.from_numpy(y), None, a.fault_weight,
                             torch.from_numpy(tr_w[b]))
            else:
                xs, ys, ms = zip(*(tr_ds[int(i)] for i in b), strict=True)
                logits = model(torch.from_numpy(np.stack(xs)))
                loss = _loss(logits, torch.from_numpy(np.stack(ys)),
                             torch.from_numpy(np.stack(ms)), a.fault_weight)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            losses.append(float(loss.detach()))
        model.eval()
        with torch.inference_mode():
            if a.model == "mlp":
                x, y = va_ds.gather(va_rows)
                vl = float(_loss(model(torch.from_numpy(x)), torch.from_numpy(y), None,
                                 a.fault_weight))
            else:
                vls = []
                for i in range(0, len(va_ds), 64):
                    xs, ys, ms = zip(*(va_ds[j] for j in range(i, min(i + 64, len(va_ds)))),
                                     strict=True)
                    vls.append(float(_loss(model(torch.from_numpy(np.stack(xs))),
                                           torch.from_numpy(np.stack(ys)),
                                           torch.from_numpy(np.stack(ms)), a.fault_weight)))
                vl = float(np.mean(vls))
        tl = float(np.mean(losses))
        wall = time.perf_counter() - t0
        tb.add_scalar("loss/train", tl, epoch)
        tb.add_scalar("loss/val", vl, epoch)
        wr.writerow([epoch, tl, vl, round(wall, 2)])
        csv_f.flush()
        if a.progress:
            print(f"epoch {epoch}: train {tl:.4f} val {vl:.4f} ({wall:.0f} s)", file=sys.stderr)
        if vl < best - 1e-5:
            best, bad_epochs = vl, 0
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        else:
            bad_epochs += 1
        _save_checkpoint(out / "checkpoint.pt", {
            "model": model.state_dict(), "optim": opt.state_dict(), "epoch": epoch + 1,
            "best": best, "bad": bad_epochs, "best_model": best_state, "elapsed": wall,
            "torch_rng": torch.get_rng_state()})
        if bad_epochs >= a.patience or wall > 60.0 * a.max_minutes:
            break
    csv_f.close()
    tb.close()
    train_s = time.perf_counter() - t0
    model.load_state_dict(best_state)
    t_tune = time.perf_counter()
    rule, tune_report = tune_rule(detector_episodes(model, va, norm))
    tune_s = time.perf_counter() - t_tune
    extra = {"args": saved, "versions": package_versions(PACKAGES), "best_val_loss": best,
             "epochs_run": epoch + 1, "train_wall_s": train_s, "load_wall_s": load_s,
             "tune_wall_s": tune_s, "tuning": tune_report,
             "dataset_manifest": _manifest_hash(a.data)}
    save_detector(out, model, a.model, _hp(a), norm, rule, extra)
    return read_json_object(out / "config.json", "config", ModelError)


def _manifest_hash(root: str) -> str | None:
    p = Path(root) / "manifest.json"
    if not p.is_file():
        return None
    return read_json_object(p, "manifest", DataError).get("content_hash")


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m training.fdi train",
                                 description="Train a learned residual fault classifier.")
    docs = field_docs(Args)
    for f in dataclasses.fields(Args):
        if f.name == "extra":
            continue
        flag = "--" + f.name.replace("_", "-")
        default = f.default
        if f.type in ("bool", bool):
            ap.add_argument(flag, action=argparse.BooleanOptionalAction, default=default,
                            help=docs.get(f.name, ""))
        else:
            typ = {"int": int, "float": float, "str": str}.get(str(f.type).split(" ")[0], None)
            if f.name == "max_train_episodes":
                typ = int
            ap.add_argument(flag, type=typ or str, default=default, help=docs.get(f.name, ""))
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Command line (module docstring)."""
    ns = _parser().parse_args(argv)
    a = Args(**vars(ns))
    try:
        cfg = train(a)
    except (ModelError, DataError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    v = cfg["tuning"]["val"]
    print(f"wrote {a.out}: {cfg['kind']}, {cfg['epochs_run']} epochs in "
          f"{cfg['train_wall_s']:.0f} s; rule {cfg['rule']}; val: correct diagnosis "
          f"{v['correct_diagnosis_rate']:.3f}, detection {v['detection_rate']:.3f}, "
          f"median delay {v['detection_delay_median']:.4f} s, false alarms "
          f"{v['false_alarm_events']} in {v['fault_free_hours']:.2f} h")
    return 0
