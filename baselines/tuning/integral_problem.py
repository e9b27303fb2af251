"""NSGA-II tuning of the cascade with integral action on the gap (``paper-i``).

:class:`IntegralProblem` is :class:`~baselines.tuning.controller_problem.ControllerProblem`
with a sixth decision variable, the gap integral gain ``G_I`` [T/(m s)]
(:mod:`baselines.integral`), searched on a log10 scale in :data:`INTEGRAL_BOUNDS`,
the figures of the 6-state closed loop
(:func:`baselines.analysis.integral.figures_integral_batch`), the same three
objectives ``(i_rms, zddot_rms, u_noise_rms)``, the same Table I constraints
(:func:`~baselines.tuning.controller_problem.constraint_values`, the requirement
preset applied the same way) and one more constraint, ``u_noise_rms`` below
:data:`U_NOISE_MAX` = 25 V (the source's design has 15 V; a design that meets the
inner-bandwidth bound needs at least 56 V and saturates the amplifier with the
env's sensor noise): ``u_noise_rms / u_noise_max - 1 <= 0``.

:func:`run_integral` runs it (:func:`~baselines.tuning.algorithm.optimise`, the
source's NSGA-II settings, checkpoint and resume) and writes ``DIR/pareto.json``,
``DIR/selected.json`` (an integral controller file: ``{"gains": {...6...}, ...}``,
loadable by :func:`baselines.integral.load_integral_gains`) and ``DIR/summary.json``;
the selection rule is the source's (:func:`~baselines.tuning.selection.select_controller`:
least ``zddot_rms`` among the feasible designs).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from pymoo.core.problem import Problem

from baselines import analysis as an
from baselines.analysis.integral import figures_integral_batch
from baselines.controllers import PAPER_GAINS
from baselines.integral import INTEGRAL_GAIN_FIELDS, IntegralGains
from baselines.tuning.algorithm import CHECKPOINT, optimise
from baselines.tuning.controller_problem import (
    CAP,
    CONSTRAINT_NAMES,
    CONTROLLER_BOUNDS,
    CONTROLLER_OBJECTIVES,
    STRICT_EPS,
    ControllerProblem,
    TuningError,
    check_bounds,
    constraint_values,
)
from baselines.tuning.selection import controller_ref_point, hypervolume, select_controller

__all__ = [
    "INTEGRAL_BOUNDS",
    "INTEGRAL_CONSTRAINT_NAMES",
    "U_NOISE_MAX",
    "PUBLISHED_I",
    "IntegralProblem",
    "run_integral",
]

INTEGRAL_BOUNDS: dict[str, tuple[float, float]] = CONTROLLER_BOUNDS | {"G_I": (0.1, 1000.0)}
"""The cascade's bounds plus ``G_I`` in 0.1-1000 T/(m s) (searched as log10)."""

U_NOISE_MAX = 25.0
"""Bound on the noise-driven RMS voltage ``u_noise_rms`` [V]."""

_BASE_HAS_NOISE = "u_noise_rms" in CONSTRAINT_NAMES

INTEGRAL_CONSTRAINT_NAMES: tuple[str, ...] = (
    CONSTRAINT_NAMES if _BASE_HAS_NOISE else CONSTRAINT_NAMES + ("u_noise_rms",))
"""Every constraint, column order of :meth:`IntegralProblem.figures`'s ``G_all`` (the
cascade's, with the ``u_noise_rms`` bound: the cascade problem's own where it has one,
else this module's)."""

PUBLISHED_I = IntegralGains.from_cascade(PAPER_GAINS, 10.0)
"""The published cascade with ``G_I = 10`` T/(m s): the starting point of ``--seed-published``."""


class IntegralProblem(ControllerProblem):
    """The 6-gain problem (module docstring); arguments as :class:`ControllerProblem`, plus

    Args:
        u_noise_max: Bound on ``u_noise_rms`` [V] (default :data:`U_NOISE_MAX`); where
            the cascade problem bounds it itself (``Requirements.u_noise_max``), the
            requirements are given this bound.
        bounds: ``{field: (lo, hi)}`` for the six gains (default :data:`INTEGRAL_BOUNDS`).
    """

    def __init__(self, *args: Any, bounds: dict[str, tuple[float, float]] | None = None,
                 u_noise_max: float = U_NOISE_MAX, **kwargs: Any) -> None:
        b6 = check_bounds(INTEGRAL_BOUNDS if bounds is None else bounds, INTEGRAL_GAIN_FIELDS)
        if not (isinstance(u_noise_max, (int, float)) and math.isfinite(u_noise_max)
                and u_noise_max > 0):
            raise TuningError(f"u_noise_max = {u_noise_max!r} V must be finite and > 0")
        if _BASE_HAS_NOISE:
            req = kwargs.get("requirements") or an.Requirements()
            kwargs["requirements"] = dataclasses.replace(req, u_noise_max=float(u_noise_max))
        super().__init__(*args, bounds={n: b6[n] for n in CONTROLLER_BOUNDS}, **kwargs)
        self.u_noise_max = float(u_noise_max)
        self.var_bounds = b6
        self.active = np.array([n not in self.omit for n in INTEGRAL_CONSTRAINT_NAMES])
        xl = np.log10([b6[n][0] for n in INTEGRAL_GAIN_FIELDS])
        xu = np.log10([b6[n][1] for n in INTEGRAL_GAIN_FIELDS])
        Problem.__init__(self, n_var=6, n_obj=len(CONTROLLER_OBJECTIVES),
                         n_ieq_constr=int(self.active.sum()), xl=xl, xu=xu)

    @staticmethod
    def x_from_gains(gains: Any) -> np.ndarray:
        """Decision vectors ``(P, 6)`` from :class:`IntegralGains` or an array."""
        if isinstance(gains, IntegralGains):
            gains = gains.as_array()
        return np.log10(np.atleast_2d(np.asarray(gains, dtype=float)))

    @property
    def active_constraints(self) -> tuple[str, ...]:
        """Names of the constraints in ``G``, column order."""
        return tuple(n for n, a in zip(INTEGRAL_CONSTRAINT_NAMES, self.active, strict=True) if a)

    def describe(self) -> dict[str, Any]:
        """As :meth:`ControllerProblem.describe`, kind ``"controller-i"``."""
        d = super().describe()
        d.update(kind="controller-i", u_noise_max=self.u_noise_max,
                 variables=[f"log10({n})" for n in INTEGRAL_GAIN_FIELDS],
                 bounds={n: list(v) for n, v in self.var_bounds.items()})
        return d

    def figures(self, x: Any) -> dict[str, np.ndarray]:
        """Figures of decision vectors ``(P, 6)``, with ``G_all`` ``(P, 12)``
        (:data:`INTEGRAL_CONSTRAINT_NAMES`)."""
        g = self.gains_from_x(x)
        c = self.config
        figs = figures_integral_batch(g, self.params, c.dt, c.method, self.stochastic_track,
                                      self.deterministic_track, self.sensors, c.inner_hold,
                                      True, c.n_freq)
        G = constraint_values(figs, self.requirements, c.dt)
        if _BASE_HAS_NOISE:
            figs["G_all"] = G
            return figs
        un = np.asarray(figs["u_noise_rms"], dtype=float)
        with np.errstate(invalid="ignore"):
            gn = un / self.u_noise_max - 1.0 + STRICT_EPS
        gn = np.minimum(np.where(np.isfinite(gn), gn, CAP), CAP)
        figs["G_all"] = np.column_stack([G, gn])
        return figs

    def rows(self, x: Any) -> list[dict[str, Any]]:
        """As :meth:`ControllerProblem.rows`, with ``G_I``, ``G_u_noise_rms`` and
        ``met_u_noise_rms`` (``meets_spec`` stays Table I and stability)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        rows = super().rows(x)
        g = self.gains_from_x(x)
        for p, row in enumerate(rows):
            row["G_I"] = float(g[p, 5])
            if _BASE_HAS_NOISE:
                continue
            gn = float(row["u_noise_rms"]) / self.u_noise_max - 1.0 + STRICT_EPS
            row["G_u_noise_rms"] = min(gn, CAP) if math.isfinite(gn) else CAP
            row["met_u_noise_rms"] = bool(row["u_noise_rms"] < self.u_noise_max)
        return rows


def _gains_of(row: dict[str, Any]) -> dict[str, float]:
    return {n: row[n] for n in INTEGRAL_GAIN_FIELDS}


def run_integral(problem: IntegralProblem, pop: int, gen: int, seed: int, out: Path,
                 resume: bool = False, seed_published: bool = False, log_every: int = 10,
                 quiet: bool = False, argv: list[str] | None = None,
                 prog: str = "python -m baselines.tuning.integral_problem") -> dict[str, Any]:
    """Tune, select and write ``pareto.json``, ``selected.json``, ``summary.json`` in ``out``
    (``prog`` and ``argv`` make the provenance's command)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    initial = problem.x_from_gains(PUBLISHED_I) if seed_published else None

    def progress(st: dict[str, Any]) -> None:
        if quiet or (st["gen"] % max(1, log_every) and st["gen"] not in (1, gen)):
            return
        print(f"gen {st['gen']:4d}/{gen}  feasible {st['n_feasible']:3d}/{pop}  "
              f"min CV {st['cv_min']:.3g}  {st['elapsed_s']:.1f} s", file=sys.stderr)

    res = optimise(problem, pop, gen, seed, checkpoint=out / CHECKPOINT, resume=resume,
                   progress=progress, initial_x=initial)
    rows = problem.rows(res.X)
    feas_F = np.array([[r[k] for k in CONTROLLER_OBJECTIVES] for r in rows if r["feasible"]])
    hv_raw, hv_n = hypervolume(feas_F.reshape(-1, 3), controller_ref_point(problem))
    sel = rows[select_controller(rows)]
    ref = problem.rows(problem.x_from_gains(PUBLISHED_I))[0]
    provenance = {
        "command": " ".join([prog, *(argv or [])]),
        "seed": seed, "pop_size": pop, "n_gen": res.n_gen, "n_eval": res.n_eval,
        "initial": "published + G_I 10" if seed_published else None,
        "problem": problem.describe(),
    }
    selected = {
        "gains": _gains_of(sel),
        "trained_by": f"NSGA-II tuning (baselines.tuning.integral_problem, seed {seed}, "
                      f"{pop} x {res.n_gen})",
        "units": {"G_i": "V/T", "t_i": "s", "G_p": "T/m", "k": "-", "tau": "s",
                  "G_I": "T/(m s)"},
        "structure": "b_ref - B_o = G_p (k tau s + 1)/(tau s + 1) (G - G_o) + G_I/s (G - G_o); "
                     "u - u_o = G_i (t_i s + 1)/(t_i s) (b_ref - b); Tustin at dt",
        "feasible": sel["feasible"],
        "figures": {k: v for k, v in sel.items() if k not in INTEGRAL_GAIN_FIELDS},
        "provenance": provenance,
    }
    (out / "selected.json").write_text(json.dumps(selected, indent=2, default=float) + "\n")
    (out / "pareto.json").write_text(json.dumps(rows, indent=1, default=float) + "\n")
    summary = {
        "kind": "controller-i", "n_gen": res.n_gen, "n_eval": res.n_eval,
        "n_front": len(rows), "n_feasible_front": int(sum(r["feasible"] for r in rows)),
        "hypervolume": hv_raw, "hypervolume_normalised": hv_n,
        "selected": _gains_of(sel), "selected_feasible": sel["feasible"],
        "selected_objectives": {k: sel[k] for k in CONTROLLER_OBJECTIVES},
        "reference": {"gains": PUBLISHED_I.to_dict(),
                      "objectives": {k: ref[k] for k in CONTROLLER_OBJECTIVES},
                      "feasible": ref["feasible"]},
        "wall_s": time.perf_counter() - t0,
        "provenance": provenance,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    if not quiet:
        print(f"done in {summary['wall_s']:.1f} s: {summary['n_feasible_front']}/"
              f"{summary['n_front']} front designs feasible, HV {hv_n:.4f}; selected "
              f"{'(feasible)' if sel['feasible'] else '(INFEASIBLE)'} {_gains_of(sel)}",
              file=sys.stderr)
    return summary


def add_arguments(ap: Any) -> None:
    """The command line's options (``python -m baselines.tuning.integral_problem``)."""
    from baselines.analysis import INNER_HOLDS
    from baselines.controllers import DISCRETISATIONS
    from baselines.tuning.controller_problem import REQUIREMENT_PRESETS

    ap.add_argument("--pop", type=int, default=70, help="population size (default 70)")
    ap.add_argument("--gen", type=int, default=300, help="generations (default 300)")
    ap.add_argument("--seed", type=int, default=0, help="algorithm seed (default 0)")
    ap.add_argument("--out", type=Path, default=Path("results/tune-controller-i"),
                    help="output folder (default results/tune-controller-i)")
    ap.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pkl")
    ap.add_argument("--dt", type=float, default=1e-3, help="control period [s]")
    ap.add_argument("--method", choices=DISCRETISATIONS, default="tustin")
    ap.add_argument("--requirements", choices=tuple(REQUIREMENT_PRESETS),
                    default="no-inner-bandwidth",
                    help="constraint preset (default 'no-inner-bandwidth': the inner 50-100 Hz "
                         "bound cannot be met with u_noise_rms <= 25 V; it is reported)")
    ap.add_argument("--bandwidth-measure", choices=("crossover", "-3dB"), default="crossover")
    ap.add_argument("--bandwidth-unit", choices=("Hz", "rad/s"), default="Hz")
    ap.add_argument("--inner-hold", choices=INNER_HOLDS, default="open")
    ap.add_argument("--u-noise-max", type=float, default=U_NOISE_MAX,
                    help=f"bound on u_noise_rms [V] (default {U_NOISE_MAX:g})")
    ap.add_argument("--seed-published", action="store_true",
                    help="put the published cascade with G_I = 10 into the initial population")
    ap.add_argument("--log-every", type=int, default=10)
    ap.add_argument("--quiet", action="store_true")


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """``python -m baselines.tuning.integral_problem [options]``: tune ``paper-i``."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m baselines.tuning.integral_problem",
                                 description="NSGA-II tuning of the cascade with integral "
                                             "action on the gap (paper-i).")
    add_arguments(ap)
    args = ap.parse_args(argv)
    return run_args(args, list(sys.argv[1:] if argv is None else argv))


def run_args(args: Any, argv: list[str],
             prog: str = "python -m baselines.tuning.integral_problem") -> dict[str, Any]:
    """Run from parsed :func:`add_arguments` options (``python -m baselines.tune controller-i``
    calls this with its own ``prog``)."""
    return run_integral(_cli_problem(args), args.pop, args.gen, args.seed, args.out,
                        args.resume, args.seed_published, args.log_every, args.quiet, argv,
                        prog)


def _cli_problem(args: Any) -> IntegralProblem:
    req = an.Requirements(bandwidth_unit=args.bandwidth_unit,
                          bandwidth_measure=args.bandwidth_measure)
    return IntegralProblem(dt=args.dt, method=args.method, requirements=req,
                           preset=args.requirements, inner_hold=args.inner_hold,
                           u_noise_max=args.u_noise_max)


if __name__ == "__main__":  # pragma: no cover
    try:
        main()
    except TuningError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
