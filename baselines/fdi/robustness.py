"""Robustness cases of the fault-tolerant controller (issue 8, section 1).

``python -m baselines.fdi.robustness [--seeds N] [--case SUBSTRING]`` prints the
README's robustness table: for each case, seeds ``0 .. N-1`` (default 10) of
``paper`` and ``paper-ftc`` on the benchmark's loop
(:func:`maglev_gym.evaluation.rollout.rollout_stream`), survived episodes, and
for ``paper-ftc`` the episodes with a false alarm (an alarm before the first
onset; on a fault-free case any alarm) and the isolation-correct fraction.

The cases (:data:`CASES`, plain :class:`~maglev_gym.scenarios.Scenario` objects,
5 s episodes, onset 1 s unless named otherwise):

* invalid readings: NaN dropout of each sensor; readings clipped to a range end;
* coil heating (``R_factor``) and payload, fault-free and with the source's gap
  failure, on the rough and the gradient track;
* two faults at once and one after the other.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

import numpy as np

from maglev_gym.evaluation.interfaces import Policy
from maglev_gym.scenarios import Scenario

__all__ = ["GAP_FAILURE", "CASES", "R_RANGE", "PAYLOAD_RANGE", "fault", "case", "score",
           "table", "main"]

GAP_FAILURE: dict[str, Any] = {"type": "coloured_zero", "sensor": "gap", "onset": 1.0,
                               "duration": None, "magnitude": 1e-3, "level": 0.0,
                               "cutoff_hz": 20.0}
"""The source's gap-sensor failure (catalogue ``paper-gap-failure-*``)."""

R_RANGE: tuple[float, float] = (0.9, 1.4)
"""Coil-resistance factors of the robustness cases (``R_factor``)."""

PAYLOAD_RANGE: tuple[float, float] = (-50.0, 50.0)
"""Payloads [kg] of the robustness cases: the band over which the ``paper`` cascade
itself keeps the suspension (it has no integral action on the gap, so a payload
sags the gap by about 12 mm per 100 kg and +100 kg loses lift with or without FDI)."""

_BOTH = {"mode": "both"}
_ROUGH = {"mode": "stochastic"}
_GRADIENT = {"mode": "deterministic"}


def fault(ftype: str, sensor: str, onset: float = 1.0, **kw: Any) -> dict[str, Any]:
    """A permanent fault spec (``duration`` None unless given in ``kw``)."""
    return {"type": ftype, "sensor": sensor, "onset": onset, "duration": None, **kw}


def case(name: str, faults: Sequence[dict[str, Any]], track: dict[str, Any] | None = None,
         params: dict[str, Any] | None = None) -> Scenario:
    """A 5 s robustness scenario."""
    return Scenario(name, 1, f"robustness case {name}", dict(track or _BOTH), tuple(faults),
                    params=dict(params or {}), duration=5.0)


def _cases() -> dict[str, Scenario]:
    c: dict[str, Scenario] = {}
    for s in ("gap", "flux", "current"):
        c[f"nan-{s}"] = case(f"nan-{s}", [fault("dropout", s, value="nan")])
    c["range-gap"] = case("range-gap", [fault("dropout", "gap", value=0.06)])
    c["range-flux"] = case("range-flux", [fault("dropout", "flux", value=3.0)])
    c["range-current"] = case("range-current", [fault("dropout", "current", value=-100.0)])
    for rf in (R_RANGE[0], 1.1, 1.3, R_RANGE[1]):
        for tn, tr in (("rough", _ROUGH), ("gradient", _GRADIENT)):
            c[f"R{rf:g}-{tn}"] = case(f"R{rf:g}-{tn}", [], tr, {"R_factor": rf})
            c[f"R{rf:g}-gap-failure-{tn}"] = case(f"R{rf:g}-gap-failure-{tn}", [GAP_FAILURE],
                                                  tr, {"R_factor": rf})
    for pl in PAYLOAD_RANGE:
        for tn, tr in (("rough", _ROUGH), ("gradient", _GRADIENT)):
            c[f"payload{pl:+g}-{tn}"] = case(f"payload{pl:+g}-{tn}", [], tr, {"payload": pl})
            c[f"payload{pl:+g}-gap-failure-{tn}"] = case(
                f"payload{pl:+g}-gap-failure-{tn}", [GAP_FAILURE], tr, {"payload": pl})
    c["gap-bias+current-bias"] = case("gap-bias+current-bias", [
        fault("bias", "gap", magnitude=2e-3), fault("bias", "current", magnitude=1.0)])
    c["gap-failure+current-bias"] = case("gap-failure+current-bias", [
        GAP_FAILURE, fault("bias", "current", magnitude=1.0)])
    c["gap-failure+current-gain"] = case("gap-failure+current-gain", [
        GAP_FAILURE, fault("gain", "current", magnitude=0.8)])
    c["gap-failure+flux-bias"] = case("gap-failure+flux-bias", [
        GAP_FAILURE, fault("bias", "flux", magnitude=0.1)])
    c["current-bias-1s+gap-failure-2s"] = case("current-bias-1s+gap-failure-2s", [
        fault("bias", "current", magnitude=1.0), dict(GAP_FAILURE, onset=2.0)])
    return c


CASES: dict[str, Scenario] = _cases()
"""The robustness cases by name (module docstring)."""


def score(policy: Policy, scenario: Scenario, seeds: Sequence[int]) -> dict[str, Any]:
    """``{"survived": int, "false_alarm_episodes": int | None, "isolation_correct": float
    | None, "n": int}`` of ``policy`` on ``scenario`` over ``seeds``."""
    from maglev_gym.evaluation.rollout import rollout_stream

    sums, _ = rollout_stream(policy, scenario, list(seeds))
    fa = [e.metrics.get("false_alarms") for e in sums]
    iso = [e.metrics.get("isolation_correct") for e in sums]
    iso_v = [float(x) for x in iso if x is not None]
    return {
        "survived": sum(bool(e.metrics["survived"]) for e in sums),
        "false_alarm_episodes": (None if all(x is None for x in fa)
                                 else sum(1 for x in fa if x is not None and x > 0)),
        "isolation_correct": float(np.mean(iso_v)) if iso_v else None,
        "n": len(sums),
    }


def table(seeds: int = 10, select: str = "") -> str:
    """The markdown robustness table (module docstring)."""
    from maglev_gym.evaluation.registry import make_policy

    paper, ftc = make_policy("paper"), make_policy("paper-ftc")
    lines = ["| case | paper: survived | paper-ftc: survived | paper-ftc: episodes with a "
             "false alarm | paper-ftc: isolation correct |",
             "| --- | ---: | ---: | ---: | ---: |"]
    for name, sc in CASES.items():
        if select and select not in name:
            continue
        p = score(paper, sc, range(seeds))
        f = score(ftc, sc, range(seeds))
        iso = "-" if f["isolation_correct"] is None else f"{f['isolation_correct']:.2f}"
        lines.append(f"| `{name}` | {p['survived']} / {p['n']} | {f['survived']} / {f['n']} | "
                     f"{f['false_alarm_episodes']} | {iso} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m baselines.fdi.robustness",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 (default 10)")
    ap.add_argument("--case", default="", help="only cases whose name contains this")
    args = ap.parse_args(argv)
    print(table(args.seeds, args.case))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
