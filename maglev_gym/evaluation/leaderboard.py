"""Side-by-side table of policies on the whole catalogue, the test split and the ood split.

``python -m maglev_gym.leaderboard --policy paper --policy paper-ftc --out DIR``
writes ``DIR/leaderboard.md`` and ``DIR/leaderboard.json`` (atomically); with
``--html`` also ``DIR/index.html``, a page readable offline
(:mod:`maglev_gym.evaluation.html`). Every
method, classical or learned, is scored by the same loop
(:func:`maglev_gym.evaluation.evaluate.evaluate`) and metrics, on the same
scenarios and seeds:

* **catalogue**: every catalogue scenario with seeds ``0 .. S-1`` (``--seeds``);
* **test split**: the test split's first ``E`` fixed scenarios (``--episodes``),
  episode ``i`` with seed ``i``;
* **ood split**: the same for the off-distribution split (``--ood-episodes``,
  default ``E``), the generalisation test (:mod:`maglev_gym.scenarios`).

**References** (policies registered as references,
:func:`~maglev_gym.evaluation.registry.is_reference`, e.g. ``oracle-ftc``) are listed
in rows of their own below the methods and are never ranked.

**Normalised scores** (:mod:`maglev_gym.evaluation.aggregates`): per part, for
``survived`` and ``episode_return``, each policy's score per task (catalogue
scenario; split scenario family) on the scale ``--low`` = 0 (default ``paper``) to
``--high`` = 1 (default ``oracle-ftc``), its IQM over tasks with a stratified-bootstrap
95 % CI, and the probability of improvement over ``--baseline`` (default
``paper-ftc``). The three are run if not among ``--policy`` (listed as ``added``).
Tasks on which the two references do not differ are left out and listed.
Performance profiles: ``DIR/profile-<part>-<figure>.png``.

``--backend serial|ray``, ``--address``, ``--chunk-size``, ``--work-dir``, ``--no-progress``
as ``python -m maglev_gym.evaluate`` (one sweep of chunks over every policy; the same
board on every backend; ``docs/scaling.md``).

Figures per policy and part, each the mean over the part's episodes with its
95 % confidence interval across episodes (Wilson for fractions, Student-t for
means; :func:`maglev_gym.evaluation.metrics.confidence_intervals`):
``survived`` (fraction of episodes), ``zddot_rms``, ``gap_peak``, ``u_peak``;
and for a policy with a detector ``detection_delay`` (faulty episodes where it
detected; how many it missed is listed), ``false_alarms`` per episode,
``isolation_correct``, and the per-step ``detection_rate``, ``false_alarm_rate``
and ``correct_diagnosis_rate`` (:mod:`maglev_gym.evaluation.classification`),
whose CIs are across episodes of the per-episode rates. ``-`` where a figure
does not exist (no detector, no faulty episode); ``mean (n)`` where only ``n`` of the
part's episodes stand behind a figure (the others never reached its window, e.g. lost
before the fault's onset). The "trained by" column is each policy's ``trained_by``
(:func:`maglev_gym.evaluation.interfaces.trained_by`: what produced its parameters, from
its model card or design file).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from maglev_gym.evaluation.aggregates import (
    PROFILE_TAUS,
    plot_performance_profiles,
    scenario_family,
    score_summary,
)
from maglev_gym.evaluation.chunks import Job, JobOutcome, run_jobs
from maglev_gym.evaluation.classification import ClassificationCounts
from maglev_gym.evaluation.columns import COLUMNS
from maglev_gym.evaluation.evaluate import make_policies
from maglev_gym.evaluation.interfaces import trained_by
from maglev_gym.evaluation.metrics import confidence_intervals
from maglev_gym.evaluation.registry import is_reference
from maglev_gym.io import atomic_write_text, write_json
from maglev_gym.numba_cache import compile_notice
from maglev_gym.provenance import git_commit, package_versions
from maglev_gym.scenarios import fixed_split, get_scenario, list_scenarios
from maglev_gym.sweeps import Backend, SweepError
from maglev_gym.sweeps.cli import add_sweep_arguments, backend_from_args, chunk_size_of

__all__ = ["COLUMNS", "PARTS", "SCORED", "leaderboard", "format_markdown", "format_scores",
           "format_terminal", "write_profiles", "main"]

PARTS: tuple[str, ...] = ("catalogue", "test", "ood")
"""The board's parts, in order."""
SCORED: tuple[str, ...] = ("survived", "episode_return")
"""Figures given as normalised scores."""

_STEP_KEYS = ("detection_rate", "false_alarm_rate", "correct_diagnosis_rate")


def _part(label: str, outcomes: list[JobOutcome]) -> dict[str, Any]:
    """Figures with CIs across the part's episodes, and the pooled classification."""
    rows: list[dict[str, Any]] = []
    pooled: ClassificationCounts | None = None
    for out in outcomes:
        for one, ps in zip(out.episode_counts, out.rows, strict=True):
            row = {k: ps[k] for k, _, _ in COLUMNS if k in ps}
            row.update({k: None for k in _STEP_KEYS})
            if one is not None:
                row.update({k: one.summary()["overall"][k] for k in _STEP_KEYS})
                if pooled is None:
                    pooled = ClassificationCounts(one.sensor_names)
                pooled.merge(one)
            rows.append(row)
    # rates where they are undefined (NaN) are left out of their mean, not counted as 0;
    # fractions' intervals stay within [0, 1]
    figs = confidence_intervals(rows)
    for k in _STEP_KEYS:
        if figs.get(k) is not None:
            figs[k]["low"] = max(0.0, figs[k]["low"])
            figs[k]["high"] = min(1.0, figs[k]["high"])
    return {"policy": label, "episodes": len(rows), "figures": figs,
            "classification": None if pooled is None else pooled.summary()}


def _task_figures(outcomes: list[JobOutcome], split: bool) -> dict[str, dict[str, list]]:
    """``{figure: {task: per-episode values}}`` of one policy's part (catalogue: a task
    per scenario; split: per scenario family)."""
    out: dict[str, dict[str, list]] = {k: {} for k in SCORED}
    for o in outcomes:
        for sc, row in zip(o.job.scenarios, o.rows, strict=True):
            task = scenario_family(sc) if split else sc.name
            for k in SCORED:
                out[k].setdefault(task, []).append(float(row[k]))
    return out


def _scores(figs: dict[str, dict[str, dict[str, dict[str, list]]]], low: str, high: str,
            baseline: str | None) -> dict[str, Any]:
    """``{part: {figure: score_summary}}`` from ``{part: {label: {figure: {task: [..]}}}}``."""
    return {part: {k: score_summary({lab: f[k] for lab, f in by_label.items()}, low, high,
                                    baseline) for k in SCORED}
            for part, by_label in figs.items()}


def _per_scenario(names: Sequence[str], outcomes: list[JobOutcome]) -> dict[str, Any]:
    """``{scenario: {"survived": fraction, "zddot_rms": mean, "n": episodes}}`` (catalogue)."""
    out = {}
    for name, o in zip(names, outcomes, strict=True):
        surv = [float(r["survived"]) for r in o.rows]
        ride = [r["zddot_rms"] for r in o.rows
                if r.get("zddot_rms") is not None and math.isfinite(r["zddot_rms"])]
        out[name] = {"survived": sum(surv) / len(surv) if surv else None,
                     "zddot_rms": sum(ride) / len(ride) if ride else None, "n": len(surv)}
    return out


def _card(policy: Any) -> dict[str, Any] | None:
    """The policy's model card (its optional ``card`` attribute: what trained it, command,
    seeds, versions), or ``None``."""
    card = getattr(policy, "card", None)
    return dict(card) if isinstance(card, dict) else None


def leaderboard(specs: Sequence[str], seeds: int = 5, episodes: int = 20, vector: bool = True,
                parser: argparse.ArgumentParser | None = None, log=None, *,
                backend: str | Backend = "serial", chunk_size: int | None = None,
                work_dir: str | Path | None = None, progress: bool = False,
                ood_episodes: int | None = None, low: str | None = "paper",
                high: str = "oracle-ftc", baseline: str | None = "paper-ftc"
                ) -> dict[str, Any]:
    """Score every policy on the catalogue, the test and the ood split (module docstring).

    All policies' episodes run as one sweep of chunks (``chunk_size`` episodes each;
    ``None``: a policy's scenario or split per chunk) on ``backend``
    (:func:`maglev_gym.evaluation.chunks.run_jobs`; resumable from ``work_dir``); the
    board is the same for every backend and chunk size.

    Args:
        ood_episodes: Episodes of the ood split (default ``episodes``).
        low, high: The references of the normalised score (0 and 1); ``low=None``:
            no normalised scores. Run if not among ``specs``.
        baseline: The probability of improvement is over it (``None``: none).
    """
    parser = parser or argparse.ArgumentParser()
    given = list(specs)
    extra = [s for s in (low, high, baseline) if low is not None and s is not None
             and s not in given]
    extra = list(dict.fromkeys(extra))
    policies = make_policies(given + extra, parser)
    log = log or (lambda msg: None)
    ood_n = episodes if ood_episodes is None else ood_episodes
    seed_list = list(range(seeds))
    names = list_scenarios()
    splits = {"test": tuple(fixed_split("test", episodes)),
              "ood": tuple(fixed_split("ood", ood_n))}
    jobs: list[Job] = []
    for label, (spec, _) in policies.items():
        jobs += [Job(spec, (get_scenario(n),) * seeds, tuple(seed_list), {"label": label})
                 for n in names]
        jobs += [Job(spec, sc, tuple(range(len(sc))), {"label": label})
                 for sc in splits.values()]
    t0 = time.perf_counter()
    outcomes = run_jobs(jobs, mode="vector" if vector else "single", chunk_size=chunk_size,
                        episode_counts=True, backend=backend, work_dir=work_dir,
                        progress=progress,
                        what=f"leaderboard {given + extra} {seeds} {episodes} {ood_n}")
    log(f"{len(policies)} policies x (catalogue {len(names)} x {seeds} seeds + test split "
        f"{episodes} + ood split {ood_n} episodes) in {time.perf_counter() - t0:.1f} s")
    board: dict[str, Any] = {part: [] for part in PARTS}
    figs: dict[str, dict[str, Any]] = {part: {} for part in PARTS}
    per = len(names) + len(splits)
    labels = {spec: label for label, (spec, _) in policies.items()}
    for p, (label, (spec, pol)) in enumerate(policies.items()):
        mine = outcomes[p * per:(p + 1) * per]
        groups = {"catalogue": mine[:len(names)], "test": mine[len(names):len(names) + 1],
                  "ood": mine[len(names) + 1:]}
        for part, outs in groups.items():
            row = _part(label, outs)
            row["reference"] = is_reference(spec)
            row["trained_by"] = trained_by(pol)
            if part == "catalogue":
                row["per_scenario"] = _per_scenario(names, outs)
            board[part].append(row)
            figs[part][label] = _task_figures(outs, split=part != "catalogue")
    scores = None
    if low is not None:
        scores = _scores(figs, labels[low], labels[high],
                         None if baseline is None else labels[baseline])
    return {"policies": list(policies)[:len(given)],
            "specs": given, "added": [labels[s] for s in extra],
            "references": [lab for lab, (s, _) in policies.items() if is_reference(s)],
            "cards": {label: _card(pol) for label, (_, pol) in policies.items()},
            "provenance": {"versions": package_versions(), "commit": git_commit()},
            "seeds": seed_list, "test_episodes": episodes, "ood_episodes": ood_n,
            "catalogue_scenarios": names, **board, "scores": scores}


def _cell(fig: dict[str, Any] | None, scale: float, episodes: int) -> str:
    """``mean [low, high]``, with ``(n)`` when only ``n`` of the part's ``episodes``
    stand behind the figure; ``-`` where it does not exist."""
    if fig is None or fig["mean"] is None or (isinstance(fig["mean"], float)
                                              and math.isnan(fig["mean"])):
        return "-"
    m, lo, hi = (fig[k] * scale if isinstance(fig[k], (int, float)) else fig[k]
                 for k in ("mean", "low", "high"))
    if not math.isfinite(m):
        return "-"
    n = fig.get("n")
    return f"{m:.3g} [{lo:.3g}, {hi:.3g}]" + (f" ({n})" if n is not None and n < episodes
                                              else "")


_TITLES = {"catalogue": "Whole catalogue", "test": "Test split",
           "ood": "Ood split (off-distribution generalisation test)"}


def _part_title(board: dict[str, Any], part: str) -> str:
    if part == "catalogue":
        return (f"{_TITLES[part]} ({len(board['catalogue_scenarios'])} scenarios x "
                f"{len(board['seeds'])} seeds)")
    n = board["test_episodes"] if part == "test" else board.get("ood_episodes")
    return f"{_TITLES[part]} ({n} episodes)"


def _ordered(rows: list[dict[str, Any]]) -> list[dict[str, Any] | None]:
    """Methods, then (after a ``None`` separator) the references."""
    methods = [r for r in rows if not r.get("reference")]
    refs = [r for r in rows if r.get("reference")]
    return methods + ([None] + refs if refs else [])


def format_markdown(board: dict[str, Any]) -> str:
    """The tables (catalogue, test split, ood split; normalised scores) as Markdown."""
    out = []
    for part in (p for p in PARTS if p in board):
        head = ["policy", "trained by"] + [h for _, h, _ in COLUMNS] + ["missed detections"]
        lines = [f"### {_part_title(board, part)}", "",
                 "Mean [95 % CI] across episodes, `(n)` where only n episodes stand behind it "
                 "(the others never reached the figure's window); `-`: does not exist; "
                 "references (not ranked) below the methods.", "",
                 "| " + " | ".join(head) + " |", "| --- |" + " ---: |" * (len(head) - 1)]
        for row in _ordered(board[part]):
            if row is None:
                lines.append("| *references* |" + " |" * (len(head) - 1))
                continue
            figs = row["figures"]
            cls = row["classification"]
            missed = "-" if cls is None else (f"{cls['detection_delay']['missed']} / "
                                              f"{cls['detection_delay']['episodes']}")
            cells = [f"`{row['policy']}`", row.get("trained_by", "not stated")] + [
                _cell(figs.get(k), sc, row["episodes"]) for k, _, sc in COLUMNS]
            lines.append("| " + " | ".join(cells + [missed]) + " |")
        out.append("\n".join(lines))
    if board.get("scores"):
        out.append(format_scores(board))
    return "\n\n".join(out) + "\n"


def _ci(est: Any, lo: Any, hi: Any) -> str:
    if est is None:
        return "-"
    return f"{est:.3f} [{lo:.3f}, {hi:.3f}]"


def format_scores(board: dict[str, Any]) -> str:
    """The normalised-score table (module docstring) as Markdown."""
    scores = board["scores"]
    parts = [p for p in PARTS if p in scores]
    any_sum = scores[parts[0]][SCORED[0]]
    low, high, base = any_sum["low"], any_sum["high"], any_sum["baseline"]
    head = ["policy"]
    for k in SCORED:
        head += [f"{k}: {p} IQM [95 % CI]" for p in parts]
    if base is not None:
        head += [f"P(survived > {base}): {p}" for p in parts]
    lines = ["### Normalised scores", "",
             f"Per task (catalogue scenario; split scenario family) `{low}` = 0, `{high}` = 1; "
             "interquartile mean over tasks with a stratified-bootstrap 95 % CI, and the "
             "plain mean over tasks (the IQM trims the best and worst quarter of tasks); "
             f"probability of improvement over `{base}` (survival) with its CI. "
             "Tasks where the references do not differ are left out (below).", "",
             "| " + " | ".join(head) + " |", "| --- |" + " ---: |" * (len(head) - 1)]
    rows = _ordered(board[parts[0]])
    for row in rows:
        if row is None:
            lines.append("| *references* |" + " |" * (len(head) - 1))
            continue
        lab = row["policy"]
        cells = [f"`{lab}`"]
        for k in SCORED:
            for p in parts:
                e = scores[p][k]["policies"][lab]
                cells.append(_ci(e["iqm"], e["low"], e["high"])
                             + f"; mean {e['mean']['estimate']:.3f} ({e['tasks']} tasks)"
                             if e["iqm"] is not None else "-")
        if base is not None:
            for p in parts:
                pi = scores[p][SCORED[0]]["policies"][lab]["p_improvement"]
                cells.append("-" if pi is None or row.get("reference")
                             else _ci(pi["estimate"], pi["low"], pi["high"]))
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Left out (the references do not differ):", ""]
    for p in parts:
        for k in SCORED:
            left = scores[p][k]["left_out"]
            names = ", ".join(f"`{t}`" for t in left) if left else "none"
            lines.append(f"* {p}, {k}: {names}")
    return "\n".join(lines)


def write_profiles(board: dict[str, Any], out: Path) -> list[Path]:
    """``out/profile-<part>-<figure>.png``: every policy's performance profile."""

    paths = []
    for part, by_fig in (board.get("scores") or {}).items():
        for k, summ in by_fig.items():
            profiles = {lab: list(e["task_scores"].values())
                        for lab, e in summ["policies"].items() if e["task_scores"]}
            if not profiles:
                continue
            paths.append(plot_performance_profiles(
                profiles, PROFILE_TAUS, out / f"profile-{part}-{k}.png",
                title=f"{_TITLES[part]}: normalised {k}",
                xlabel=f"normalised score tau (0: {summ['low']}, 1: {summ['high']})"))
    return paths


_TERMINAL = (("survived", "survived", 1.0), ("zddot_rms", "zddot [m/s²]", 1.0),
             ("gap_peak", "gap_peak [mm]", 1e3), ("u_peak", "u_peak [V]", 1.0),
             ("detection_delay", "delay [ms]", 1e3), ("isolation_correct", "isolated ok", 1.0))


def _line(cells: Sequence[str], widths: Sequence[int]) -> str:
    return "  ".join(x.ljust(widths[i]) if i == 0 else x.rjust(widths[i])
                     for i, x in enumerate(cells))


def format_terminal(board: dict[str, Any]) -> str:
    """The parts as narrow plain-text tables of means (under 100 characters); references
    (never ranked) after the methods, marked ``(ref)``."""
    out = []
    titles = {"catalogue": "catalogue", "test": "test split", "ood": "ood split"}
    for part in (p for p in PARTS if p in board):
        title = titles[part]
        head = ["policy"] + [h for _, h, _ in _TERMINAL] + ["n"]
        rows = []
        for row in (r for r in _ordered(board[part]) if r is not None):
            figs = row["figures"]
            cells = [row["policy"] + (" (ref)" if row.get("reference") else "")]
            for k, _, sc in _TERMINAL:
                f = figs.get(k)
                m = None if f is None else f.get("mean")
                ok = isinstance(m, (int, float)) and math.isfinite(m)
                n = None if f is None else f.get("n")
                few = ok and n is not None and n < row["episodes"]
                cells.append((f"{m * sc:.3g}" if ok else "-") + (f" ({n})" if few else ""))
            rows.append(cells + [str(row["episodes"])])
        w = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
        out += [f"{title}: means over n episodes", *(_line(c, w) for c in
                                                      [head, ["-" * x for x in w], *rows]), ""]
    out.append("'-': does not exist; n: episodes; 'x (k)': mean of k of them; CIs and every "
               "column: --wide")
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """``python -m maglev_gym.leaderboard`` (module docstring)."""
    p = argparse.ArgumentParser(prog="python -m maglev_gym.leaderboard",
                                description="Side-by-side table of policies on the catalogue "
                                            "and the test split.")
    p.add_argument("--policy", action="append", required=True, metavar="SPEC",
                   help="policy spec (as python -m maglev_gym.evaluate); repeat")
    p.add_argument("--out", required=True, metavar="DIR", help="write leaderboard.md/.json here")
    p.add_argument("--seeds", type=int, default=5, metavar="N", help="catalogue seeds (5)")
    p.add_argument("--episodes", type=int, default=20, metavar="N", help="test episodes (20)")
    p.add_argument("--ood-episodes", type=int, default=None, metavar="N",
                   help="ood-split episodes (default: --episodes)")
    p.add_argument("--low", default="paper", metavar="SPEC",
                   help="reference scored 0 by the normalised score (default paper)")
    p.add_argument("--high", default="oracle-ftc", metavar="SPEC",
                   help="reference scored 1 (default oracle-ftc)")
    p.add_argument("--baseline", default="paper-ftc", metavar="SPEC",
                   help="probability of improvement over it (default paper-ftc)")
    p.add_argument("--no-scores", action="store_true",
                   help="no normalised scores (runs only the given policies)")
    p.add_argument("--wide", action="store_true",
                   help="print the full Markdown tables with CIs (default: narrow tables of "
                        "means)")
    p.add_argument("--html", action="store_true",
                   help="also write DIR/index.html: tables, survival heat map, time traces, "
                        "model cards; readable offline")
    add_sweep_arguments(p)
    args = p.parse_args(argv)
    if args.html:
        from maglev_gym.evaluation.html import HtmlTargetError, check_html_target

        try:
            check_html_target(Path(args.out))
        except HtmlTargetError as exc:
            p.error(f"--html: {exc}")
    if args.seeds < 1 or args.episodes < 1:
        p.error(f"--seeds {args.seeds} / --episodes {args.episodes}: must be >= 1")
    if args.ood_episodes is not None and args.ood_episodes < 1:
        p.error(f"--ood-episodes {args.ood_episodes}: must be >= 1")
    backend = backend_from_args(args, p)
    note = compile_notice()
    if note:
        print(note, file=sys.stderr, flush=True)
    try:
        board = leaderboard(args.policy, args.seeds, args.episodes, parser=p,
                            log=lambda m: print(m, file=sys.stderr, flush=True),
                            backend=backend, chunk_size=chunk_size_of(args),
                            work_dir=args.work_dir, progress=args.progress,
                            ood_episodes=args.ood_episodes,
                            low=None if args.no_scores else args.low, high=args.high,
                            baseline=args.baseline)
    except SweepError as exc:
        p.error(str(exc))
    finally:
        backend.close()
    md = format_markdown(board)
    out = Path(args.out)
    atomic_write_text(out / "leaderboard.md", md)
    board["provenance"]["command"] = " ".join([p.prog, *(argv if argv is not None
                                                          else sys.argv[1:])])
    write_json(board, out / "leaderboard.json")
    for path in write_profiles(board, out):
        print(f"plot: {path}")
    print(md if args.wide else format_terminal(board))
    print(f"wrote {out / 'leaderboard.md'} and {out / 'leaderboard.json'}")
    if args.html:
        from maglev_gym.evaluation.html import write_html

        print(f"wrote {write_html(board, out / 'index.html')}")
    return board


if __name__ == "__main__":
    main()
