"""Per-step fault-classification figures of a detector, one definition for every method.

Truth at sample ``k`` comes from the env (``info["fault_active"]`` and
``info["fault_label"]``, per sensor): the step is *faulty* when any sensor's
fault is active; its true sensor is the first active one (observation order)
and its true type that sensor's label. The detector's output is its
:class:`~maglev_gym.evaluation.interfaces.Diagnosis` (alarm, isolated sensor,
fault type; -1 type = detected but type unknown).

:class:`ClassificationCounts` accumulates, step by step and without keeping
traces (so it also serves a streaming rollout), per ``(true fault type, true
sensor)`` group:

* ``faulty_steps``, ``detected_steps`` (faulty and alarm), ``isolated_ok``
  (alarm and the isolated sensor is *one of the active faulty sensors*),
  ``healthy_steps``, ``false_alarm_steps`` (healthy and alarm; grouped under
  ``("healthy", "-")``; a latched alarm during an intermittent fault's
  healthy phases counts here too);
* the sensor confusion matrix (rows: true sensor or ``"none"``, columns: the
  isolated sensor or ``"none"``) and the type confusion matrix (rows: true
  type or ``"healthy"``, columns: diagnosed type, ``"unknown"`` or
  ``"healthy"``);
* detection delays per episode (first alarm at or after the onset, minus the
  onset; ``NaN`` = missed; an alarm before the onset is a false alarm, never a
  zero delay).

:meth:`ClassificationCounts.summary` gives detection rate = detected /
faulty steps, false-alarm rate = false-alarm / healthy steps, correct-diagnosis
rate = correctly isolated / detected steps, each ``NaN`` where its denominator
is 0 (undefined, not 0), and the delay distribution (median, 90th percentile,
max over detected episodes, the count missed).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from maglev_gym.evaluation.metrics import MetricsError
from maglev_gym.faults import fault_type_name

__all__ = ["ClassificationCounts", "classify_records", "count_records"]

_HEALTHY = ("healthy", "-")


class ClassificationCounts:
    """Accumulated per-step classification counts (module docstring).

    Args:
        sensor_names: Observation's sensor names (index order of ``isolated``).
    """

    def __init__(self, sensor_names: Sequence[str]) -> None:
        self.sensor_names = tuple(sensor_names)
        self.groups: dict[tuple[str, str], dict[str, int]] = defaultdict(_new_group)
        self.sensor_confusion: dict[str, dict[str, int]] = defaultdict(_new_row)
        self.type_confusion: dict[str, dict[str, int]] = defaultdict(_new_row)
        self.delays: list[float] = []

    def __getstate__(self) -> dict[str, Any]:
        """Plain dicts (picklable: a chunk's counts travel from a sweep's worker)."""
        return {"sensor_names": self.sensor_names,
                "groups": {k: dict(g) for k, g in self.groups.items()},
                "sensor_confusion": {r: dict(c) for r, c in self.sensor_confusion.items()},
                "type_confusion": {r: dict(c) for r, c in self.type_confusion.items()},
                "delays": list(self.delays)}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["sensor_names"])
        self.groups.update(state["groups"])
        for mine, theirs in ((self.sensor_confusion, state["sensor_confusion"]),
                             (self.type_confusion, state["type_confusion"])):
            for r, cols in theirs.items():
                mine[r].update(cols)
        self.delays = list(state["delays"])

    def _sensor(self, i: int) -> str:
        return self.sensor_names[i] if 0 <= i < len(self.sensor_names) else "none"

    def add_steps(self, fault_active: np.ndarray, fault_label: np.ndarray, alarm: np.ndarray,
                  isolated: np.ndarray, fault_type: np.ndarray) -> None:
        """Add ``T`` steps of one env: ``fault_active``/``fault_label`` ``(T, n_sensors)``,
        the diagnosis arrays ``(T,)``."""
        fa = np.asarray(fault_active, dtype=bool)
        lab = np.asarray(fault_label, dtype=np.int64)
        alarm = np.asarray(alarm, dtype=bool)
        iso = np.asarray(isolated, dtype=np.int64)
        ftype = np.asarray(fault_type, dtype=np.int64)
        faulty = fa.any(axis=1)
        first = np.where(faulty, fa.argmax(axis=1), -1)
        iso_in = np.zeros_like(faulty)
        ok = (iso >= 0) & (iso < fa.shape[1])
        iso_in[ok] = fa[np.flatnonzero(ok), iso[ok]]
        true_type = np.where(faulty, lab[np.arange(lab.shape[0]), np.maximum(first, 0)], 0)
        # group keys per step, counted with numpy over the unique (type, sensor) pairs
        code = np.where(faulty, true_type * (len(self.sensor_names) + 1) + first + 1, -1)
        for c in np.unique(code):
            m = code == c
            if c < 0:
                g = self.groups[_HEALTHY]
                g["healthy_steps"] += int(m.sum())
                g["false_alarm_steps"] += int((alarm & m).sum())
                continue
            ty, se = divmod(int(c), len(self.sensor_names) + 1)
            g = self.groups[(fault_type_name(ty), self._sensor(se - 1))]
            g["faulty_steps"] += int(m.sum())
            g["detected_steps"] += int((alarm & m).sum())
            g["isolated_ok"] += int((alarm & m & iso_in).sum())
        rows_s = np.where(faulty, first, -1)
        cols_s = np.where(alarm, iso, -1)
        for (r, c), n in _pair_counts(rows_s, cols_s).items():
            self.sensor_confusion[self._sensor(r)][self._sensor(c)] += n
        cols_t = np.where(alarm, ftype, 0)
        for (r, c), n in _pair_counts(true_type, cols_t).items():
            self.type_confusion[_type_name(r)][_type_name(c)] += n

    def add_delay(self, delay: float) -> None:
        """One faulty episode's detection delay [s] (``NaN``: missed)."""
        self.delays.append(float(delay))

    def add_record(self, rec: Any) -> None:
        """Every step of a recorded episode, and its detection delay if it has a fault.

        ``rec`` needs ``fault_active``, ``fault_label`` (recorded with
        ``record_signals``) and the diagnosis arrays ``alarm``, ``isolated``,
        ``fault_type``; the delay is :func:`maglev_gym.evaluation.metrics.detection_delay`.
        """
        from maglev_gym.evaluation.metrics import detection_delay

        self.add_steps(rec.fault_active, rec.fault_label, rec.alarm, rec.isolated,
                       rec.fault_type)
        if math.isfinite(rec.fault_onset) and rec.fault_onset <= rec.t[-1]:
            self.add_delay(detection_delay(rec.t, rec.alarm, rec.fault_onset))

    def merge(self, other: ClassificationCounts) -> None:
        """Add ``other``'s counts and delays to these (same sensors)."""
        if other.sensor_names != self.sensor_names:
            raise MetricsError(f"cannot merge counts over sensors {other.sensor_names} into "
                             f"{self.sensor_names}")
        for key, g in other.groups.items():
            for k, v in g.items():
                self.groups[key][k] += v
        for mine, theirs in ((self.sensor_confusion, other.sensor_confusion),
                             (self.type_confusion, other.type_confusion)):
            for a, cols in theirs.items():
                for b, n in cols.items():
                    mine[a][b] += n
        self.delays += other.delays

    def summary(self) -> dict[str, Any]:
        """Rates per group and overall, confusion matrices, delay distribution."""
        def rates(g: dict[str, int]) -> dict[str, Any]:
            return {**g,
                    "detection_rate": _ratio(g["detected_steps"], g["faulty_steps"]),
                    "false_alarm_rate": _ratio(g["false_alarm_steps"], g["healthy_steps"]),
                    "correct_diagnosis_rate": _ratio(g["isolated_ok"], g["detected_steps"])}

        total = {k: sum(g[k] for g in self.groups.values())
                 for k in ("faulty_steps", "detected_steps", "isolated_ok", "healthy_steps",
                           "false_alarm_steps")}
        d = np.asarray(self.delays, dtype=float)
        hit = d[~np.isnan(d)]
        return {
            "overall": rates(total),
            "per_group": [{"fault_type": t, "sensor": s, **rates(g)}
                          for (t, s), g in sorted(self.groups.items())],
            # rows and columns sorted: the summary does not depend on the order in which
            # steps or episodes were counted (a sweep's chunks merge to the same JSON)
            "sensor_confusion": {r: dict(sorted(c.items()))
                                 for r, c in sorted(self.sensor_confusion.items())},
            "type_confusion": {r: dict(sorted(c.items()))
                               for r, c in sorted(self.type_confusion.items())},
            "detection_delay": {
                "episodes": int(d.size), "detected": int(hit.size),
                "missed": int(d.size - hit.size),
                "median": float(np.median(hit)) if hit.size else math.nan,
                "p90": float(np.percentile(hit, 90)) if hit.size else math.nan,
                "max": float(hit.max()) if hit.size else math.nan,
                "values": d.tolist(),
            },
        }


def _new_group() -> dict[str, int]:
    return {"faulty_steps": 0, "detected_steps": 0, "isolated_ok": 0,
            "healthy_steps": 0, "false_alarm_steps": 0}


def _new_row() -> defaultdict[str, int]:
    return defaultdict(int)


def _ratio(a: int, b: int) -> float:
    return a / b if b else math.nan


def _type_name(code: int) -> str:
    if code < 0:
        return "unknown"
    return "healthy" if code == 0 else fault_type_name(int(code))


def _pair_counts(rows: np.ndarray, cols: np.ndarray) -> dict[tuple[int, int], int]:
    pairs, counts = np.unique(np.stack([rows, cols], axis=1), axis=0, return_counts=True)
    return {(int(r), int(c)): int(n) for (r, c), n in zip(pairs, counts, strict=True)}


def classify_records(records: Iterable[Any]) -> dict[str, Any] | None:
    """:meth:`ClassificationCounts.summary` over recorded episodes, ``None`` without a detector.

    Each record needs ``fault_active``, ``fault_label`` (recorded with
    ``record_signals``) and the diagnosis arrays ``alarm``, ``isolated``,
    ``fault_type``; ``detection_delay`` comes from
    :func:`maglev_gym.evaluation.metrics.detection_delay`.
    """
    counts = count_records(records)
    return None if counts is None else counts.summary()


def count_records(records: Iterable[Any]) -> ClassificationCounts | None:
    """The :class:`ClassificationCounts` of recorded episodes (as :func:`classify_records`),
    ``None`` without a detector (or without recorded fault flags)."""
    counts: ClassificationCounts | None = None
    for rec in records:
        if rec.alarm is None or rec.fault_active is None or rec.fault_label is None:
            return None
        if counts is None:
            counts = ClassificationCounts(rec.sensor_names)
        counts.add_record(rec)
    return counts
