"""The command line, ``python -m baselines.report`` (usage: package docstring)."""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from typing import Any

from baselines.report.build import build_report
from baselines.report.runner import (
    DEFAULT_FA_SEEDS,
    DEFAULT_SEEDS,
    FA_SEED_OFFSET,
    ReportError,
    log_progress,
)
from maglev_gym.evaluation.metrics import TRANSIENT
from maglev_gym.io import atomic_write_text, write_json
from maglev_gym.scenarios import EPISODE_DURATION

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m baselines.report",
        description="Generate the published baseline's report tables.")
    p.add_argument("--seeds", type=int, default=DEFAULT_SEEDS, metavar="N",
                   help=f"seeds 0..N-1 per scenario and controller (default {DEFAULT_SEEDS})")
    p.add_argument("--fa-seeds", type=int, default=DEFAULT_FA_SEEDS, metavar="M",
                   help=f"fresh fault-free seeds per track for the false-alarm count "
                        f"(default {DEFAULT_FA_SEEDS}, from {FA_SEED_OFFSET})")
    p.add_argument("--scenarios", nargs="+", metavar="NAME",
                   help="catalogue scenarios of the whole-catalogue table (default: all)")
    p.add_argument("--out", metavar="PATH", help="write the Markdown here (atomic)")
    p.add_argument("--json", metavar="PATH", help="write the data and config as JSON (atomic)")
    p.add_argument("--vector", action="store_true",
                   help="run the seeds together on the native vector env (faster)")
    p.add_argument("--transient", type=float, default=TRANSIENT, metavar="T",
                   help=f"start-up transient [s] excluded from RMS figures (default {TRANSIENT})")
    p.add_argument("--predict-calls", type=int, default=2000, metavar="K",
                   help="predict() calls per timing repeat (default 2000)")
    p.add_argument("--predict-repeats", type=int, default=7, metavar="R",
                   help="timing repeats (default 7)")
    return p


def main(argv: Sequence[str] | None = None) -> tuple[str, dict[str, Any]]:
    """Run the CLI (package docstring); returns ``(markdown, data)``.

    Raises:
        SystemExit: bad arguments, with the reason on stderr.
    """
    parser = _parser()
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds {args.seeds}: must be an integer >= 1")
    if args.fa_seeds < 1:
        parser.error(f"--fa-seeds {args.fa_seeds}: must be an integer >= 1")
    if not (math.isfinite(args.transient) and 0 <= args.transient < EPISODE_DURATION):
        parser.error(f"--transient {args.transient}: must be in [0, {EPISODE_DURATION:g})")
    if args.predict_calls < 1 or args.predict_repeats < 1:
        parser.error("--predict-calls and --predict-repeats must be >= 1")
    t0 = time.perf_counter()
    try:
        md, data = build_report(args.seeds, args.fa_seeds, args.scenarios, args.vector,
                                args.transient, args.predict_calls, args.predict_repeats)
    except ReportError as exc:
        parser.error(str(exc))
    data["config"]["argv"] = ["python", "-m", "baselines.report",
                              *(sys.argv[1:] if argv is None else list(argv))]
    data["config"]["wall_s"] = time.perf_counter() - t0
    print(md, end="")
    if args.out:
        print(f"wrote {atomic_write_text(args.out, md)}")
    if args.json:
        path = write_json(data, args.json)
        print(f"wrote {path}; the run's configuration (seeds, numpy/gymnasium/... versions, "
              "date, commit) is under its \"config\" key")
    else:
        print("(no --json: the run's configuration is recorded only in the JSON output)")
    log_progress(f"report done in {time.perf_counter() - t0:.1f} s")
    return md, data
