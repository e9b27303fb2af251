"""The detector comparison's tables, rendered from result files (``docs/fdi.md``).

Each function takes what :mod:`maglev_gym.docs_tables` loads for its block and returns
Markdown. The methods are whatever the evaluation's JSON holds under ``"methods"``
(``python -m training.fdi evaluate --json``), in its order: a method added there is a
row added here.
"""

from __future__ import annotations

import math
from typing import Any

from maglev_gym.scenarios.sampler import OOD_FACTORS

__all__ = ["methods", "per_fault", "fault_free_loop", "card", "method_label"]

_LABELS = {"voting": "voting FDI"}


def method_label(name: str) -> str:
    """The row label of a method key (``voting`` is the published FDI)."""
    return _LABELS.get(name, f"`{name}`")


def _result(data: dict[str, Any]) -> dict[str, Any]:
    """A record's result (:func:`maglev_gym.docs_tables.record`), or the evaluation itself."""
    return data.get("result", data)


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return float(v)


def _f(v: Any, fmt: str = ".3f", none: str = "n/a") -> str:
    x = _num(v)
    return none if x is None else format(x, fmt)


def _ms(v: Any, none: str = "n/a") -> str:
    x = _num(v)
    if x is None:
        return none
    ms = 1e3 * x
    return f"{ms:.1f} ms" if ms < 10 else f"{ms:.0f} ms"


def methods(data: dict[str, Any]) -> str:
    """The offline comparison: one row per method of the evaluation's JSON."""
    res = _result(data)
    head = ["method", "detection", "first diagnosis correct", "final diagnosis correct",
            "type correct", "false alarms (fault-free h)", "FA/h, 95 % upper bound",
            "delay median", "delay p90", "AUC (per step)"]
    lines = [f"{res.get('episodes')} `{res.get('split')}` episodes; detection over the "
             "faulty ones, diagnosis and type over the detected ones.", "",
             "| " + " | ".join(head) + " |", "| --- |" + " ---: |" * (len(head) - 1)]
    for name, m in res["methods"].items():
        fa = (f"{m.get('false_alarm_events')} ({_f(m.get('fault_free_hours'), '.2f')} h)")
        lines.append("| " + " | ".join([
            method_label(name), _f(m.get("detection_rate")),
            _f(m.get("correct_diagnosis_rate")), _f(m.get("correct_diagnosis_rate_final")),
            _f(m.get("correct_type_rate")), fa,
            _f(m.get("false_alarms_per_hour_upper95"), ".1f"),
            _ms(m.get("detection_delay_median")), _ms(m.get("detection_delay_p90")),
            _f((m.get("roc") or {}).get("auc"))]) + " |")
    lines += ["", "`n/a`: the method reports no fault type, or no episode to score."]
    return "\n".join(lines)


def per_fault(data: dict[str, Any]) -> str:
    """Per fault (the episode's first fault): each cell gives every method's figure,
    separated by `` / `` in the order of the methods."""
    res = _result(data)
    names = list(res["methods"])
    groups = sorted({g for m in res["methods"].values() for g in m.get("by_fault", {})})
    cols = [("detection", "detection_rate", lambda v: _f(v, ".2f", "-")),
            ("first diagnosis", "correct_diagnosis_rate", lambda v: _f(v, ".2f", "-")),
            ("final diagnosis", "correct_diagnosis_rate_final", lambda v: _f(v, ".2f", "-")),
            ("delay median [ms]", "detection_delay_median", lambda v: _f(
                None if _num(v) is None else 1e3 * v, ".0f", "-")),
            ("delay p90 [ms]", "detection_delay_p90", lambda v: _f(
                None if _num(v) is None else 1e3 * v, ".0f", "-"))]
    order = " / ".join(method_label(n) for n in names)
    lines = [f"Each cell gives {order}; `-`: nothing to score (no detection).", "",
             "| fault | episodes | " + " | ".join(c[0] for c in cols) + " |",
             "| --- | ---: |" + " --- |" * len(cols)]
    for g in groups:
        figs = [res["methods"][n].get("by_fault", {}).get(g, {}) for n in names]
        n_ep = next((f.get("faulty_episodes") for f in figs if f), None)
        cells = [" / ".join(fmt(f.get(key)) for f in figs) for _, key, fmt in cols]
        lines.append(f"| {g} | {n_ep} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def fault_free_loop(card: dict[str, Any]) -> str:
    """Fault-free operation in the loop, from the shipped model's card
    (``loop.fault_free_loop``, written by ``python -m training.fdi evaluate
    --fault-free-hours H`` and kept by ``ship``) or an evaluation record, with the ``ood``
    split's fault-free run (``--fault-free-ood-hours H``) and its factors one at a time
    (``--ood-factor-hours H``) where there are."""
    res = _result(card)
    loop = (card.get("loop") or {}).get("fault_free_loop") or res.get("fault_free_loop")
    runs = [(f"detector dataset, {res.get('split', 'test')} draws", loop),
            ("`ood` split", res.get("fault_free_loop_ood"))]
    factors = res.get("fault_free_ood_factors") or {}
    runs += [("`test` split" if f == "none"
              else f"`test` split + `ood` {OOD_FACTORS.get(f, f)}", r)
             for f, r in factors.items()]
    runs = [(w, r) for w, r in runs if r]
    if not runs:
        return "No fault-free loop run recorded."
    lines = ["| episodes drawn as | policy | episodes | fault-free time [h] | "
             "false isolations | per hour, 95 % upper bound | lost |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for where, run in runs:
        for name, r in run.items():
            lines.append(f"| {where} | `{name}` | {r.get('episodes')} | "
                         f"{_f(r.get('hours'), '.2f')} | {r.get('false_isolations')} | "
                         f"{_f(r.get('per_hour_upper95'), '.2f')} | {r.get('lost')} |")
    cmd = (card.get("loop") or {}).get("fault_free_command")
    if cmd:
        lines += ["", f"Flown by `{cmd}`."]
    return "\n".join(lines)


def card(card: dict[str, Any]) -> str:
    """The shipped detector's card in brief: what trained it, how long, and its rule."""
    rule = card.get("rule") or {}
    rows = [("model", f"`{card.get('name')}` ({card.get('kind')}, "
                      + ", ".join(f"{k} {v}" for k, v in (card.get("hyperparameters") or {}
                                                           ).items()) + ")"),
            ("trained by", f"`{card.get('train_command', '-')}`"),
            ("seed", str(card.get("seed", "-"))),
            ("training wall time [s]", _f(card.get("train_wall_s"), ".0f")),
            ("rule tuning on val, wall time [s]", _f(card.get("tune_wall_s"), ".0f")),
            ("decision rule (tuned on val)", ", ".join(
                f"{k} {v:.6g}" if isinstance(v, float) else f"{k} {v}" for k, v in rule.items())),
            ("versions", ", ".join(f"{k} {v}" for k, v in (card.get("versions") or {}).items()))]
    return "\n".join(["| | |", "| --- | --- |"] + [f"| {k} | {v} |" for k, v in rows])
