"""Score a learned detector beside the voting FDI on the same episodes.

``python -m training.fdi evaluate --model PATH|shipped --data DIR --split test
[--episodes N] --json PATH [--plots DIR] [--fault-free-hours H] [--fault-free-ood-hours H]``

**Offline** (the dataset's ``--split``, default test, first ``--episodes``):
the methods read the same stored readings. The voting FDI
(:class:`baselines.fdi.FaultTolerantGap`, its calibrated thresholds) is run
afresh over the stored readings and applied voltages, batched over episodes;
``cusum-ftc``'s CUSUM tests (:mod:`baselines.fdi.cusum`, shipped val-tuned
parameters) likewise over the readings, driving the FDI's isolation; the learned
detector over the stored FDI signals, with its decision rule (tuned on val) and
rule 0 (invalid readings) for all. Scored with
:mod:`maglev_gym.evaluation.detection` (per episode; first and final
diagnosis; false alarms per hour of fault-free time with the 95 % upper
bound) and, per step, the ROC curve / AUC of each method's detection score
(learned: the largest per-sensor fault probability; voting: the largest
residual over its threshold, ``max(|s_me|/h_me, |s_mc|/h_mc, |s_ec|/h_ec,
|s_u|/h_u)``), sensor confusion matrices of the first diagnosis, and the
learned type confusion.

**Fault-free operation in the loop** (``--fault-free-hours H``): fault-free
episodes of the split's track and plant distribution (coil resistance,
payload, sensor-noise draws as the dataset's) flown by ``clf-ftc``, ``cusum-ftc`` and
``paper-ftc``; every alarm there is a false isolation. Reported as events,
hours and the 95 % upper bound per method. ``--fault-free-ood-hours H`` flies the
``ood`` split's fault-free scenarios likewise (its tracks, noise levels and coil
resistance), the generalisation check of the same count; ``--ood-factor-hours H``
each of those three factors alone on test-like episodes (which one causes what).

JSON: ``{"split", "episodes", "methods": {"voting": {...}, "cusum": {...},
"<model>": {...}},
"roc": {...}, "fault_free_loop": {...}, "fault_free_loop_ood": {...},
"fault_free_ood_factors": {factor: {...}}}``, each method with the
:func:`~maglev_gym.evaluation.detection.summarise_detection` keys
(``correct_diagnosis_rate``, ``detection_rate``, ``false_alarms_per_hour``,
``detection_delay_median``, ``detection_delay_p90``, ... and ``by_fault``).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from maglev_gym.evaluation.detection import (
    episode_detection,
    poisson_upper,
    roc_auc,
    summarise_detection,
)
from maglev_gym.io import write_json
from maglev_gym.scenarios.sampler import OOD, OOD_FACTORS, ScenarioSampler
from maglev_gym.scenarios.scenario import EPISODE_DURATION
from maglev_gym.sensors import SensorSpec
from training.fdi.dataset import SplitArrays, load_arrays
from training.fdi.decision import isolation_trace
from training.fdi.episodes import DataError, EpisodeConfig, episode_spec
from training.fdi.features import SENSORS, invalid_readings
from training.fdi.inference import SHIPPED, load_detector, predict_episodes
from training.fdi.models import ModelError

__all__ = ["voting_traces", "cusum_traces", "learned_traces", "score", "fault_free_loop",
           "fault_free_episodes", "OOD_FACTOR_RUNS",
           "evaluate", "main"]

_RANGES = (SensorSpec().gap_range, SensorSpec().flux_range, SensorSpec().current_range)


def voting_traces(arrays: SplitArrays, dt: float = 1e-3) -> list[dict[str, np.ndarray]]:
    """The voting FDI run over every episode's stored readings (batched over episodes).

    Returns:
        Per episode ``{"isolated" (T, S) bool, "score" (T,)}``.
    """
    from baselines.fdi import STATE_FIELDS, FaultTolerantGap

    fdi = FaultTolerantGap(dt=dt)
    th = fdi.thresholds
    E = arrays.n_episodes
    obs, u, lens = arrays.padded()
    T = obs.shape[0]
    st = fdi.initial_state(E)
    out = np.empty((E, 2))
    mask = np.zeros((T, E, len(SENSORS)), dtype=bool)
    score = np.zeros((T, E))
    idx = {n: STATE_FIELDS.index(n) for n in ("s_me", "s_mc", "s_ec", "s_u")}
    for k in range(T):
        fdi.step_into(np.ascontiguousarray(obs[k]), np.ascontiguousarray(u[k]), st, out)
        mask[k] = fdi.isolated_mask(st)
        score[k] = np.max(np.stack([np.abs(st[:, idx["s_me"]]) / th.h_me,
                                    np.abs(st[:, idx["s_mc"]]) / th.h_mc,
                                    np.abs(st[:, idx["s_ec"]]) / th.h_ec,
                                    np.abs(st[:, idx["s_u"]]) / th.h_u]), axis=0)
    return [{"isolated": mask[: lens[e], e], "score": score[: lens[e], e]} for e in range(E)]


def cusum_traces(arrays: SplitArrays, params: Any = None, dt: float = 1e-3
                 ) -> list[dict[str, np.ndarray]]:
    """``cusum-ftc``'s detector (:mod:`baselines.fdi.cusum`, the shipped val-tuned
    parameters or ``params``) run over every episode's stored readings, batched:
    ``{"isolated" (T, S) bool, "score" (T,)}`` (score: the largest alarm-test statistic
    over its threshold)."""
    from baselines.fdi.cusum import CusumParams, load_cusum_params, replay

    p = params if isinstance(params, CusumParams) else load_cusum_params(params)
    obs, u, lens = arrays.padded()
    r = replay(obs, u, p, dt)
    return [{"isolated": r["isolated"][: lens[e], e], "score": r["score"][: lens[e], e]}
            for e in range(arrays.n_episodes)]


def learned_traces(bundle: Any, arrays: SplitArrays) -> list[dict[str, np.ndarray]]:
    """The learned detector over every episode: ``{"isolated", "types", "score", "probs"}``."""
    out = []
    for e, p in enumerate(predict_episodes(bundle, arrays)):
        sl = arrays.episode(e)
        iso, ty = isolation_trace(p, bundle.rule, invalid_readings(arrays.readings[sl], _RANGES),
                                  bundle.class_codes)
        out.append({"isolated": iso, "types": ty, "score": (1.0 - p[..., 0]).max(axis=1),
                    "probs": p})
    return out


def _confusion(arrays: SplitArrays, traces: list[dict[str, np.ndarray]]) -> dict[str, Any]:
    """First-diagnosis sensor confusion (rows: true first sensor, cols: isolated set)."""
    conf: dict[str, dict[str, int]] = {}
    tconf: dict[str, dict[str, int]] = {}
    from maglev_gym.faults import fault_type_name

    for e, tr in enumerate(traces):
        lab = arrays.labels[arrays.episode(e)]
        fa = lab > 0
        anyf = fa.any(axis=1)
        if not anyf.any():
            continue
        k_on = int(np.argmax(anyf))
        s_true = SENSORS[int(np.argmax(fa[k_on]))]
        iso = tr["isolated"]
        hit = np.flatnonzero(iso[k_on:].any(axis=1))
        if iso[:k_on].any():
            col = "false alarm before onset"
        elif not hit.size:
            col = "none"
        else:
            k = k_on + int(hit[0])
            col = "+".join(s for s, b in zip(SENSORS, iso[k], strict=True) if b)
            if "types" in tr:
                j = int(np.argmax(iso[k]))
                row_t = fault_type_name(int(lab[k, j])) if lab[k, j] > 0 else "healthy"
                col_t = fault_type_name(int(tr["types"][k, j])) if tr["types"][k, j] > 0 \
                    else "unknown"
                tconf.setdefault(row_t, {}).setdefault(col_t, 0)
                tconf[row_t][col_t] += 1
        conf.setdefault(s_true, {}).setdefault(col, 0)
        conf[s_true][col] += 1
    return {"sensor_first": conf, "type_first": tconf}


def score(arrays: SplitArrays, traces: list[dict[str, np.ndarray]], dt: float = 1e-3,
          max_roc: int = 2_000_000) -> dict[str, Any]:
    """:func:`summarise_detection` of one method's traces, with ROC/AUC and confusions."""
    rows = []
    pos, neg = [], []
    for e, tr in enumerate(traces):
        lab = arrays.labels[arrays.episode(e)]
        t = np.arange(lab.shape[0]) * dt
        rows.append(episode_detection(t, lab > 0, lab, tr["isolated"], tr.get("types"),
                                      SENSORS))
        f = (lab > 0).any(axis=1)
        pos.append(tr["score"][f])
        neg.append(tr["score"][~f])
    out = summarise_detection(rows)
    p, n = np.concatenate(pos), np.concatenate(neg)
    rng = np.random.default_rng(0)
    if p.size + n.size > max_roc:  # a fixed subsample keeps the ranks cheap
        p = rng.choice(p, min(p.size, max_roc // 2), replace=False)
        n = rng.choice(n, min(n.size, max_roc // 2), replace=False)
    out["roc"] = roc_auc(p, n)
    out["confusion"] = _confusion(arrays, traces)
    return out


OOD_FACTOR_RUNS: tuple[str, ...] = ("none", *OOD_FACTORS)
"""The ``ood`` split's fault-free factors (:data:`~maglev_gym.scenarios.sampler.OOD_FACTORS`)
flown one at a time (:func:`fault_free_episodes`' ``only``), after ``"none"``: the
``test`` split's draws as they are, the reference."""


def fault_free_episodes(split: str, hours: float, seed: int = 0, only: str | None = None
                        ) -> tuple[list[Any], list[int]]:
    """The fault-free episodes :func:`fault_free_loop` flies: ``(scenarios, env seeds)``,
    enough of them for ``hours`` of episode time (their own durations).

    ``only`` (``split="ood"``): one of :data:`OOD_FACTOR_RUNS`, that field of each ``ood``
    draw put into the ``test`` split's fault-free draw of the same index (the rest as
    there): which off-distribution factor causes what the ``ood`` run shows.
    """
    if split == OOD:
        # the generalisation split's fault-free draws: its tracks (faster, rougher), sensor
        # noise (2.5-4x) and coil resistance (R_factor 1.4-1.5); sampler seed seed + 1, not
        # the leaderboard's fixed ood list (seed 0)
        n = max(1, int(np.ceil(hours * 3600.0 / EPISODE_DURATION)))
        scenarios = ScenarioSampler(OOD, seed=seed + 1, fault_prob=0.0,
                                    duration=EPISODE_DURATION).samples(n)
        if only is not None:
            if only not in OOD_FACTOR_RUNS:
                raise DataError(f"only = {only!r}; allowed: {sorted(OOD_FACTOR_RUNS)} or None")
            base = ScenarioSampler("test", seed=seed + 1, fault_prob=0.0,
                                   duration=EPISODE_DURATION).samples(n)
            scenarios = base if only == "none" else [
                dataclasses.replace(b, **{only: getattr(o, only)})
                for b, o in zip(base, scenarios, strict=True)]
        return scenarios, [500_000 + i for i in range(n)]
    if only is not None:
        raise DataError(f"only = {only!r} applies to split 'ood', not {split!r}")
    cfg = EpisodeConfig(seed=seed, fault_prob=0.0)
    n = max(1, int(np.ceil(hours * 3600.0 / cfg.duration[split])))
    specs = [episode_spec(split, 500_000 + i, cfg) for i in range(n)]
    return [s.scenario for s in specs], [s.env_seed for s in specs]


def fault_free_loop(model_path: str | Path, hours: float, split: str = "test",
                    chunk: int = 256, seed: int = 0, only: str | None = None
                    ) -> dict[str, Any]:
    """False isolations of ``clf-ftc``, ``cusum-ftc`` and ``paper-ftc`` in fault-free closed
    loop.

    Episodes: the dataset's episode draws of ``split`` with ``fault_prob = 0``
    (track, plant and sensor-noise randomisation), dataset seed ``seed``, env seeds
    from episode index 500 000 on (not in any generated dataset); for ``split="ood"``
    the ``ood`` split's fault-free scenarios
    (:class:`~maglev_gym.scenarios.ScenarioSampler`, sampler seed ``seed + 1``: its
    faster, rougher tracks, 2.5-4x sensor noise and hotter coil), env seeds likewise;
    ``only``: one of those factors alone (:func:`fault_free_episodes`).
    """
    from baselines.fdi import paper_ftc
    from maglev_gym.evaluation.rollout import rollout_stream
    from training.fdi.policy import ClassifierFTC

    scenarios, seeds = fault_free_episodes(split, hours, seed, only)
    n = len(seeds)
    res: dict[str, Any] = {}
    from baselines.fdi.cusum import CusumFTC

    for name, make in (("paper-ftc", lambda: paper_ftc()),
                       ("cusum-ftc", lambda: CusumFTC()),
                       ("clf-ftc", lambda: ClassifierFTC(model_path))):
        events = lost = 0
        secs = 0.0
        t0 = time.perf_counter()
        for a in range(0, n, chunk):
            sums, _ = rollout_stream(make(), scenarios[a:a + chunk], seeds[a:a + chunk])
            for s in sums:
                events += int(s.metrics["false_alarms"])
                lost += int(not s.metrics["survived"])
                secs += float(s.metrics["duration"])
        h = secs / 3600.0
        res[name] = {"episodes": n, "hours": h, "false_isolations": events,
                     "per_hour": events / h, "per_hour_upper95": poisson_upper(events, h),
                     "lost": lost, "wall_s": time.perf_counter() - t0}
    return res


def evaluate(model: str | Path, data: str | Path, split: str = "test",
             episodes: int | None = None, fault_free_hours: float = 0.0,
             plots: str | Path | None = None, fault_free_ood_hours: float = 0.0,
             ood_factor_hours: float = 0.0) -> dict[str, Any]:
    """The comparison (module docstring); returns the JSON dict."""
    model_path = SHIPPED if str(model) == "shipped" else Path(model)
    bundle = load_detector(model_path)
    arrays = load_arrays(data, split, episodes)
    t0 = time.perf_counter()
    vt = voting_traces(arrays)
    t1 = time.perf_counter()
    lt = learned_traces(bundle, arrays)
    t2 = time.perf_counter()
    ct = cusum_traces(arrays)
    t3 = time.perf_counter()
    name = f"{bundle.kind}:{model_path.name}"
    res = {"split": split, "episodes": arrays.n_episodes, "model": str(model_path),
           "rule": bundle.rule.to_dict(),
           "methods": {"voting": score(arrays, vt), "cusum": score(arrays, ct),
                       name: score(arrays, lt)},
           "wall_s": {"voting": t1 - t0, "learned": t2 - t1, "cusum": t3 - t2}}
    if fault_free_hours > 0:
        res["fault_free_loop"] = fault_free_loop(model_path, fault_free_hours, split)
    if fault_free_ood_hours > 0:
        res["fault_free_loop_ood"] = fault_free_loop(model_path, fault_free_ood_hours, OOD)
    if ood_factor_hours > 0:
        res["fault_free_ood_factors"] = {
            f: fault_free_loop(model_path, ood_factor_hours, OOD, only=f)
            for f in OOD_FACTOR_RUNS}
    if plots is not None:
        from training.fdi.plots import write_plots

        res["plots"] = write_plots(plots, arrays, vt, lt, res, name)
    return res


def main(argv: Sequence[str] | None = None) -> int:
    """Command line (module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m training.fdi evaluate",
                                 description="Learned detector beside the voting FDI.")
    ap.add_argument("--model", default="shipped", help="model folder or 'shipped'")
    ap.add_argument("--data", default="results/fdi-data", help="dataset folder")
    ap.add_argument("--split", default="test", choices=("train", "val", "test"))
    ap.add_argument("--episodes", type=int, default=None, help="first N episodes (all)")
    ap.add_argument("--fault-free-hours", type=float, default=0.0,
                    help="also fly this many fault-free hours in the loop")
    ap.add_argument("--fault-free-ood-hours", type=float, default=0.0,
                    help="also fly this many fault-free hours of the ood split in the loop")
    ap.add_argument("--ood-factor-hours", type=float, default=0.0,
                    help="also fly each ood fault-free factor (noise, coil, track) alone on "
                         "test-like episodes for this many hours")
    ap.add_argument("--json", required=True, help="output JSON")
    ap.add_argument("--plots", default=None, help="folder for the PNG plots")
    a = ap.parse_args(argv)
    for flag, v in (("--fault-free-hours", a.fault_free_hours),
                    ("--fault-free-ood-hours", a.fault_free_ood_hours),
                    ("--ood-factor-hours", a.ood_factor_hours)):
        if not (np.isfinite(v) and 0.0 <= v <= 1000.0):
            print(f"error: {flag} = {v} must be in [0, 1000]", file=sys.stderr)
            return 2
    if a.episodes is not None and a.episodes < 1:
        print(f"error: --episodes = {a.episodes} must be >= 1", file=sys.stderr)
        return 2
    try:
        res = evaluate(a.model, a.data, a.split, a.episodes, a.fault_free_hours, a.plots,
                       a.fault_free_ood_hours, a.ood_factor_hours)
    except (DataError, ModelError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    write_json(res, a.json)
    for m, r in res["methods"].items():
        print(f"{m:>16}: correct diagnosis {r['correct_diagnosis_rate']:.3f} (final "
              f"{r['correct_diagnosis_rate_final']:.3f}), detection {r['detection_rate']:.3f}, "
              f"false alarms {r['false_alarm_events']} in {r['fault_free_hours']:.2f} h, "
              f"delay median {r['detection_delay_median'] * 1e3:.1f} ms p90 "
              f"{r['detection_delay_p90'] * 1e3:.1f} ms, AUC {r['roc']['auc']:.3f}")
    runs = [(res.get("fault_free_loop", {}), a.split), (res.get("fault_free_loop_ood", {}), OOD)]
    runs += [(r, f"test draws, {OOD} factor: {OOD_FACTORS.get(f, f)}")
             for f, r in res.get("fault_free_ood_factors", {}).items()]
    for run, where in runs:
        for m, r in run.items():
            print(f"{m:>16} in the loop, fault-free {where}: {r['false_isolations']} false "
                  "isolations "
                  f"in {r['hours']:.2f} h (95 % upper bound {r['per_hour_upper95']:.3f}/h), "
                  f"{r['lost']} lost")
    return 0
