"""Episode-level fault-detection figures, one definition for every detector.

The per-step counts of :mod:`maglev_gym.evaluation.classification` say how
often a detector is right; the figures FDI users quote are per **episode**
and per **event**, and they are defined here once, for the voting FDI and
the learned detectors alike.

**Input per episode** (:func:`episode_detection`): the sample times ``t``,
the env's per-sensor ``fault_active`` and ``fault_label`` ``(T, S)``, and the
detector's per-step isolated set ``isolated (T, S)`` bool (a latched detector
keeps a sensor once isolated; one that is not latched may drop it) with its
diagnosed type ``types (T, S)`` (fault type codes; -1 unknown, e.g. the
voting FDI, which isolates but does not classify).

**Per episode.** ``onset``: the first sample at which any sensor's fault is
active (``inf`` fault-free); the faulty sensors: those active at any sample.

* *false alarm*: any sensor isolated before the onset (fault-free episodes:
  anywhere). False-alarm **events** are the samples at which the isolated set
  grows while no fault is active; the fault-free time is the time before the
  onset. Rates per hour use the summed fault-free time.
* *detected*: some sensor isolated at or after the onset, with none isolated
  before it (an alarm before the onset is a false alarm, never a zero delay:
  that episode's detection is undefined, ``NaN`` delay, counted missed).
* *delay*: first isolation sample at or after the onset minus the onset [s].
* *first diagnosis*: the set isolated at that first sample. Correct (sensor)
  when it is non-empty and within the faulty sensors; correct (sensor and
  type) when, in addition, each isolated sensor's diagnosed type equals its
  true label there. *Final diagnosis*: the same for the set at the episode's
  last sample (a method that re-isolates, e.g. gap -> flux, may be right only
  at the end). Both scorings are reported for every method.

**Aggregates** (:func:`summarise_detection`), overall and per group
``"<type>-<sensor>"`` of each episode's first fault (``"double"`` entries are
also counted under their first fault): ``detection_rate`` (detected / faulty
episodes), ``correct_diagnosis_rate`` (first diagnosis correct, sensor, /
detected), ``correct_diagnosis_rate_final``, ``correct_type_rate`` (first,
sensor and type; ``NaN`` for a method that reports no type),
``false_alarms_per_hour`` with the exact Poisson 95 % upper bound
``false_alarms_per_hour_upper95``, ``detection_delay_median`` and
``detection_delay_p90`` [s] over the detected episodes. Every rate with an
empty denominator is ``NaN``, never 0.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from maglev_gym.evaluation.metrics import MetricsError
from maglev_gym.faults import fault_type_name

__all__ = ["EpisodeDetection", "episode_detection", "summarise_detection", "poisson_upper",
           "roc_auc"]


@dataclass(frozen=True)
class EpisodeDetection:
    """One episode's detection outcome (module docstring)."""

    group: str
    faulty: bool
    fault_free_time: float
    false_alarm_events: int
    detected: bool
    delay: float
    first_correct: bool
    first_type_correct: bool | None
    final_correct: bool


def episode_detection(t: np.ndarray, fault_active: np.ndarray, fault_label: np.ndarray,
                      isolated: np.ndarray, types: np.ndarray | None,
                      sensor_names: Sequence[str]) -> EpisodeDetection:
    """One episode's outcome (module docstring).

    Args:
        t: ``(T,)`` sample times [s].
        fault_active, fault_label: ``(T, S)`` ground truth.
        isolated: ``(T, S)`` bool, the detector's isolated set per sample.
        types: ``(T, S)`` diagnosed type codes (-1 unknown) or ``None`` (no types).
        sensor_names: The ``S`` sensor names.

    Raises:
        MetricsError: inconsistent shapes.
    """
    t = np.asarray(t, dtype=np.float64)
    fa = np.asarray(fault_active, dtype=bool)
    lab = np.asarray(fault_label, dtype=np.int64)
    iso = np.asarray(isolated, dtype=bool)
    if fa.shape != iso.shape or lab.shape != fa.shape or fa.shape[0] != t.size \
            or fa.shape[1] != len(sensor_names):
        raise MetricsError(f"shapes: t {t.shape}, fault_active {fa.shape}, fault_label "
                         f"{lab.shape}, isolated {iso.shape} for {len(sensor_names)} sensors")
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    any_f = fa.any(axis=1)
    faulty = bool(any_f.any())
    k_on = int(np.argmax(any_f)) if faulty else t.size
    first_sensor = int(np.argmax(fa[k_on])) if faulty else -1
    group = (f"{fault_type_name(int(lab[k_on, first_sensor]))}-{sensor_names[first_sensor]}"
             if faulty else "healthy")
    grows = np.zeros(t.size, dtype=bool)
    grows[0] = iso[0].any()
    grows[1:] = (iso[1:] & ~iso[:-1]).any(axis=1)
    fa_events = int((grows & ~any_f).sum())
    pre = iso[:k_on].any()
    detected = False
    delay = math.nan
    first_ok = final_ok = False
    type_ok: bool | None = None
    if faulty and not pre:
        hit = np.flatnonzero(iso[k_on:].any(axis=1))
        if hit.size:
            k = k_on + int(hit[0])
            detected = True
            delay = float(t[k] - t[k_on])
            truth = fa.any(axis=0)
            s = iso[k]
            first_ok = bool(s.any() and not (s & ~truth).any())
            if types is not None:
                ty = np.asarray(types, dtype=np.int64)[k]
                type_ok = bool(first_ok and (ty[s] == lab[k][s]).all())
            last = iso[-1]
            final_ok = bool(last.any() and not (last & ~truth).any())
    return EpisodeDetection(group, faulty, float(k_on * dt) if faulty else float(t.size * dt),
                            fa_events, detected, delay, first_ok, type_ok, final_ok)


def poisson_upper(k: int, exposure: float, level: float = 0.95) -> float:
    """Exact one-sided upper confidence bound of a Poisson rate: ``k`` events in ``exposure``.

    ``chi2.ppf(level, 2 (k + 1)) / (2 exposure)``; ``NaN`` for zero exposure.
    """
    from scipy.stats import chi2

    if exposure <= 0:
        return math.nan
    return float(chi2.ppf(level, 2 * (k + 1)) / (2.0 * exposure))


def _ratio(a: float, b: float) -> float:
    return a / b if b else math.nan


def _figures(rows: list[EpisodeDetection]) -> dict[str, Any]:
    faulty = [r for r in rows if r.faulty]
    det = [r for r in faulty if r.detected]
    hours = sum(r.fault_free_time for r in rows) / 3600.0
    events = sum(r.false_alarm_events for r in rows)
    delays = np.array([r.delay for r in det])
    typed = [r.first_type_correct for r in det if r.first_type_correct is not None]
    return {
        "episodes": len(rows), "faulty_episodes": len(faulty), "detected": len(det),
        "detection_rate": _ratio(len(det), len(faulty)),
        "correct_diagnosis_rate": _ratio(sum(r.first_correct for r in det), len(det)),
        "correct_diagnosis_rate_final": _ratio(sum(r.final_correct for r in det), len(det)),
        "correct_type_rate": _ratio(sum(typed), len(typed)) if typed else math.nan,
        "false_alarm_events": events, "fault_free_hours": hours,
        "false_alarm_episodes": sum(r.false_alarm_events > 0 for r in rows),
        "false_alarms_per_hour": _ratio(events, hours),
        "false_alarms_per_hour_upper95": poisson_upper(events, hours),
        "detection_delay_median": float(np.median(delays)) if delays.size else math.nan,
        "detection_delay_p90": float(np.percentile(delays, 90)) if delays.size else math.nan,
        "delays": delays.tolist(),
    }


def summarise_detection(rows: Iterable[EpisodeDetection]) -> dict[str, Any]:
    """Overall figures and ``by_fault["<type>-<sensor>"]`` (module docstring)."""
    rows = list(rows)
    groups: dict[str, list[EpisodeDetection]] = defaultdict(list)
    for r in rows:
        if r.faulty:
            groups[r.group].append(r)
    out = _figures(rows)
    out["by_fault"] = {g: _figures(v) for g, v in sorted(groups.items())}
    return out


def roc_auc(scores_pos: np.ndarray, scores_neg: np.ndarray, n_points: int = 101
            ) -> dict[str, Any]:
    """ROC curve and AUC of a detection score (higher = more faulty).

    AUC is the Mann-Whitney statistic (ties count half); the curve is sampled at
    ``n_points`` thresholds (quantiles of all scores).

    Returns:
        ``{"auc", "fpr", "tpr"}`` (``auc`` NaN when a class is empty).
    """
    from scipy.stats import rankdata

    pos = np.asarray(scores_pos, dtype=np.float64).ravel()
    neg = np.asarray(scores_neg, dtype=np.float64).ravel()
    if not pos.size or not neg.size:
        return {"auc": math.nan, "fpr": [], "tpr": []}
    ranks = rankdata(np.concatenate([pos, neg]))
    auc = (ranks[: pos.size].sum() - pos.size * (pos.size + 1) / 2) / (pos.size * neg.size)
    th = np.unique(np.quantile(np.concatenate([pos, neg]), np.linspace(0, 1, n_points)))
    fpr = [float((neg >= v).mean()) for v in th[::-1]]
    tpr = [float((pos >= v).mean()) for v in th[::-1]]
    return {"auc": float(auc), "fpr": [0.0, *fpr, 1.0], "tpr": [0.0, *tpr, 1.0]}
