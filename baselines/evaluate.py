"""Evaluate controllers on catalogue scenarios: ``python -m baselines.evaluate``.

Usage::

    python -m baselines.evaluate --controller paper --scenario all --seeds 3
    python -m baselines.evaluate --controller paper --controller paper-ftc \\
        --scenario paper-gap-failure-gradient --seeds 10 --json out.json --plots figs/

* ``--controller NAME_OR_JSON`` (repeatable): a registered policy name
  (:func:`baselines.policies.registered_policies`, e.g. ``paper``,
  ``paper-ftc``) or a controller JSON file. Several controllers are compared
  side by side (one table row per scenario and controller).
* ``--scenario NAME|all`` (repeatable): catalogue scenario(s)
  (:func:`maglev_gym.scenarios.list_scenarios`); ``all`` runs the whole
  catalogue in catalogue order.
* ``--seeds N`` (default 3): episodes with reset seeds ``0, 1, ..., N-1``.
* ``--vector``: run the seeds together on the native vector env
  (:func:`baselines.rollout.rollout_vector`; same results, faster for many seeds).
* ``--noiseless``: all sensor noise stds set to 0 (:data:`NOISELESS`), e.g. to
  compare the deterministic figures with the source's / the linear analysis'
  (faults still act).
* ``--transient T`` (default 0.5 s): start-up transient excluded from the RMS figures.
* ``--json PATH``: write the results (schema below), atomically.
* ``--plots DIR``: write the PNG plots of :mod:`baselines.plots` and print their paths.

The table (stdout) shows, per scenario and controller, the means over seeds
(:func:`baselines.metrics.aggregate`) of the metrics of
:mod:`baselines.metrics`, with ``gap_rms`` and ``gap_peak`` in mm (SI
everywhere else; the JSON is all SI). Progress goes to stderr.

**JSON schema.** One result object per (controller, scenario)::

    {
      "controller": "paper",            # display label (name, or JSON file stem)
      "controller_spec": "paper",       # what --controller said
      "scenario": "nominal-rough",
      "seeds": [0, 1, 2],
      "transient": 0.5,                 # [s]
      "env_kwargs": {},                 # extra env arguments (--noiseless: sensors)
      "metrics": {                      # means over seeds, metrics.aggregate
        "zddot_rms": float, "i_rms": float, "gap_rms": float, "gap_peak": float,
        "u_peak": float, "settling_time": float|null, "survived": float (fraction),
        "detection_delay": float|null, "false_alarms": float (mean count),
        "isolation_correct": float (fraction)|null, "duration": float, "n_seeds": int
      },
      "per_seed": [                     # metrics.episode_metrics of each seed
        {"seed": 0, "zddot_rms": ..., ..., "survived": bool, "false_alarms": int,
         "isolation_correct": bool|null, "duration": ..., "termination_reason": str},
        ...
      ]
    }

The file holds that object when one controller ran one scenario, else a list
of them (scenario-major, controllers in command-line order). Non-finite
numbers (NaN: not applicable or missed; inf: never settled) are written as
``null``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from typing import Any

from baselines.controllers import Policy
from baselines.metrics import METRIC_KEYS, TRANSIENT, aggregate
from baselines.policies import PolicyError, make_policy, policy_label, registered_policies
from baselines.rollout import EpisodeRecord, rollout, rollout_vector
from maglev_gym.io import to_jsonable, write_json
from maglev_gym.scenarios import ScenarioError, get_scenario, list_scenarios

__all__ = ["evaluate", "format_table", "write_json", "to_jsonable", "main"]

_MM_KEYS = ("gap_rms", "gap_peak")

NOISELESS: dict[str, Any] = {"sensors": {"gap_noise": 0.0, "flux_noise": 0.0,
                                         "current_noise": 0.0, "accel_noise": 0.0}}
"""``env_kwargs`` of ``--noiseless``."""


def evaluate(
    policy: Policy,
    scenario: str,
    seeds: Sequence[int],
    *,
    label: str = "",
    spec: str = "",
    vector: bool = False,
    transient: float = TRANSIENT,
    keep: Sequence[int] = (),
    env_kwargs: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], dict[int, EpisodeRecord]]:
    """Run ``policy`` on ``scenario`` for every seed and score it.

    Args:
        policy: The policy.
        scenario: Catalogue scenario name.
        seeds: Reset seeds.
        label: Controller display label for the result.
        spec: The controller name or path as given.
        vector: Use :func:`~baselines.rollout.rollout_vector`.
        transient: RMS transient [s].
        keep: Seeds whose records to return (e.g. ``(0,)`` for the plots).
        env_kwargs: Extra env keyword arguments (:func:`~baselines.rollout.rollout`).

    Returns:
        ``(result object of the module's JSON schema, {seed: record} for keep)``.
    """
    seeds = list(seeds)
    if vector:
        records = rollout_vector(policy, scenario, seeds, env_kwargs)
    else:
        records = [rollout(policy, scenario, s, env_kwargs) for s in seeds]
    per_seed = []
    for s, rec in zip(seeds, records, strict=True):
        row = {"seed": s, **rec.metrics(transient=transient),
               "termination_reason": rec.termination_reason}
        per_seed.append(row)
    means = aggregate([{k: r[k] for k in METRIC_KEYS} for r in per_seed])
    result = {"controller": label, "controller_spec": spec, "scenario": scenario,
              "seeds": seeds, "transient": transient, "env_kwargs": env_kwargs or {},
              "metrics": means, "per_seed": per_seed}
    kept = {s: r for s, r in zip(seeds, records, strict=True) if s in set(keep)}
    return result, kept


# --------------------------------------------------------------------- output
def _fmt(key: str, value: Any) -> str:
    if value is None:
        return "-"
    if key in _MM_KEYS and isinstance(value, float):
        value = value * 1e3
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf"
        if key in ("survived", "isolation_correct"):
            return f"{value:.2f}"
        return f"{value:.4g}"
    return str(value)


def format_table(results: Sequence[dict[str, Any]]) -> str:
    """Plain-text table: one row per result, columns scenario, controller, metric means."""
    head = ["scenario", "controller"] + [f"{k}[mm]" if k in _MM_KEYS else k
                                         for k in METRIC_KEYS] + ["n"]
    rows = [[r["scenario"], r["controller"]]
            + [_fmt(k, r["metrics"].get(k)) for k in METRIC_KEYS]
            + [str(r["metrics"]["n_seeds"])] for r in results]
    widths = [max(len(h), *(len(row[i]) for row in rows)) if rows else len(h)
              for i, h in enumerate(head)]

    def line(cells: list[str]) -> str:
        return "  ".join(c.ljust(w) if i < 2 else c.rjust(w)
                         for i, (c, w) in enumerate(zip(cells, widths, strict=True)))

    return "\n".join([line(head), line(["-" * w for w in widths])] + [line(r) for r in rows])


# ------------------------------------------------------------------------ CLI
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m baselines.evaluate",
        description="Evaluate controllers on maglev-gym catalogue scenarios (seeds 0..N-1).",
    )
    p.add_argument("--controller", action="append", required=True, metavar="NAME_OR_JSON",
                   help=f"registered policy name {registered_policies()} or controller "
                        "JSON file; repeat to compare")
    p.add_argument("--scenario", action="append", required=True, metavar="NAME|all",
                   help="catalogue scenario name or 'all' (catalogue order); repeatable")
    p.add_argument("--seeds", type=int, default=3, metavar="N",
                   help="number of seeds: episodes use seeds 0..N-1 (default 3)")
    p.add_argument("--json", metavar="PATH", help="write results as JSON (atomic)")
    p.add_argument("--plots", metavar="DIR", help="write PNG plots into DIR")
    p.add_argument("--vector", action="store_true",
                   help="run the seeds together on the native vector env")
    p.add_argument("--noiseless", action="store_true",
                   help="set every sensor's noise std to 0")
    p.add_argument("--transient", type=float, default=TRANSIENT, metavar="T",
                   help=f"start-up transient [s] excluded from RMS figures (default {TRANSIENT})")
    return p


def _scenarios(names: Sequence[str], parser: argparse.ArgumentParser) -> list[str]:
    out: list[str] = []
    for name in names:
        expanded = list_scenarios() if name == "all" else [name]
        for s in expanded:
            try:
                get_scenario(s)
            except ScenarioError as exc:
                parser.error(f"--scenario: {exc} (or 'all')")
            if s not in out:
                out.append(s)
    return out


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """Run the CLI (module docstring); returns the result objects.

    Raises:
        SystemExit: bad arguments (unknown scenario or controller, seeds < 1),
            with the reason on stderr.
    """
    parser = _parser()
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds {args.seeds}: must be an integer >= 1")
    if not (math.isfinite(args.transient) and args.transient >= 0):
        parser.error(f"--transient {args.transient}: must be a finite number >= 0")
    scenarios = _scenarios(args.scenario, parser)
    policies: dict[str, tuple[str, Policy]] = {}
    for spec in args.controller:
        try:
            pol = make_policy(spec)
        except PolicyError as exc:
            parser.error(f"--controller: {exc}")
        label = policy_label(spec)
        while label in policies:
            label += "'"
        policies[label] = (spec, pol)
    seeds = list(range(args.seeds))
    env_kwargs = NOISELESS if args.noiseless else None
    from baselines.plots import PLOT_SCENARIOS

    plot_cache: dict[tuple[str, str], EpisodeRecord] = {}
    keep = (0,) if args.plots else ()
    results: list[dict[str, Any]] = []
    n_total = len(scenarios) * len(policies)
    t_start = time.perf_counter()
    i = 0
    for sc in scenarios:
        for label, (spec, pol) in policies.items():
            i += 1
            t0 = time.perf_counter()
            res, kept = evaluate(pol, sc, seeds, label=label, spec=spec, vector=args.vector,
                                 transient=args.transient, env_kwargs=env_kwargs,
                                 keep=keep if sc in PLOT_SCENARIOS else ())
            if 0 in kept:
                plot_cache[(label, sc)] = kept[0]
            results.append(res)
            _log(f"[{i}/{n_total}] {sc} / {label}: {len(seeds)} seeds in "
                 f"{time.perf_counter() - t0:.1f} s")
    print(f"Means over seeds 0..{args.seeds - 1} (gap figures in mm, others SI; "
          f"RMS after {args.transient:g} s{'; noiseless sensors' if args.noiseless else ''}):")
    print(format_table(results))
    _log(f"total {time.perf_counter() - t_start:.1f} s")
    if args.json:
        path = write_json(results[0] if len(results) == 1 else results, args.json)
        print(f"wrote {path}")
    if args.plots:
        from baselines.plots import make_plots

        def get(label: str, scenario: str) -> EpisodeRecord:
            if (label, scenario) not in plot_cache:
                plot_cache[(label, scenario)] = rollout(policies[label][1], scenario, 0,
                                                        env_kwargs)
            return plot_cache[(label, scenario)]

        paths, notes = make_plots(list(policies), get, args.plots)
        for note in notes:
            print(f"note: {note}")
        for p in paths:
            print(f"plot: {p}")
    return results


if __name__ == "__main__":
    main()
