"""The detector's noise scaling: its reference levels fitted on train, their quantile chosen on val.

``python -m training.fdi tune-noise --model DIR --data DIR[,DIR...]
[--quantiles 0.5,0.75,0.9,0.99,1] [--episodes 300]``

A detector trained on the sensor noise of its data (each sensor's noise 0.5-2x
nominal) sees, under more noise, features it never saw, and isolates healthy
sensors. The noise scaling (:func:`training.fdi.features.noise_row`) calibrates
each episode at its start: over the first :data:`~training.fdi.features.NOISE_WINDOW_MS`
it estimates the noise level of each per-step feature (the mean square of its first
differences, winsorised) and keeps it. Where that level is above a **reference
level**, every later value of the feature is divided by the square root of their
ratio before the history and the network: the features come back to the
reference's noise, their fault signatures shrunk by the same factor. The level is
not updated after the window, so a fault that comes later, however noisy, is never
scaled away (a fault inside the window is, in part: the scaling assumes a healthy
start, as a calibration at lift-off does).

**Fitting** (:func:`fit_noise_reference`): the reference of each feature is a
quantile of its calibrated level over the **train** split's episodes whose window is
fault-free; never val, test or ood (:class:`~training.fdi.episodes.DataError`,
:class:`~maglev_gym.scenarios.HeldOutSplitError`).

**Choosing the quantile** (:func:`tune_noise`, on **val** only): a lower quantile
normalises more noise away but changes more of the training distribution's own
samples (every sample above the quantile is scaled down to it; the weights were
fitted on unscaled features). For each candidate quantile (and no scaling) the
step scores the detector offline on the dataset's stored val episodes (the offline
tuning's criterion: no false alarm) and flies ``clf-ftc`` and ``clf-i-ftc`` over
the first ``episodes`` fixed scenarios of the val split, as ``tune-loop`` does
(:mod:`training.fdi.loop_tune`). It keeps the **lowest** quantile that raises no
false alarm offline or in the loop and survives no less than the unscaled detector
(the mean of the two loops); none: no scaling. The model folder's ``config.json``
gets ``noise_reference`` (features, levels, quantile, what it was fitted on) and
the report (``noise_tuning``), written atomically.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from maglev_gym.errors import MaglevGymError
from maglev_gym.io import write_json
from maglev_gym.scenarios import check_training_split
from training.fdi.dataset import SplitArrays, load_arrays
from training.fdi.decision import score_rule
from training.fdi.episodes import DataError
from training.fdi.features import (
    NOISE_LEVELS,
    NOISE_WINDOW_MS,
    NOISE_WINDOW_SAMPLES,
    STEP_FEATURES,
    noise_scale,
)
from training.fdi.models import ModelError

__all__ = ["QUANTILES", "fit_noise_reference", "training_levels", "tune_noise", "main"]

QUANTILES: tuple[float, ...] = (0.5, 0.75, 0.9, 0.99, 1.0)
"""Candidate quantiles of the training levels (1.0: their maximum)."""


def _check_quantile(q: Any) -> float:
    if isinstance(q, bool) or not isinstance(q, (int, float)) or not 0.0 < float(q) <= 1.0:
        raise ModelError(f"noise reference quantile = {q!r}; allowed: a number in (0, 1]")
    return float(q)


def training_levels(arrays: SplitArrays) -> np.ndarray:
    """The calibrated noise levels ``(E', len(NOISE_LEVELS))`` of the **train** split
    ``arrays``: per episode whose calibration window (:data:`NOISE_WINDOW_MS`) is
    fault-free, each feature's level over the window
    (:func:`~training.fdi.features.noise_row`), the statistic the reference is compared
    with.

    Raises:
        DataError: not the train split, or no episode with a fault-free window.
    """
    if arrays.split != "train":
        raise DataError(f"the noise reference is fitted on the training split only, not on "
                        f"{arrays.split!r}")
    n = NOISE_WINDOW_SAMPLES
    ends = arrays.starts[:-1] + n
    ok = np.array([int(arrays.starts[e + 1]) > int(ends[e])
                   and bool((arrays.labels[int(arrays.starts[e]):int(ends[e]) + 1] == 0).all())
                   for e in range(arrays.n_episodes)], dtype=bool)
    if not ok.any():
        raise DataError("no training episode with a fault-free calibration window "
                        f"({NOISE_WINDOW_MS} ms) to fit the noise reference on")
    _, levels = noise_scale(arrays.features[:, : len(STEP_FEATURES)], arrays.starts[:-1],
                            None, levels=True)
    return levels[ends[ok]]


def fit_noise_reference(arrays: SplitArrays, quantile: float) -> np.ndarray:
    """Reference levels ``(len(NOISE_LEVELS),)``: per feature the ``quantile`` of
    :func:`training_levels` (module docstring).

    Raises:
        DataError: not the train split; ModelError: a quantile outside (0, 1].
    """
    q = _check_quantile(quantile)
    return np.quantile(training_levels(arrays), q, axis=0)


def reference_config(levels: np.ndarray, quantile: float | None, data: str) -> dict[str, Any]:
    """``config["noise_reference"]`` of a detector folder."""
    return {"features": list(NOISE_LEVELS), "levels": [float(v) for v in levels],
            "quantile": quantile,
            "fitted_on": f"{data} (train split, episodes with a fault-free calibration window)"}


def tune_noise(model: str | Path, data: str | Path, quantiles: Sequence[float] = QUANTILES,
               episodes: int = 300, split: str = "val", progress: bool = True,
               max_data_episodes: int | None = None) -> dict[str, Any]:
    """Fit the candidates on train, choose on val, write the folder's config (module docstring).

    Args:
        model: The detector folder (its ``config.json`` is rewritten).
        data: Dataset folder(s): the reference is fitted on their train split, candidates
            gated offline on their val split.
        quantiles: Candidate quantiles in (0, 1].
        episodes: Val scenarios flown per candidate and loop.
        split: Must be ``"val"``.
        progress: Print a line per candidate.
        max_data_episodes: Stored episodes per dataset folder and split (``None``: all).

    Raises:
        HeldOutSplitError: ``split`` is ``ood``; ModelError: ``split`` is not ``val``, bad
            ``episodes`` or quantiles; DataError: no training data to fit on.
    """
    check_training_split(split, "the noise reference's selection (tune-noise)")
    if split != "val":
        raise ModelError(f"split = {split!r}: the noise reference is chosen on 'val' only")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or not 1 <= episodes <= 5000:
        raise ModelError(f"episodes = {episodes!r} must be an integer in [1, 5000]")
    qs = sorted({_check_quantile(q) for q in quantiles})
    if not qs:
        raise ModelError("quantiles: at least one candidate quantile in (0, 1]")
    from training.fdi.inference import load_detector
    from training.fdi.loop_tune import fly_loops
    from training.fdi.train import detector_episodes

    path = Path(model)
    bundle = load_detector(path)
    levels = training_levels(load_arrays(data, "train", max_data_episodes))
    val = load_arrays(data, split, max_data_episodes)
    cands: dict[float | None, np.ndarray | None] = {None: None}
    cands.update({q: np.quantile(levels, q, axis=0) for q in qs})
    rows: list[dict[str, Any]] = []
    for i, (q, ref) in enumerate(cands.items()):
        t0 = time.perf_counter()
        bundle.noise_ref = ref
        off = score_rule(detector_episodes(bundle, val), bundle.rule)
        row: dict[str, Any] = {
            "quantile": q, "offline_false_alarm_events": off["false_alarm_events"],
            "offline_correct_diagnosis_rate": off["correct_diagnosis_rate"],
            "offline_episodes": val.n_episodes, **fly_loops(bundle, split, episodes)}
        row["wall_s"] = round(time.perf_counter() - t0, 1)
        rows.append(row)
        if progress:
            print(f"[{i + 1}/{len(cands)}] {row}", file=sys.stderr)
    base = rows[0]
    ok = [r for r in rows[1:] if r["offline_false_alarm_events"] == 0
          and not (r["false_alarms"] or 0) > 0 and r["survived"] >= base["survived"]]
    best = min(ok, key=lambda r: r["quantile"]) if ok else base
    cfg_path = path / "config.json"
    cfg = json.loads(cfg_path.read_text())
    if best["quantile"] is None:
        cfg.pop("noise_reference", None)
    else:
        ref = cands[best["quantile"]]
        assert ref is not None
        cfg["noise_reference"] = reference_config(ref, best["quantile"], str(data))
    cfg["noise_tuning"] = {"split": split, "episodes": episodes, "data": str(data),
                           "candidates": rows, "chosen": best["quantile"]}
    write_json(cfg, cfg_path)
    return cfg["noise_tuning"]


def main(argv: Sequence[str] | None = None) -> int:
    """Command line (module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m training.fdi tune-noise",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True, help="detector folder (rewritten in place)")
    ap.add_argument("--data", required=True,
                    help="dataset folder(s), comma-separated: the reference is fitted on "
                         "their train split, each candidate gated offline on their val split")
    ap.add_argument("--quantiles", default=",".join(str(q) for q in QUANTILES),
                    help="candidate quantiles of the training levels, comma-separated, in (0, 1]")
    ap.add_argument("--episodes", type=int, default=300, help="val episodes per candidate")
    ap.add_argument("--split", default="val", help="the split flown (val only)")
    ap.add_argument("--no-progress", action="store_true", help="no per-candidate lines")
    a = ap.parse_args(argv)
    try:
        qs = [float(q) for q in a.quantiles.split(",") if q.strip()]
    except ValueError:
        print(f"error: --quantiles {a.quantiles!r}: comma-separated numbers in (0, 1]",
              file=sys.stderr)
        return 2
    try:
        rep = tune_noise(a.model, a.data, qs, a.episodes, a.split, progress=not a.no_progress)
    except MaglevGymError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    best = next(r for r in rep["candidates"] if r["quantile"] == rep["chosen"])
    print(f"{a.model}: noise reference quantile {rep['chosen']}; val in the loop: survived "
          f"{best['survived']:.3f}, false alarms {best['false_alarms']}, over "
          f"{best['episodes']} episodes")
    return 0
