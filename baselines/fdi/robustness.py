"""Robustness cases of the fault-tolerant controller.

``python -m baselines.fdi.robustness [--seeds N] [--case SUBSTRING] [--policy P ...]``
prints the robustness table: for each case, seeds ``0 .. N-1`` (default 10) of
``paper`` and ``paper-ftc`` on the benchmark's loop
(:func:`maglev_gym.evaluation.rollout_vector`), survived episodes, and
for ``paper-ftc`` the episodes with a false alarm (an alarm before the first
onset; on a fault-free case any alarm), the sensors isolated at the end and
the episodes that end in the fail-safe mode. With ``--policy`` (repeated), the
same cases for any registered policies side by side (e.g. ``paper-ftc`` and
``clf-ftc``).

The cases (:data:`CASES`, plain :class:`~maglev_gym.scenarios.Scenario` objects,
5 s episodes, onset 1 s unless named otherwise):

* invalid readings: NaN dropout of each sensor; readings clipped to a range end;
* coil heating (``R_factor``) and payload, fault-free and with the source's gap
  failure, on the rough and the gradient track;
* two faults at once and one after the other.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from typing import Any

import numpy as np

from maglev_gym.evaluation import Policy
from maglev_gym.scenarios import Scenario

__all__ = ["GAP_FAILURE", "CASES", "R_RANGE", "PAYLOAD_RANGE", "fault", "case", "score",
           "table", "results", "render", "table_policies", "main"]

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
    """``policy`` on ``scenario`` over ``seeds`` (recorded rollouts).

    Returns ``{"n", "survived"}`` and, for a diagnoser, ``"false_alarm_episodes"``
    (an alarm before the first onset), ``"isolated"`` (``{sensor set: episodes}`` at
    the end, e.g. ``"gap+current"``, ``"-"`` for none) and, where the policy gives
    the ``failsafe`` signal, ``"failsafe_episodes"``.
    """
    from maglev_gym.evaluation.rollout import rollout_vector

    recs = rollout_vector(policy, scenario, list(seeds))
    out: dict[str, Any] = {"n": len(recs),
                           "survived": sum(bool(r.truncated and not r.terminated)
                                           for r in recs)}
    if recs and recs[0].alarm is not None:
        fa = 0
        iso: dict[str, int] = {}
        for r in recs:
            pre = r.t < r.fault_onset
            fa += bool(np.any(r.alarm[pre]))
            if r.isolated_mask is not None:
                names = [n for n, on in zip(r.sensor_names, r.isolated_mask[-1], strict=False)
                         if on]
            else:
                names = [] if r.isolated[-1] < 0 else [r.sensor_names[int(r.isolated[-1])]]
            key = "+".join(names) or "-"
            iso[key] = iso.get(key, 0) + 1
        out["false_alarm_episodes"] = fa
        out["isolated"] = iso
        if "failsafe" in recs[0].signals:
            out["failsafe_episodes"] = sum(bool(r.signals["failsafe"][-1] > 0.5) for r in recs)
    return out


def table(seeds: int = 10, select: str = "") -> str:
    """The markdown robustness table (module docstring)."""
    from maglev_gym.evaluation.registry import make_policy

    paper, ftc = make_policy("paper"), make_policy("paper-ftc")
    lines = ["| case | paper: survived | paper-ftc: survived | paper-ftc: episodes with a "
             "false alarm | paper-ftc: isolated at the end (episodes) | paper-ftc: fail-safe "
             "episodes |",
             "| --- | ---: | ---: | ---: | --- | ---: |"]
    for name, sc in CASES.items():
        if select and select not in name:
            continue
        p = score(paper, sc, range(seeds))
        f = score(ftc, sc, range(seeds))
        iso = ", ".join(f"{k}: {v}" for k, v in sorted(f["isolated"].items()))
        lines.append(f"| `{name}` | {p['survived']} / {p['n']} | {f['survived']} / {f['n']} | "
                     f"{f['false_alarm_episodes']} | {iso} | {f.get('failsafe_episodes', '-')} |")
    return "\n".join(lines)


def results(policies: Sequence[str], seeds: int = 10, select: str = "") -> dict[str, Any]:
    """:func:`score` of every registered policy in ``policies`` on every case (or those
    whose name contains ``select``), seeds ``0 .. seeds-1``: the ``--json`` document
    ``{"seeds", "policies": [label, ...], "cases": [{"case", "results": {label: score}}]}``."""
    from maglev_gym.evaluation.registry import make_policy, policy_label

    pols = [(policy_label(p), make_policy(p)) for p in policies]
    cases = [{"case": name, "results": {lab: score(pol, sc, range(seeds)) for lab, pol in pols}}
             for name, sc in CASES.items() if not select or select in name]
    return {"seeds": seeds, "policies": [lab for lab, _ in pols], "cases": cases}


def _cells(f: dict[str, Any]) -> list[str]:
    iso = ", ".join(f"{k}: {v}" for k, v in sorted(f.get("isolated", {}).items()))
    return [f"{f['survived']} / {f['n']}", str(f.get("false_alarm_episodes", "-")), iso or "-",
            str(f.get("failsafe_episodes", "-"))]


def render(data: dict[str, Any]) -> str:
    """The Markdown of a :func:`results` document (or a record of one): one column group
    per policy (survived; for a diagnoser, episodes with a false alarm, the sensors isolated
    at the end and the episodes ending in the fail-safe mode) for the cases where the
    policies differ, then the cases where every policy gives the same figures, once."""
    res = data.get("result", data)
    labs = res["policies"]
    differ = [c for c in res["cases"] if len({json.dumps(c["results"][lab], sort_keys=True)
                                              for lab in labs}) > 1]
    same = [c for c in res["cases"] if c not in differ]
    head = ["case"]
    for lab in labs:
        head += [f"{lab}: survived", f"{lab}: false-alarm episodes", f"{lab}: isolated at the end",
                 f"{lab}: fail-safe episodes"]
    lines = [f"Seeds 0..{res['seeds'] - 1} per case.", ""]
    if differ:
        lines += [f"Cases where the policies differ ({len(differ)}):", "",
                  "| " + " | ".join(head) + " |",
                  "| --- " + "| ---: | ---: | --- | ---: " * len(labs) + "|"]
        for c in differ:
            row = [f"`{c['case']}`"]
            for lab in labs:
                row += _cells(c["results"][lab])
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
    if same:
        who = "both policies" if len(labs) == 2 else "every policy"
        lines += [f"Cases where {who} give the same figures ({len(same)}):", "",
                  "| case | survived | false-alarm episodes | isolated at the end | fail-safe "
                  "episodes |", "| --- | ---: | ---: | --- | ---: |"]
        lines += [f"| `{c['case']}` | " + " | ".join(_cells(c["results"][labs[0]])) + " |"
                  for c in same]
    return "\n".join(lines).rstrip() + "\n"


def table_policies(policies: Sequence[str], seeds: int = 10, select: str = "") -> str:
    """:func:`render` of :func:`results` for any registered policies."""
    return render(results(policies, seeds, select))


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m baselines.fdi.robustness",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 (default 10)")
    ap.add_argument("--case", default="", help="only cases whose name contains this")
    ap.add_argument("--policy", action="append", default=None,
                    help="registered policies to compare (repeat; default: the paper/paper-ftc "
                         "table)")
    ap.add_argument("--json", default=None, metavar="PATH",
                    help="also write the figures of --policy as JSON (atomic)")
    args = ap.parse_args(argv)
    if args.json and not args.policy:
        ap.error("--json needs --policy")
    if args.policy:
        res = results(args.policy, args.seeds, args.case)
        print(render(res))
        if args.json:
            from maglev_gym.io import write_json

            write_json(res, args.json)
    else:
        print(table(args.seeds, args.case))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
