"""Speed figures: one JSON result per benchmark run, and the table rendered from them.

Every speed benchmark in ``benchmarks/`` measures each figure beside its anchor in
the same run, prints the ratio and writes its figures with :func:`write` to
``benchmarks/results/<benchmark>.json`` (``--result PATH`` elsewhere, ``--result ''``
not at all). ``python benchmarks/speed_results.py`` renders ``docs/speed.md`` from
those files (``--check``: fail if the committed page differs from what they give).
Nobody edits the table by hand.

A figure is a dict: ``figure`` (what), ``value`` and ``unit``, ``anchor`` (what it is
compared with) and ``anchor_value``, ``ratio`` (how the goal reads it: a cost ratio
or a speed ratio, said in ``ratio_of``), ``goal`` (text) and ``met`` (bool or None
where there is no goal). The run's metadata: the command, the 1-minute load average
before and after (other processes on the machine slow both sides of a ratio, but
not always equally), CPU count and model, Python and package versions.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
PAGE = ROOT / "docs" / "speed.md"

__all__ = ["RESULTS", "PAGE", "figure", "write", "render", "add_result_arg", "best_of"]


def figure(name: str, value: float, unit: str, anchor: str, anchor_value: float,
           ratio: float, ratio_of: str, goal: str = "", met: bool | None = None,
           ) -> dict[str, Any]:
    """One figure beside its anchor (module docstring)."""
    return {"figure": name, "value": float(value), "unit": unit, "anchor": anchor,
            "anchor_value": float(anchor_value), "ratio": float(ratio), "ratio_of": ratio_of,
            "goal": goal, "met": met}


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def add_result_arg(ap: argparse.ArgumentParser, benchmark: str) -> None:
    """The ``--result`` option (default ``benchmarks/results/<benchmark>.json``)."""
    ap.add_argument("--result", default=str(RESULTS / f"{benchmark}.json"),
                    help="write the figures here as JSON ('' to skip; default %(default)s)")


def write(benchmark: str, figures: list[dict[str, Any]], path: str | Path | None,
          load_before: float, extra: dict[str, Any] | None = None) -> Path | None:
    """Write one run's figures (atomically); ``path`` empty or None: nothing written."""
    if not path:
        return None
    from maglev_gym.io import write_json
    from maglev_gym.provenance import package_versions

    doc = {"benchmark": benchmark,
           "command": "python " + " ".join([f"benchmarks/{Path(sys.argv[0]).name}",
                                            *sys.argv[1:]]),
           "load_before": round(load_before, 2), "load_after": round(os.getloadavg()[0], 2),
           "cpus": os.cpu_count(), "cpu": _cpu_model(),
           "python": platform.python_version(),
           "versions": package_versions(("maglev-gym", "numpy", "numba", "gymnasium", "torch",
                                         "pyarrow", "ray")),
           "figures": figures, **(extra or {})}
    write_json(doc, path)
    return Path(path)


def predict_timer(policy: Any, n: int, reps: int) -> Any:
    """A function timing ``reps`` calls of ``policy.predict`` on ``n`` envs (state carried
    from call to call, after one call from reset), returning CPU seconds of this process
    per env-step: what a call costs, not what other processes took."""
    import numpy as np

    obs = np.tile([0.015, 1.0, 10.0], (n, 1))
    policy.reset()
    _, s0 = policy.predict(obs)

    def run() -> float:
        s = s0
        t = time.process_time()
        for _ in range(reps):
            _, s = policy.predict(obs, s)
        return (time.process_time() - t) / reps / n

    return run


def best_of(fns: dict[str, Any], rounds: int) -> dict[str, float]:
    """Each ``fns[name]()`` (returning seconds per unit) run ``rounds`` times,
    interleaved, and its smallest value kept: a figure and its anchor then see the
    same moments of a shared machine, and the minimum is the least disturbed."""
    best = {k: float("inf") for k in fns}
    for _ in range(rounds):
        for k, fn in fns.items():
            best[k] = min(best[k], fn())
    return best


def _fmt(v: float) -> str:
    if v != v:
        return "n/a"
    if abs(v) >= 1e4:
        return f"{v:,.0f}"
    if abs(v) >= 100:
        return f"{v:.0f}"
    return f"{v:.3g}"


def render(results: Path = RESULTS) -> str:
    """``docs/speed.md``'s text from every ``*.json`` in ``results``."""
    import json

    docs = [json.loads(p.read_text()) for p in sorted(results.glob("*.json"))]
    lines = ["# Speed", "",
             "Generated by `python benchmarks/speed_results.py` from the JSON results the "
             "benchmarks in `benchmarks/` write (`benchmarks/results/`); do not edit by hand.",
             "Each figure was measured beside its anchor in the same run; the ratio is what "
             "the goal reads. The load average is the machine's 1-minute load before and "
             "after the run: on a shared machine both sides of a ratio are slowed, not "
             "always equally.", ""]
    for d in docs:
        lines += [f"## {d['benchmark']}", "",
                  f"`{d['command']}` ({d['cpus']} CPUs, {d['cpu']}; load average "
                  f"{d['load_before']} before, {d['load_after']} after)", "",
                  "| figure | value | anchor (same run) | anchor value | ratio | goal | met |",
                  "|---|---|---|---|---|---|---|"]
        for f in d["figures"]:
            met = {True: "yes", False: "**no**", None: ""}[f.get("met")]
            lines.append(f"| {f['figure']} | {_fmt(f['value'])} {f['unit']} | {f['anchor']} | "
                         f"{_fmt(f['anchor_value'])} {f['unit']} | {f['ratio']:.2f} "
                         f"({f['ratio_of']}) | {f['goal']} | {met} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Render docs/speed.md from benchmarks/results/.")
    ap.add_argument("--results", default=str(RESULTS))
    ap.add_argument("--out", default=str(PAGE))
    ap.add_argument("--check", action="store_true",
                    help="fail if the page differs from what the results give")
    a = ap.parse_args(argv)
    text = render(Path(a.results))
    out = Path(a.out)
    if a.check:
        if not out.is_file() or out.read_text() != text:
            print(f"{out} is not what {a.results} gives; run python benchmarks/speed_results.py",
                  file=sys.stderr)
            return 1
        return 0
    from maglev_gym.io import atomic_path

    with atomic_path(out) as tmp:
        tmp.write_text(text)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
