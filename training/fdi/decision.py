"""From per-step class probabilities to alarms and isolation: the decision rule.

Per sensor, the fault probability is ``p = 1 - P(healthy)``. A sensor is
**isolated** (latched until the episode's end, like the voting FDI's) once
``p > threshold`` for ``persistence`` consecutive samples, or at once when
``p > fast_threshold`` (a fast path for confident decisions: abrupt flux
faults lose the loop within tens of milliseconds); its diagnosed type is the
most probable fault class at that sample. Third, an **evidence** path for
slow faults whose probability rises but stays noisy: a one-sided CUSUM of the
fault logit, ``g <- max(0, g + logit(p) - evidence_offset)`` (``g = 0`` at the
episode's start; ``logit(p) = log p - log(1 - p)``, ``p`` clipped to
``[1e-9, 1 - 1e-9]``), isolates once ``g > evidence_threshold`` (``inf``: off).
With ``second_isolation`` false,
the first isolation is final: once the detector has isolated a sensor it isolates no
other (sensors firing at the same sample are isolated together), so the published
reconfiguration for one isolated sensor stays in place; true (the default), a sensor
firing later is added to the set (two isolated sensors raise the fail-safe flag).
An invalid reading (not
finite or outside its range) isolates its sensor at once, as the FDI's rule 0
does for every method, and the detector isolates nothing after that sample
(its inputs then hold an invalid reading).

:func:`tune_rule` picks ``(threshold, persistence)`` on the **validation
split** for the stated false-alarm target: among the grid points with no
false alarm on the validation episodes' fault-free time, the one with the
largest share of faulty episodes detected with a correct first diagnosis,
then the lowest median delay, and then
moves the threshold ``margin`` further (in logit units) towards 1 as a guard
against the val set's finite fault-free time; then, with those fixed, the
evidence path's ``(evidence_offset, evidence_threshold)`` the same way (ties
broken by the 90th-percentile delay, which the slow faults decide), its offset
moved by the same margin. The test split is never
looked at.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numba import njit

from maglev_gym.evaluation.detection import episode_detection, summarise_detection
from training.fdi.features import SENSORS
from training.fdi.models import ModelError

__all__ = ["DecisionRule", "fault_logit", "isolation_trace", "score_rule", "tune_rule"]


@dataclass(frozen=True)
class DecisionRule:
    """Threshold on ``1 - P(healthy)`` and the run length that confirms it (module docstring)."""

    threshold: float = 0.9
    persistence: int = 3
    fast_threshold: float = 1.0
    evidence_offset: float = 0.0
    evidence_threshold: float = math.inf
    second_isolation: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.second_isolation, bool):
            raise ModelError(f"second_isolation = {self.second_isolation!r} must be a bool")
        if not (isinstance(self.evidence_offset, float) and
                math.isfinite(self.evidence_offset) and -20.0 <= self.evidence_offset <= 20.0):
            raise ModelError(f"evidence_offset = {self.evidence_offset!r} must be a float in "
                             "[-20, 20] (logit units)")
        if not (isinstance(self.evidence_threshold, float) and self.evidence_threshold > 0):
            raise ModelError(f"evidence_threshold = {self.evidence_threshold!r} must be a "
                             "float > 0 (inf: no evidence path)")
        if not (isinstance(self.threshold, float) and 0.0 < self.threshold < 1.0):
            raise ModelError(f"threshold = {self.threshold!r} must be a float in (0, 1)")
        if not (isinstance(self.fast_threshold, float) and
                self.threshold <= self.fast_threshold <= 1.0):
            raise ModelError(f"fast_threshold = {self.fast_threshold!r} must be a float in "
                             f"[threshold = {self.threshold}, 1] (1: no fast path)")
        if isinstance(self.persistence, bool) or not isinstance(self.persistence, int) \
                or not 1 <= self.persistence <= 1000:
            raise ModelError(f"persistence = {self.persistence!r} must be an integer in "
                             "[1, 1000]")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON; an ``inf`` evidence threshold is written as ``None``)."""
        d = asdict(self)
        if not math.isfinite(d["evidence_threshold"]):
            d["evidence_threshold"] = None
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DecisionRule:
        """Inverse of :meth:`to_dict` (the evidence path optional: off; a second isolation
        optional: allowed)."""
        et = d.get("evidence_threshold")
        return cls(float(d["threshold"]), int(d["persistence"]),
                   float(d.get("fast_threshold", 1.0)), float(d.get("evidence_offset", 0.0)),
                   math.inf if et is None else float(et),
                   d.get("second_isolation", True))


def fault_logit(p: Any) -> Any:
    """``log p - log(1 - p)`` with ``p`` clipped to ``[1e-9, 1 - 1e-9]`` (float64)."""
    q = np.clip(np.asarray(p, dtype=np.float64), 1e-9, 1.0 - 1e-9)
    return np.log(q) - np.log1p(-q)


@njit(cache=True)
def _evidence(lg, offset, out):  # pragma: no cover - numba
    """CUSUM ``g_k = max(0, g_{k-1} + lg_k - offset)`` along axis 0 of ``lg (T, S)``."""
    for s in range(lg.shape[1]):
        g = 0.0
        for k in range(lg.shape[0]):
            g = max(0.0, g + lg[k, s] - offset)
            out[k, s] = g


def isolation_trace(probs: np.ndarray, rule: DecisionRule, invalid: np.ndarray | None = None,
                    class_codes: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The latched isolated set and diagnosed types of one episode.

    Args:
        probs: ``(T, S, C)`` class probabilities (class 0 healthy).
        rule: The decision rule.
        invalid: ``(T, S)`` bool invalid readings (isolate at once), or ``None``.
        class_codes: The env's fault type code of each class (a loaded detector's
            ``class_codes``); ``None``: class ``c`` is code ``c``.

    Returns:
        ``isolated (T, S)`` bool and ``types (T, S)`` int (0 where not isolated).
    """
    T, S, _ = probs.shape
    pf = 1.0 - probs[..., 0]
    over = pf > rule.threshold
    # run length of consecutive samples above threshold, per sensor
    run = np.zeros((T, S), dtype=np.int64)
    if T:
        idx = np.arange(T)[:, None]
        last_below = np.where(~over, idx, -1)
        last_below = np.maximum.accumulate(last_below, axis=0)
        run = idx - last_below
    fire = (run >= rule.persistence) | (pf > rule.fast_threshold)
    if math.isfinite(rule.evidence_threshold):
        g = np.empty(pf.shape)
        _evidence(np.ascontiguousarray(fault_logit(pf)), rule.evidence_offset, g)
        fire |= g > rule.evidence_threshold
    if not rule.second_isolation:
        k_first = np.flatnonzero(fire.any(axis=1))
        if k_first.size:  # the first isolation is final
            fire[k_first[0] + 1:] = False
    if invalid is not None:
        inv = np.asarray(invalid, dtype=bool)
        # after an invalid reading the detector isolates nothing more (clf-ftc's rule)
        k_inv = np.flatnonzero(inv.any(axis=1))
        if k_inv.size:
            fire[k_inv[0] + 1:] = False
        fire = fire | inv
    iso = np.logical_or.accumulate(fire, axis=0)
    types = np.zeros((T, S), dtype=np.int64)
    best = probs[..., 1:].argmax(axis=-1) + 1
    if class_codes is not None:
        best = np.asarray(class_codes)[best]
    for s in range(S):
        hit = np.flatnonzero(fire[:, s])
        if hit.size:
            types[hit[0]:, s] = best[hit[0], s]
    return iso, types


def score_rule(episodes: Sequence[dict[str, Any]], rule: DecisionRule) -> dict[str, Any]:
    """``rule`` applied to stored episodes (as :func:`tune_rule` takes them), scored by
    :func:`~maglev_gym.evaluation.detection.summarise_detection`."""
    rows = []
    for ep in episodes:
        iso, ty = isolation_trace(ep["probs"], rule, ep.get("invalid"))
        rows.append(episode_detection(ep["t"], ep["fault_active"], ep["labels"], iso, ty,
                                      SENSORS))
    return summarise_detection(rows)


def tune_rule(episodes: Sequence[dict[str, Any]],
              thresholds: Sequence[float] = (0.5, 0.7, 0.8, 0.9, 0.95, 0.98, 0.99, 0.995,
                                             0.998, 0.999),
              persistences: Sequence[int] = (2, 4, 8, 12),
              fast: Sequence[float] = (1.0, 0.99999, 0.999999), margin: float = 0.5,
              evidence_offsets: Sequence[float] = (-1.0, 0.0, 1.0, 2.0),
              evidence_thresholds: Sequence[float] = (math.inf, 20.0, 50.0, 100.0, 200.0)
              ) -> tuple[DecisionRule, dict[str, Any]]:
    """Tune the rule on validation episodes (module docstring).

    Args:
        episodes: Dicts with ``t (T,)``, ``probs (T, S, C)``, ``fault_active (T, S)``,
            ``labels (T, S)`` and optionally ``invalid (T, S)``: the **validation** split.
        thresholds, persistences, fast: The grid (``fast``: fast-path thresholds, 1 = none).
        margin: Logit units added to the chosen thresholds (and evidence offset).
        evidence_offsets, evidence_thresholds: The evidence path's grid, tuned after
            the rest with it fixed (``inf``: no evidence path).

    Returns:
        The rule and a report (the grid's figures, the choice).
    """
    grid = []
    for p, th, fa in itertools.product(persistences, thresholds, fast):
        if fa < th:
            continue
        s = score_rule(episodes, DecisionRule(float(th), int(p), float(fa)))
        grid.append({"threshold": th, "persistence": p, "fast_threshold": fa,
                     "false_alarm_events": s["false_alarm_events"],
                     "correct_diagnosis_rate": s["correct_diagnosis_rate"],
                     "detection_rate": s["detection_rate"],
                     "detection_delay_median": s["detection_delay_median"]})
    ok = [g for g in grid if g["false_alarm_events"] == 0] or \
        sorted(grid, key=lambda g: g["false_alarm_events"])[:1]

    def key(g):  # most episodes detected with the right first diagnosis, then fastest
        cd = g["correct_diagnosis_rate"]
        dr = g["detection_rate"]
        right = cd * dr if cd == cd and dr == dr else 0.0
        d = g["detection_delay_median"]
        return (-round(right, 3), d if d == d else math.inf)

    best = min(ok, key=key)

    def moved(p: float) -> float:
        if p >= 1.0:
            return 1.0
        return float(1.0 / (1.0 + math.exp(-(math.log(p / (1 - p)) + margin))))

    th = min(moved(best["threshold"]), 0.9999)
    base = DecisionRule(th, int(best["persistence"]), max(th, moved(best["fast_threshold"])))
    # the evidence path, on top of the chosen rule: the same zero-false-alarm rule, then the
    # most episodes right, then the shortest p90 delay (what the slow faults decide)
    ev = []
    for off, h in itertools.product(evidence_offsets, evidence_thresholds):
        r = DecisionRule(base.threshold, base.persistence, base.fast_threshold, float(off),
                         float(h))
        sc = score_rule(episodes, r)
        ev.append({"evidence_offset": off, "evidence_threshold": h,
                   "false_alarm_events": sc["false_alarm_events"],
                   "correct_diagnosis_rate": sc["correct_diagnosis_rate"],
                   "detection_rate": sc["detection_rate"],
                   "detection_delay_median": sc["detection_delay_median"],
                   "detection_delay_p90": sc["detection_delay_p90"]})
    ev_ok = [g for g in ev if g["false_alarm_events"] == 0]

    def ev_key(g):
        cd, dr = g["correct_diagnosis_rate"], g["detection_rate"]
        right = cd * dr if cd == cd and dr == dr else 0.0
        p90, med = g["detection_delay_p90"], g["detection_delay_median"]
        return (-round(right, 3), p90 if p90 == p90 else math.inf,
                med if med == med else math.inf)

    rule = base
    chosen_ev = None
    if ev_ok:
        chosen_ev = min(ev_ok, key=ev_key)
        if math.isfinite(chosen_ev["evidence_threshold"]):
            rule = DecisionRule(base.threshold, base.persistence, base.fast_threshold,
                                float(chosen_ev["evidence_offset"]) + margin,
                                float(chosen_ev["evidence_threshold"]))
    final = score_rule(episodes, rule)
    for g in ev:  # JSON: an infinite threshold is "no evidence path"
        if not math.isfinite(g["evidence_threshold"]):
            g["evidence_threshold"] = None
    return rule, {"grid": grid, "chosen_grid_point": best, "margin_logit": margin,
                  "evidence_grid": ev, "chosen_evidence_point": chosen_ev,
                  "rule": rule.to_dict(),
                  "val": {k: final[k] for k in ("false_alarm_events", "fault_free_hours",
                                                "detection_rate", "correct_diagnosis_rate",
                                                "detection_delay_median",
                                                "detection_delay_p90")}}
