"""The linear figures of classical designs, as JSON and as a table.

``python -m baselines.analysis.designs DESIGN ... [--json PATH]``: for each design
(``paper``, ``paper-i``, or a controller JSON file: a cascade's five gains, or six with
``G_I`` for the integral variant) the discrete-time figures at ``--dt`` (1 ms) that the
tuners evaluate (:func:`~baselines.analysis.figures.figures_batch`,
:func:`~baselines.analysis.integral.figures_integral_batch`). :func:`table` renders the
JSON (or a :mod:`maglev_gym.docs_tables` record of it) for ``docs/baseline.md``.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["design_figures", "table", "main"]


def _load(spec: str) -> tuple[str, Any]:
    from baselines.gains import load_gains
    from baselines.integral import is_integral_file, load_integral_gains

    if spec.lower() == "paper-i" or (Path(spec).is_file() and is_integral_file(spec)):
        return "integral", load_integral_gains(spec)
    return "cascade", load_gains(spec)


def design_figures(specs: Sequence[str], dt: float = 1e-3) -> dict[str, Any]:
    """``{"dt", "designs": [{"design", "kind", "gains", "figures"}]}`` for ``specs``."""
    from baselines.analysis.figures import figures_batch
    from baselines.analysis.integral import figures_integral_batch

    out = []
    for spec in specs:
        kind, g = _load(spec)
        fn = figures_integral_batch if kind == "integral" else figures_batch
        figs = fn([g], dt=dt)
        out.append({"design": spec, "kind": kind, "gains": g.to_dict(),
                    "figures": {k: np.asarray(v).ravel()[0].item() for k, v in figs.items()}})
    return {"dt": dt, "designs": out}


_GAINS = (("G_i", "G_i [V/T]", ".1f"), ("t_i", "t_i [s]", ".4f"), ("G_p", "G_p [T/m]", ".2f"),
          ("k", "k", ".2f"), ("tau", "tau [s]", ".4f"), ("G_I", "G_I [T/(m s)]", ".2f"))
_FIGS = (("zddot_rms", "zddot_rms [m/s²]", 1.0, ".3f"), ("i_rms", "i_rms [A]", 1.0, ".3f"),
         ("u_noise_rms", "u_noise_rms [V]", 1.0, ".1f"),
         ("gap_peak", "gap_peak [mm]", 1e3, ".2f"), ("settling_time", "settling [s]", 1.0, ".2f"),
         ("pm", "PM [deg]", 1.0, ".1f"), ("inner_crossover_hz", "inner crossover [Hz]", 1.0,
                                         ".1f"))


def _f(v: Any, fmt: str, scale: float = 1.0) -> str:
    if v is None or isinstance(v, bool) or not math.isfinite(v):
        return "-"
    return format(scale * v, fmt)


def table(data: dict[str, Any]) -> str:
    """One row per design: its gains and its linear figures."""
    res = data.get("result", data)
    head = ["design"] + [h for _, h, _ in _GAINS] + [h for _, h, _, _ in _FIGS]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    for d in res["designs"]:
        cells = [f"`{d['design']}`"] + [_f(d["gains"].get(k), fmt) for k, _, fmt in _GAINS]
        cells += [_f(d["figures"].get(k), fmt, sc) for k, _, sc, fmt in _FIGS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines + ["", f"Discrete-time linear figures at dt = {res['dt']:g} s."])


def main(argv: Sequence[str] | None = None) -> int:
    """Command line (module docstring)."""
    from maglev_gym.io import write_json

    p = argparse.ArgumentParser(prog="python -m baselines.analysis.designs",
                                description="Linear figures of classical designs.")
    p.add_argument("designs", nargs="+", metavar="DESIGN",
                   help="'paper', 'paper-i' or a controller JSON file")
    p.add_argument("--dt", type=float, default=1e-3, help="control period [s] (default 1e-3)")
    p.add_argument("--json", default=None, metavar="PATH", help="write the figures here")
    a = p.parse_args(argv)
    from baselines.gains import ControllerError

    try:
        res = design_figures(a.designs, a.dt)
    except ControllerError as exc:
        p.error(str(exc))
    print(table(res))
    if a.json:
        write_json(res, a.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
