"""Side-by-side table of policies on the whole catalogue and the test split.

``python -m maglev_gym.leaderboard --policy paper --policy paper-ftc --out DIR``
writes ``DIR/leaderboard.md`` and ``DIR/leaderboard.json`` (atomically); with
``--html`` also ``DIR/index.html``, a page readable offline
(:mod:`maglev_gym.evaluation.html`). Every
method, classical or learned, is scored by the same loop
(:func:`maglev_gym.evaluation.evaluate.evaluate`) and metrics, on the same
scenarios and seeds:

* **catalogue**: every catalogue scenario with seeds ``0 .. S-1`` (``--seeds``);
* **test split**: the test split's first ``E`` fixed scenarios (``--episodes``),
  episode ``i`` with seed ``i``.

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
does not exist (no detector, no faulty episode).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from maglev_gym.evaluation.chunks import Job, JobOutcome, run_jobs
from maglev_gym.evaluation.classification import ClassificationCounts
from maglev_gym.evaluation.columns import COLUMNS
from maglev_gym.evaluation.evaluate import make_policies
from maglev_gym.evaluation.metrics import confidence_intervals
from maglev_gym.io import atomic_write_text, write_json
from maglev_gym.numba_cache import compile_notice
from maglev_gym.provenance import git_commit, package_versions
from maglev_gym.scenarios import fixed_split, get_scenario, list_scenarios
from maglev_gym.sweeps import Backend, SweepError
from maglev_gym.sweeps.cli import add_sweep_arguments, backend_from_args, chunk_size_of

__all__ = ["COLUMNS", "leaderboard", "format_markdown", "format_terminal", "main"]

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
                work_dir: str | Path | None = None, progress: bool = False) -> dict[str, Any]:
    """Score every policy on the catalogue and the test split (module docstring).

    All policies' episodes run as one sweep of chunks (``chunk_size`` episodes each;
    ``None``: a policy's scenario or split per chunk) on ``backend``
    (:func:`maglev_gym.evaluation.chunks.run_jobs`; resumable from ``work_dir``); the
    board is the same for every backend and chunk size.
    """
    parser = parser or argparse.ArgumentParser()
    policies = make_policies(specs, parser)
    log = log or (lambda msg: None)
    seed_list = list(range(seeds))
    names = list_scenarios()
    test_split = tuple(fixed_split("test", episodes))
    jobs: list[Job] = []
    for label, (spec, _) in policies.items():
        jobs += [Job(spec, (get_scenario(n),) * seeds, tuple(seed_list), {"label": label})
                 for n in names]
        jobs.append(Job(spec, test_split, tuple(range(episodes)), {"label": label}))
    t0 = time.perf_counter()
    outcomes = run_jobs(jobs, mode="vector" if vector else "single", chunk_size=chunk_size,
                        episode_counts=True, backend=backend, work_dir=work_dir,
                        progress=progress, what=f"leaderboard {list(specs)} {seeds} {episodes}")
    log(f"{len(policies)} policies x (catalogue {len(names)} x {seeds} seeds + test split "
        f"{episodes} episodes) in {time.perf_counter() - t0:.1f} s")
    catalogue, test = [], []
    per = len(names) + 1
    for p, label in enumerate(policies):
        mine = outcomes[p * per:(p + 1) * per]
        catalogue.append({**_part(label, mine[:-1]),
                          "per_scenario": _per_scenario(names, mine[:-1])})
        test.append(_part(label, mine[-1:]))
    return {"policies": list(policies), "specs": [s for s, _ in policies.values()],
            "cards": {label: _card(pol) for label, (_, pol) in policies.items()},
            "provenance": {"versions": package_versions(), "commit": git_commit()},
            "seeds": seed_list, "test_episodes": episodes,
            "catalogue_scenarios": names, "catalogue": catalogue, "test": test}


def _cell(fig: dict[str, Any] | None, scale: float) -> str:
    if fig is None or fig["mean"] is None or (isinstance(fig["mean"], float)
                                              and math.isnan(fig["mean"])):
        return "-"
    m, lo, hi = (fig[k] * scale if isinstance(fig[k], (int, float)) else fig[k]
                 for k in ("mean", "low", "high"))
    if not math.isfinite(m):
        return "-"
    return f"{m:.3g} [{lo:.3g}, {hi:.3g}]"


def format_markdown(board: dict[str, Any]) -> str:
    """The two tables (catalogue, test split) as Markdown."""
    out = []
    for part, title in (("catalogue", f"Whole catalogue ({len(board['catalogue_scenarios'])} "
                                      f"scenarios x {len(board['seeds'])} seeds)"),
                        ("test", f"Test split ({board['test_episodes']} episodes)")):
        head = ["policy"] + [h for _, h, _ in COLUMNS] + ["missed detections"]
        lines = [f"### {title}", "", "Mean [95 % CI] across episodes; `-`: does not exist.", "",
                 "| " + " | ".join(head) + " |", "| --- |" + " ---: |" * (len(head) - 1)]
        for row in board[part]:
            figs = row["figures"]
            cls = row["classification"]
            missed = "-" if cls is None else (f"{cls['detection_delay']['missed']} / "
                                              f"{cls['detection_delay']['episodes']}")
            cells = [f"`{row['policy']}`"] + [_cell(figs.get(k), sc) for k, _, sc in COLUMNS]
            lines.append("| " + " | ".join(cells + [missed]) + " |")
        out.append("\n".join(lines))
    return "\n\n".join(out) + "\n"


_TERMINAL = (("survived", "survived", 1.0), ("zddot_rms", "zddot [m/s²]", 1.0),
             ("gap_peak", "gap_peak [mm]", 1e3), ("u_peak", "u_peak [V]", 1.0),
             ("detection_delay", "delay [ms]", 1e3), ("isolation_correct", "isolated ok", 1.0))


def _line(cells: Sequence[str], widths: Sequence[int]) -> str:
    return "  ".join(x.ljust(widths[i]) if i == 0 else x.rjust(widths[i])
                     for i, x in enumerate(cells))


def format_terminal(board: dict[str, Any]) -> str:
    """The two parts as narrow plain-text tables of means (under 100 characters)."""
    out = []
    for part, title in (("catalogue", "catalogue"), ("test", "test split")):
        head = ["policy"] + [h for _, h, _ in _TERMINAL] + ["n"]
        rows = []
        for row in board[part]:
            figs = row["figures"]
            cells = [row["policy"]]
            for k, _, sc in _TERMINAL:
                f = figs.get(k)
                m = None if f is None else f.get("mean")
                ok = isinstance(m, (int, float)) and math.isfinite(m)
                cells.append(f"{m * sc:.3g}" if ok else "-")
            rows.append(cells + [str(row["episodes"])])
        w = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
        out += [f"{title}: means over n episodes", *(_line(c, w) for c in
                                                      [head, ["-" * x for x in w], *rows]), ""]
    out.append("'-': does not exist; n: episodes; CIs and every column: --wide or "
               "leaderboard.md")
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
    backend = backend_from_args(args, p)
    note = compile_notice()
    if note:
        print(note, file=sys.stderr, flush=True)
    try:
        board = leaderboard(args.policy, args.seeds, args.episodes, parser=p,
                            log=lambda m: print(m, file=sys.stderr, flush=True),
                            backend=backend, chunk_size=chunk_size_of(args),
                            work_dir=args.work_dir, progress=args.progress)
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
    print(md if args.wide else format_terminal(board))
    print(f"wrote {out / 'leaderboard.md'} and {out / 'leaderboard.json'}")
    if args.html:
        from maglev_gym.evaluation.html import write_html

        print(f"wrote {write_html(board, out / 'index.html')}")
    return board


if __name__ == "__main__":
    main()
