"""Score any registered policy on scenarios: ``python -m maglev_gym.evaluate``.

Usage::

    python -m maglev_gym.evaluate --policy paper --scenario all --seeds 3
    python -m maglev_gym.evaluate --policy paper --policy paper-ftc \\
        --scenario paper-gap-failure-gradient --seeds 10 --json out.json --plots figs/
    python -m maglev_gym.evaluate --policy paper --policy paper-ftc --split test \\
        --episodes 20 --json r.json

* ``--policy SPEC`` (repeatable): a registered name, ``<scheme>:<rest>`` (e.g.
  ``ftc:<controller JSON>``) or a policy file
  (:mod:`maglev_gym.evaluation.registry`). ``--controller`` is an alias.
* ``--scenario NAME|all|PATH`` (repeatable): a catalogue scenario
  (:func:`maglev_gym.scenarios.list_scenarios`), ``all`` (the whole catalogue
  in catalogue order) or the path of a scenario JSON file (a
  :class:`~maglev_gym.scenarios.Scenario` as a dict), so any off-catalogue
  case runs from the command line; each is run with seeds ``0 .. N-1``
  (``--seeds N``, default 3).
* ``--split train|val|test|ood --episodes N``: instead, the split's first ``N``
  fixed scenarios (:func:`maglev_gym.scenarios.fixed_split`), episode ``i``
  reset with seed ``i``; scored as one entry named ``split:<split>``.
* ``--vector``: run the seeds of a scenario (or the split's episodes, one
  scenario per sub-env) together on the native vector env (same results).
* ``--stream``: as ``--vector`` but metrics and classification counts are
  accumulated step by step, no traces kept (memory independent of the episode
  length, e.g. for N = 1024 long episodes); same figures.
* ``--noiseless``, ``--transient T``, ``--json PATH``, ``--plots DIR`` as named.
* ``--backend serial|ray``, ``--address ADDR``, ``--chunk-size N``, ``--work-dir DIR``,
  ``--no-progress``: the episodes run in chunks of ``N`` per task (default 64 on Ray;
  serial: one chunk per policy and scenario or split), in this process or on Ray (a local
  Ray on 127.0.0.1, or the cluster at ``ADDR``; with Ray each chunk runs on the native
  vector env), resumable from ``DIR``; the output is the same for every backend and chunk
  size (:mod:`maglev_gym.evaluation.chunks`, :mod:`maglev_gym.sweeps`, ``docs/scaling.md``).

The table (stdout) shows per scenario and policy the means over episodes, with
units in the column heads; a figure that does not exist (no detector, never
settled, missed) prints ``-``, as the JSON stores ``null``. Progress goes to stderr.

**JSON.** A list of entries, one per policy and scenario::

    {
      "policy": "paper-ftc",            # display label
      "policy_spec": "paper-ftc",       # what --policy said
      "scenario": "nominal-rough",      # or "split:test"
      "seeds": [0, 1, 2],
      "transient": 0.5,                 # [s]
      "env_kwargs": {},
      "metrics": {...},                 # means, metrics.aggregate (SI units), with "n_seeds"
                                        # and "n_per_figure": {key: episodes behind its mean}
      "ci95": {"zddot_rms": {"mean", "low", "high", "n"}, ...},   # across episodes
      "classification": {...} | null,   # per-step FDI figures, classification module
      "per_seed": [{"seed": 0, "scenario": ..., ...metrics..., "termination_reason": str}]
    }

Non-finite numbers (NaN: not applicable or missed; inf: never settled) are
written as ``null``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from maglev_gym.evaluation.chunks import Job, mode_of, result_entry, run_episodes, run_jobs
from maglev_gym.evaluation.classification import ClassificationCounts
from maglev_gym.evaluation.interfaces import Policy
from maglev_gym.evaluation.metrics import (
    METRIC_KEYS,
    METRIC_UNITS,
    TRANSIENT,
)
from maglev_gym.evaluation.registry import (
    PolicyError,
    make_policy,
    policy_label,
    registered_policies,
    registered_schemes,
)
from maglev_gym.evaluation.rollout import EpisodeRecord, RolloutError, rollout
from maglev_gym.io import read_json_object, write_json
from maglev_gym.numba_cache import compile_notice
from maglev_gym.scenarios import (
    SPLITS,
    Scenario,
    ScenarioError,
    fixed_split,
    get_scenario,
    list_scenarios,
)
from maglev_gym.sweeps import SweepError
from maglev_gym.sweeps.cli import add_sweep_arguments, backend_from_args, chunk_size_of

__all__ = ["evaluate", "evaluate_split", "format_table", "resolve_scenarios", "main", "NOISELESS",
           "TABLE_WIDTH", "LEGEND"]

_MM_KEYS = ("gap_rms", "gap_peak")

NOISELESS: dict[str, Any] = {"sensors": {"gap_noise": 0.0, "flux_noise": 0.0,
                                         "current_noise": 0.0, "accel_noise": 0.0}}
"""``env_kwargs`` of ``--noiseless``."""


def _summary(counts: ClassificationCounts | None) -> dict[str, Any] | None:
    return None if counts is None else counts.summary()


def evaluate(
    policy: Policy,
    scenario: str | Scenario,
    seeds: Sequence[int],
    *,
    label: str = "",
    spec: str = "",
    vector: bool = False,
    stream: bool = False,
    transient: float | None = None,
    keep: Sequence[int] = (),
    env_kwargs: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], dict[int, EpisodeRecord]]:
    """Run ``policy`` on ``scenario`` for every seed and score it.

    Args:
        policy: The policy.
        scenario: Catalogue scenario name or a :class:`Scenario`.
        seeds: Reset seeds.
        label: Policy display label for the result.
        spec: The policy spec as given.
        vector: Use :func:`~maglev_gym.evaluation.rollout.rollout_vector`.
        stream: Use :func:`~maglev_gym.evaluation.rollout.rollout_stream`
            (vector, no traces kept: memory independent of the episode length;
            the same figures; ``keep`` is then unavailable).
        transient: RMS transient [s] (``None``: the default; a given one longer
            than a full-length episode raises ``MetricsError``).
        keep: Seeds whose records to return (e.g. ``(0,)`` for the plots).
        env_kwargs: Extra env keyword arguments.

    Returns:
        ``(result entry of the module's JSON schema, {seed: record} for keep)``.
    """
    seeds = list(seeds)
    if stream and keep:
        raise RolloutError("stream=True keeps no records: keep must be empty")
    rows, counts, records = run_episodes(policy, scenario, seeds, mode=mode_of(vector, stream),
                                         transient=transient, env_kwargs=env_kwargs)
    name = scenario.name if isinstance(scenario, Scenario) else scenario
    result = result_entry(rows, seeds, transient, _summary(counts), policy=label,
                          policy_spec=spec, scenario=name, env_kwargs=env_kwargs or {})
    kept = {s: r for s, r in zip(seeds, records, strict=False) if s in set(keep)}
    return result, kept


def evaluate_split(policy: Policy, split: str, episodes: int, *, label: str = "",
                   spec: str = "", vector: bool = False, stream: bool = False,
                   transient: float | None = None, env_kwargs: dict[str, Any] | None = None
                   ) -> tuple[dict[str, Any], list[EpisodeRecord]]:
    """Score ``policy`` on the first ``episodes`` fixed scenarios of ``split``.

    Episode ``i`` runs :func:`~maglev_gym.scenarios.fixed_split` ``(split, episodes)[i]``
    reset with seed ``i`` (with ``vector``/``stream``: all in one vector run, one
    scenario per sub-env; the same figures).

    Returns:
        ``(one result entry named "split:<split>", the records in episode order; empty
        when streaming)``.
    """
    seeds = list(range(episodes))
    rows, counts, records = run_episodes(policy, fixed_split(split, episodes), seeds,
                                         mode=mode_of(vector, stream), transient=transient,
                                         env_kwargs=env_kwargs)
    return result_entry(rows, seeds, transient, _summary(counts), policy=label,
                        policy_spec=spec, scenario=f"split:{split}",
                        env_kwargs=env_kwargs or {}), records


# --------------------------------------------------------------------- output
_DISPLAY: dict[str, tuple[str, float]] = {
    "gap_rms": ("mm", 1e3), "gap_peak": ("mm", 1e3), "detection_delay": ("ms", 1e3),
    "settling_time": ("s", 1.0),
}


def _head(key: str) -> str:
    unit = _DISPLAY.get(key, (METRIC_UNITS.get(key, "-"), 1.0))[0]
    return key if unit == "-" else f"{key} [{unit}]"


def _fmt(key: str, value: Any) -> str:
    """A table cell: ``-`` for a figure that does not exist (None / NaN / never settled)."""
    if value is None:
        return "-"
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        if math.isinf(value):
            return "never" if key == "settling_time" else "-"
        value *= _DISPLAY.get(key, ("", 1.0))[1]
        if key in ("survived", "isolation_correct"):
            return f"{value:.2f}"
        return f"{value:.4g}"
    return str(value)


TABLE_WIDTH = 100
"""Characters the default table fits in (``--wide``: every column)."""

_PRIORITY = ("survived", "episode_return", "zddot_rms", "gap_peak", "u_peak", "detection_delay",
             "isolation_correct", "false_alarms", "settling_time", "gap_rms", "i_rms",
             "duration")

LEGEND = "'-': does not exist; 'never': never settled; n: episodes; 'x (k)': mean of k of them"


def _cell(key: str, metrics: dict[str, Any]) -> str:
    """``_fmt`` of a mean, with ``(n)`` when fewer than all episodes stand behind it."""
    text = _fmt(key, metrics.get(key))
    n = metrics.get("n_per_figure", {}).get(key)
    if text != "-" and n is not None and n < metrics["n_seeds"]:
        text += f" ({n})"
    return text


def format_table(results: Sequence[dict[str, Any]], width: int | None = TABLE_WIDTH) -> str:
    """Plain-text table: one row per result, columns scenario, policy, metric means (units),
    ``n`` (the result's episodes); ``mean (n)`` where only ``n`` of them stand behind a
    mean (the rest lost before the figure's window, or without the figure).

    Args:
        results: Result entries (module docstring).
        width: Fit the table in this many characters, keeping the most important
            metrics first (:data:`_PRIORITY`); ``None``: every metric.
    """
    keys = [k for k in _PRIORITY if k in METRIC_KEYS] + [k for k in METRIC_KEYS
                                                        if k not in _PRIORITY]

    def build(chosen: Sequence[str]) -> tuple[list[str], list[list[str]], list[int]]:
        head = ["scenario", "policy"] + [_head(k) for k in chosen] + ["n"]
        rows = [[r["scenario"], r["policy"]]
                + [_cell(k, r["metrics"]) for k in chosen]
                + [str(r["metrics"]["n_seeds"])] for r in results]
        widths = [max(len(h), *(len(row[i]) for row in rows)) if rows else len(h)
                  for i, h in enumerate(head)]
        return head, rows, widths

    chosen = list(keys)
    head, rows, widths = build(chosen)
    while width is not None and len(chosen) > 1 and sum(widths) + 2 * (len(widths) - 1) > width:
        chosen.pop()
        head, rows, widths = build(chosen)

    def line(cells: list[str]) -> str:
        return "  ".join(c.ljust(w) if i < 2 else c.rjust(w)
                         for i, (c, w) in enumerate(zip(cells, widths, strict=True)))

    out = [line(head), line(["-" * w for w in widths])] + [line(r) for r in rows]
    hidden = len(keys) - len(chosen)
    out.append(LEGEND)
    if hidden:
        out.append(f"--wide: {hidden} more columns")
    return "\n".join(out)


# ------------------------------------------------------------------------ CLI
def _parser(prog: str = "python -m maglev_gym.evaluate") -> argparse.ArgumentParser:
    schemes = ", ".join(repr(u) for u in registered_schemes().values())
    p = argparse.ArgumentParser(
        prog=prog,
        description="Score policies on maglev-gym scenarios (catalogue, scenario files or a "
                    "sampler split).",
    )
    p.add_argument("--policy", "--controller", dest="policy", action="append", required=True,
                   metavar="SPEC",
                   help=f"registered name {registered_policies()}, a scheme ({schemes}) or a "
                        "policy file (e.g. a controller JSON); repeat to compare")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--scenario", action="append", metavar="NAME|all|PATH",
                     help="catalogue scenario, 'all' (catalogue order) or a scenario JSON "
                          "file; repeatable")
    src.add_argument("--split", choices=SPLITS,
                     help="score on the split's fixed scenarios instead (with --episodes; "
                          "'ood': the off-distribution generalisation test)")
    p.add_argument("--episodes", type=int, default=None, metavar="N",
                   help="episodes of --split (default 20)")
    p.add_argument("--seeds", type=int, default=3, metavar="N",
                   help="per --scenario: episodes with seeds 0..N-1 (default 3)")
    p.add_argument("--json", metavar="PATH", help="write results as JSON (atomic)")
    p.add_argument("--plots", metavar="DIR", help="write PNG plots into DIR")
    p.add_argument("--vector", action="store_true",
                   help="run a scenario's seeds (or the split's episodes) together on the "
                        "native vector env")
    p.add_argument("--stream", action="store_true",
                   help="like --vector but keep no traces (memory independent of episode "
                        "length; same figures; no --plots)")
    p.add_argument("--noiseless", action="store_true",
                   help="set every sensor's noise std to 0")
    p.add_argument("--transient", type=float, default=None, metavar="T",
                   help=f"start-up transient [s] excluded from RMS figures (default {TRANSIENT})")
    p.add_argument("--wide", action="store_true",
                   help=f"print every metric column (default: the table fits {TABLE_WIDTH} "
                        "characters, the most important metrics first)")
    add_sweep_arguments(p)
    return p


def _episode_lengths(args: Any, scenarios: Sequence[Scenario]) -> list[tuple[str, float]]:
    """``(name, full episode length [s])`` of what the command line runs: a
    scenario's duration, else the registered time limit (5000 steps of 1 ms)."""
    from maglev_gym.scenarios import EPISODE_DURATION

    if args.split:
        return [(f"the {args.split} split", EPISODE_DURATION)]
    return [(sc.name, sc.duration if sc.duration is not None else 5.0) for sc in scenarios]


def resolve_scenarios(names: Sequence[str]) -> list[Scenario]:
    """Scenarios from catalogue names, ``all`` and scenario JSON file paths (no duplicates).

    Raises:
        ScenarioError: an unknown name (the message lists the catalogue) or a bad file.
    """
    out: list[Scenario] = []
    for name in names:
        path = Path(name)
        if name != "all" and name not in list_scenarios() and (
                path.suffix.lower() == ".json" or path.is_file()):
            if not path.is_file():
                raise ScenarioError(f"scenario file {name!r} does not exist")
            found = [Scenario.from_dict(read_json_object(path, "scenario file", ScenarioError))]
        elif name == "all":
            found = [get_scenario(s) for s in list_scenarios()]
        elif name in list_scenarios():
            found = [get_scenario(name)]
        else:
            raise ScenarioError(
                f"unknown scenario {name!r}; the catalogue has {list_scenarios()} "
                "(or give 'all' or the path of a scenario JSON file)")
        for sc in found:
            if all(sc.name != o.name for o in out):
                out.append(sc)
    return out


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def make_policies(specs: Sequence[str], parser: argparse.ArgumentParser
                  ) -> dict[str, tuple[str, Policy]]:
    """``{unique label: (spec, policy)}``; a bad spec is a parser error."""
    policies: dict[str, tuple[str, Policy]] = {}
    for spec in specs:
        try:
            pol = make_policy(spec)
        except PolicyError as exc:
            parser.error(f"--policy: {exc}")
        label = policy_label(spec)
        while label in policies:
            label += "'"
        policies[label] = (spec, pol)
    return policies


def _run_jobs(jobs: list[Job], args: Any, parser: argparse.ArgumentParser, backend: Any,
              env_kwargs: dict[str, Any] | None) -> list[dict[str, Any]]:
    """The result entries of ``jobs``, run in chunks on ``backend`` (closed afterwards)."""
    vector = args.vector or args.backend == "ray"
    if args.backend == "ray" and not (args.vector or args.stream):
        _log("--backend ray: each chunk runs on the native vector env (as --vector; the "
             "same results)")
    try:
        outcomes = run_jobs(jobs, mode=mode_of(vector, args.stream), chunk_size=chunk_size_of(args),
                            transient=args.transient, env_kwargs=env_kwargs, backend=backend,
                            work_dir=args.work_dir, progress=args.progress,
                            what=f"{parser.prog} {' '.join(sys.argv[1:])}".strip())
    except SweepError as exc:
        parser.error(str(exc))
    finally:
        backend.close()
    return [result_entry(o.rows, o.job.seeds, args.transient, _summary(o.counts), **o.job.meta,
                         env_kwargs=env_kwargs or {}) for o in outcomes]


def main(argv: Sequence[str] | None = None, prog: str = "python -m maglev_gym.evaluate"
         ) -> list[dict[str, Any]]:
    """Run the CLI (module docstring); returns the result entries.

    Raises:
        SystemExit: bad arguments (unknown scenario or policy, seeds < 1), with
            the reason on stderr.
    """
    parser = _parser(prog)
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds {args.seeds}: must be an integer >= 1")
    if args.stream and args.plots:
        parser.error("--stream keeps no traces to plot: drop --plots or --stream")
    if args.episodes is not None and (args.split is None or args.episodes < 1):
        parser.error(f"--episodes {args.episodes}: needs --split and must be >= 1")
    if args.transient is not None and not (math.isfinite(args.transient)
                                           and args.transient >= 0):
        parser.error(f"--transient {args.transient}: must be a finite number >= 0")
    try:
        scenarios = resolve_scenarios(args.scenario) if args.scenario else []
    except ScenarioError as exc:
        parser.error(f"--scenario: {exc}")
    for name, length in _episode_lengths(args, scenarios):
        if args.transient is not None and args.transient > length:
            parser.error(f"--transient {args.transient:g}: longer than the episode of {name} "
                         f"({length:g} s); must lie in [0, {length:g}] s")
    policies = make_policies(args.policy, parser)
    backend = backend_from_args(args, parser)
    env_kwargs = NOISELESS if args.noiseless else None
    t_start = time.perf_counter()
    plot_cache: dict[tuple[str, str], EpisodeRecord] = {}
    if args.split:
        n = args.episodes or 20
        split = tuple(fixed_split(args.split, n))
        jobs = [Job(spec, split, tuple(range(n)), {"policy": label, "policy_spec": spec,
                                                   "scenario": f"split:{args.split}"})
                for label, (spec, _) in policies.items()]
        where = f"{n} episodes of the {args.split} split"
    else:
        seeds = tuple(range(args.seeds))
        jobs = [Job(spec, (sc,) * len(seeds), seeds, {"policy": label, "policy_spec": spec,
                                                      "scenario": sc.name})
                for sc in scenarios for label, (spec, _) in policies.items()]
        where = f"seeds 0..{args.seeds - 1}"
    note = compile_notice()
    if note:
        _log(note)
    results = _run_jobs(jobs, args, parser, backend, env_kwargs)
    print(f"Means over {where} (RMS after "
          f"{TRANSIENT if args.transient is None else args.transient:g} s"
          f"{'; noiseless sensors' if args.noiseless else ''}; '-': does not exist):")
    print(format_table(results, None if args.wide else TABLE_WIDTH))
    _log(f"total {time.perf_counter() - t_start:.1f} s")
    if args.json:
        print(f"wrote {write_json(results, args.json)}")
    if args.plots and not args.split:
        from maglev_gym.evaluation.plots import make_plots

        def get(label: str, scenario: str) -> EpisodeRecord:
            if (label, scenario) not in plot_cache:
                plot_cache[(label, scenario)] = rollout(policies[label][1], scenario, 0,
                                                        env_kwargs)
            return plot_cache[(label, scenario)]

        paths, notes = make_plots(list(policies), get, args.plots,
                                  evaluated=[sc.name for sc in scenarios])
        for note in notes:
            print(f"note: {note}")
        for p in paths:
            print(f"plot: {p}")
    return results


if __name__ == "__main__":
    main()
