"""Tune ``cusum-ftc``'s CUSUM (:mod:`baselines.fdi.cusum`) on the validation split only.

``python -m training.fdi tune-cusum --data DIR [--split val] [--episodes N] --out JSON``

1. The FDI (``external_isolation=True``: nothing isolated but by rule 0) is replayed
   over the split's stored readings and voltages, batched
   (:func:`baselines.fdi.cusum.replay`), keeping its residual traces.
2. **Spread** ``sigma``: each residual's RMS over the fault-free samples (no sensor's
   fault active) after the FDI's start-up window (:attr:`FaultTolerantGap.R_LEARN`,
   where the circuit residuals are held at zero).
3. **Grid**: drift ``nu`` (one for all residuals) x the gap tests' threshold
   ``h_gap`` (``s_me`` and ``s_mc``) x the circuit test's ``h_u``; the thresholds as
   factors of the largest statistic each test reaches over the fault-free samples
   before any fault's onset (the smallest threshold with no alarm there). Every point
   is scored with :mod:`maglev_gym.evaluation.detection` on the first isolation of
   each episode (:func:`~baselines.fdi.cusum.cusum_replay`, equal to the loop's step
   up to it; rule 0 as in the loop).
4. **Choice**, the learned detector's criterion (:func:`training.fdi.decision.tune_rule`):
   among the points with no false alarm on the fault-free time, the one with the most
   faulty episodes detected with a correct first diagnosis, then the lowest median
   delay; its thresholds are raised by the guard factor ``--margin`` (default 1.2, as
   ``tune_rule`` moves its threshold by a margin) and checked with the full step
   (:func:`~baselines.fdi.cusum.replay`, every isolation): the first candidate in that
   order with no false alarm there is kept.

Only ``val`` is read: ``--split test`` or ``ood`` is refused with
:class:`~maglev_gym.scenarios.HeldOutSplitError`. The file written holds the parameters
and their provenance (command, dataset, its manifest hash, seeds, versions, the
grid's figures and the val figures of the choice).
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.fdi.cusum import (
    RESIDUALS,
    CusumError,
    CusumParams,
    cusum_replay,
    replay,
    statistic_max,
)
from maglev_gym.evaluation.detection import episode_detection, summarise_detection
from maglev_gym.scenarios import HeldOutSplitError, check_training_split
from training.fdi.dataset import SplitArrays, load_arrays
from training.fdi.episodes import DataError
from training.fdi.features import SENSORS

__all__ = ["TUNING_SPLIT", "check_tuning_split", "tune_cusum", "main"]

TUNING_SPLIT = "val"
"""The only split the CUSUM's tuning reads."""

NU_GRID: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0)
FACTOR_GRID: tuple[float, ...] = (1.0, 1.5, 2.0, 3.0, 5.0, 8.0)
_I = {n: k for k, n in enumerate(RESIDUALS)}


def check_tuning_split(split: Any) -> str:
    """``split`` if it is the validation split.

    Raises:
        HeldOutSplitError: ``ood`` (:func:`~maglev_gym.scenarios.check_training_split`'s
            error) or any other split (test: held out for the figures).
    """
    check_training_split(split, "the CUSUM's tuning (tune-cusum)")
    if split != TUNING_SPLIT:
        raise HeldOutSplitError(f"the CUSUM's tuning (tune-cusum): split {split!r}; it reads "
                                f"only {TUNING_SPLIT!r} (test and ood are held out for the "
                                "figures: python -m training.fdi evaluate --split test)")
    return split


def _truth(arrays: SplitArrays, e: int) -> tuple[np.ndarray, np.ndarray]:
    lab = arrays.labels[arrays.episode(e)]
    return lab > 0, lab


def _summary(arrays: SplitArrays, iso: list[np.ndarray], dt: float) -> dict[str, Any]:
    rows = []
    for e, m in enumerate(iso):
        fa, lab = _truth(arrays, e)
        rows.append(episode_detection(np.arange(len(lab)) * dt, fa, lab, m, None, SENSORS))
    return summarise_detection(rows)


def _first_traces(step: np.ndarray, bits: np.ndarray, rule0: list[tuple[int, int]],
                  lens: np.ndarray) -> list[np.ndarray]:
    """Latched isolated sets from each episode's first isolation (the CUSUM's or rule 0's,
    whichever comes first; after rule 0 the CUSUM isolates nothing)."""
    out = []
    for e, n in enumerate(lens):
        m = np.zeros((int(n), len(SENSORS)), dtype=bool)
        k0, b0 = rule0[e]
        k, b = int(step[e]), int(bits[e])
        if k0 >= 0 and (k < 0 or k0 <= k):
            k, b = k0, b0
        if 0 <= k < n:
            m[k:] = (b >> np.arange(len(SENSORS))) & 1 == 1
        out.append(m)
    return out


def _key(s: dict[str, Any]) -> tuple[float, float]:
    cd, dr = s["correct_diagnosis_rate"], s["detection_rate"]
    right = cd * dr if cd == cd and dr == dr else 0.0
    d = s["detection_delay_median"]
    return (-round(right, 3), d if d == d else math.inf)


def tune_cusum(data: str | Path, split: str = TUNING_SPLIT, episodes: int | None = None,
               margin: float = 1.2, tau_ref: float = 1.0, dt: float = 1e-3,
               progress: bool = True
               ) -> tuple[CusumParams, dict[str, Any]]:
    """The tuning (module docstring); returns the parameters and the report.

    Raises:
        HeldOutSplitError: ``split`` is not ``val``.
        CusumError: ``margin`` below 1.
        DataError: missing dataset or split.
    """
    check_tuning_split(split)
    if not (isinstance(margin, (int, float)) and math.isfinite(margin) and margin >= 1.0):
        raise CusumError(f"margin = {margin!r} must be a finite number >= 1 (a factor on "
                         "the thresholds)")
    from baselines.fdi import FaultTolerantGap

    arrays = load_arrays(data, split, episodes)
    obs, u, lens = arrays.padded()
    t0 = time.perf_counter()
    base = replay(obs, u, None, dt, residuals=True)
    res = base["residuals"]
    T, E = obs.shape[:2]
    valid = np.arange(T)[:, None] < lens[None, :]
    pre = np.zeros((T, E), dtype=bool)  # before any fault's onset
    rule0: list[tuple[int, int]] = []
    for e in range(E):
        fa, _ = _truth(arrays, e)
        n = int(lens[e])
        k_on = int(np.argmax(fa.any(axis=1))) if fa.any() else n
        pre[:k_on, e] = True
        grow = np.flatnonzero(base["isolated"][:n, e].any(axis=1))
        rule0.append((int(grow[0]), int(base["isolated"][grow[0], e] @ (1 << np.arange(3))))
                     if grow.size else (-1, 0))
    learn = int(round(FaultTolerantGap.R_LEARN / dt))
    settled = (np.arange(T) >= learn)[:, None] & valid & pre
    sigma = np.sqrt(np.mean(res[settled] ** 2, axis=0))
    if not np.all(sigma > 0):
        raise DataError(f"{data}/{split}: a residual with no fault-free spread ({sigma})")
    grid = []
    n_pts = len(NU_GRID) * len(FACTOR_GRID) ** 2
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_pts, desc="tune-cusum grid", unit="point")
    pre_mask = pre & valid
    for nu in NU_GRID:
        # the largest statistic of each alarm test over the pre-onset fault-free samples
        # (thresholds nothing would cross), from the CUSUM with no threshold
        g = statistic_max(res, pre_mask, _params(sigma, nu, math.inf, math.inf, tau_ref), dt)
        h0_gap = max(g[_I["s_me"]], g[_I["s_mc"]], 1e-3)
        h0_u = max(g[_I["s_u"]], 1e-3)
        for fg in FACTOR_GRID:
            for fu in FACTOR_GRID:
                p = _params(sigma, nu, h0_gap * fg, h0_u * fu, tau_ref)
                step, bits = cusum_replay(res, p)
                s = _summary(arrays, _first_traces(step, bits, rule0, lens), dt)
                grid.append({"nu": nu, "h_gap": h0_gap * fg, "h_u": h0_u * fu,
                             "factor_gap": fg, "factor_u": fu,
                             "false_alarm_events": s["false_alarm_events"],
                             "detection_rate": s["detection_rate"],
                             "correct_diagnosis_rate": s["correct_diagnosis_rate"],
                             "detection_delay_median": s["detection_delay_median"]})
                if bar is not None:
                    bar.update()
    if bar is not None:
        bar.close()
    ok = [g for g in grid if g["false_alarm_events"] == 0]
    ranked = sorted(ok, key=_key) or sorted(grid, key=lambda g: g["false_alarm_events"])
    chosen = final = None
    checked = []
    for cand in ranked[:20]:
        p = _params(sigma, cand["nu"], cand["h_gap"] * margin, cand["h_u"] * margin, tau_ref)
        full = replay(obs, u, p, dt)
        s = _summary(arrays, [full["isolated"][: lens[e], e] for e in range(E)], dt)
        checked.append({**{k: cand[k] for k in ("nu", "h_gap", "h_u")},
                        "false_alarm_events_full_step": s["false_alarm_events"]})
        if s["false_alarm_events"] == 0:
            chosen, final = (cand, p), s
            break
    if chosen is None:
        raise CusumError(f"{data}/{split}: no grid point without false alarms under the "
                         "full step (checked " + str(checked) + ")")
    cand, p = chosen
    report = {
        "split": split, "episodes": E, "sigma_window_start_s": learn * dt,
        "grid": grid, "chosen_grid_point": cand, "guard_factor": margin,
        "full_step_checks": checked, "tune_wall_s": time.perf_counter() - t0,
        "val": {k: final[k] for k in ("false_alarm_events", "fault_free_hours",
                                      "detection_rate", "correct_diagnosis_rate",
                                      "correct_diagnosis_rate_final",
                                      "detection_delay_median", "detection_delay_p90")},
    }
    return p, report


def _params(sigma: np.ndarray, nu: float, h_gap: float, h_u: float, tau_ref: float,
            provenance: dict[str, Any] | None = None) -> CusumParams:
    # s_ub, s_ui: the circuit test's threshold (ambiguity check, reference freeze)
    h = [h_gap, h_gap, h_u, h_u, h_u]
    if math.isinf(h_gap):  # the no-threshold CUSUM of the threshold scale (h checked > 0)
        return CusumParams(tuple(float(s) for s in sigma), (float(nu),) * len(RESIDUALS),
                           (1e300,) * len(RESIDUALS), tau_ref, provenance or {})
    return CusumParams(tuple(float(s) for s in sigma), (float(nu),) * len(RESIDUALS),
                       tuple(h), tau_ref, provenance or {})


def main(argv: Sequence[str] | None = None) -> int:
    """Command line (module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m training.fdi tune-cusum",
                                 description="Tune cusum-ftc's CUSUM on the validation split.",
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--data", default="results/fdi-data", help="dataset folder")
    ap.add_argument("--split", default=TUNING_SPLIT, help="must be 'val' (test/ood refused)")
    ap.add_argument("--episodes", type=int, default=None, help="first N episodes (all)")
    ap.add_argument("--margin", type=float, default=1.2,
                    help="guard factor on the chosen thresholds (>= 1)")
    ap.add_argument("--out", required=True, help="parameter file (JSON) to write")
    ap.add_argument("--report", default=None, help="also write the tuning report (JSON)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    a = ap.parse_args(argv)
    if a.episodes is not None and a.episodes < 1:
        print(f"error: --episodes = {a.episodes} must be >= 1", file=sys.stderr)
        return 2
    try:
        p, rep = tune_cusum(a.data, a.split, a.episodes, a.margin, progress=not a.no_progress)
    except (HeldOutSplitError, CusumError, DataError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    import json

    from maglev_gym.io import write_json
    from maglev_gym.provenance import package_versions

    manifest = Path(a.data) / "manifest.json"
    content_hash = None
    if manifest.is_file():
        content_hash = json.loads(manifest.read_text()).get("content_hash")
    dcfg = Path(a.data) / "config.json"
    seed = json.loads(dcfg.read_text()).get("episode", {}).get("seed") if dcfg.is_file() \
        else None
    prov = {"produced_by": "python -m training.fdi tune-cusum (validation split only)",
            "command": "python -m training.fdi tune-cusum "
                       + " ".join(shlex.quote(x) for x in (argv if argv is not None
                                                           else sys.argv[1:])),
            "dataset": str(a.data), "dataset_content_hash": content_hash,
            "dataset_seed": seed, "split": a.split, "episodes": rep["episodes"],
            "versions": package_versions(), "chosen_grid_point": rep["chosen_grid_point"],
            "guard_factor": rep["guard_factor"], "val": rep["val"]}
    p = CusumParams(p.sigma, p.nu, p.h, p.tau_ref, prov)
    p.save(a.out)
    if a.report:
        write_json(rep, a.report)
    v = rep["val"]
    print(f"wrote {a.out}: nu {p.nu[0]:g}, h_gap {p.h[0]:.1f}, h_u {p.h[2]:.1f} [sigma]; val: "
          f"{v['false_alarm_events']} false alarms in {v['fault_free_hours']:.3f} h, "
          f"detection {v['detection_rate']:.3f}, correct first diagnosis "
          f"{v['correct_diagnosis_rate']:.3f}, delay median "
          f"{v['detection_delay_median'] * 1e3:.1f} ms")
    return 0
