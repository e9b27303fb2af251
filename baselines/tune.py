"""Command line for NSGA-II tuning of the classical baseline (spec sections 6-8).

Usage::

    python -m baselines.tune controller [--pop 70 --gen 300 --seed 0 --out DIR --resume]
                                        [--requirements spec|no-inner-bandwidth]
                                        [--bandwidth-measure crossover|-3dB]
                                        [--bandwidth-unit Hz|rad/s] [--inner-hold open|...]
                                        [--dt 1e-3] [--method tustin|zoh]
                                        [--seed-published] [--validate]
    python -m baselines.tune kalman     [--pop 50 --gen 100 --seed 0 --out DIR --resume]
                                        [--controller paper|FILE.json] [--noise-scale 1]
                                        [--validate]
    python -m baselines.tune validate   --out DIR   (nonlinear-env check of a finished run)

Defaults are the source's budgets (70 x 300 for the controller, 50 x 100 for
the Kalman filter) and the spec's requirements. Progress goes to stderr, one
line per generation (every ``--log-every``); a checkpoint is written after
every generation (``DIR/checkpoint.pkl``, atomic), and ``--resume`` continues a
stopped run from it with the same result as an uninterrupted one. Outputs in
``DIR``: ``pareto.csv``, ``pareto.json``, ``selected.json`` (for the controller
loadable by :func:`baselines.controllers.load_controller`), ``hypervolume.json``,
``history.json``, ``summary.json``, ``config.json``, ``front.png`` and, with
``--validate``, ``validation.json`` (+ ``validation.csv``). See
:mod:`baselines.tuning.algorithm`, :mod:`~baselines.tuning.selection`,
:mod:`~baselines.tuning.outputs` and :mod:`~baselines.tuning.validation` for the
definitions.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from baselines.analysis import INNER_HOLDS, Requirements
from baselines.controllers import DISCRETISATIONS, PAPER_GAINS, ClassicalGains, load_controller
from baselines.tuning.algorithm import CHECKPOINT, optimise
from baselines.tuning.controller_problem import (
    CONTROLLER_OBJECTIVES,
    REQUIREMENT_PRESETS,
    ControllerProblem,
    TuningError,
)
from baselines.tuning.kalman_problem import KALMAN_OBJECTIVES, KalmanProblem
from baselines.tuning.outputs import log, write_outputs
from baselines.tuning.validation import validate_controller, validate_kalman

DEFAULT_BUDGET = {"controller": (70, 300), "kalman": (50, 100)}


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m baselines.tune",
                                 description="NSGA-II tuning of the classical EMS baseline.")
    sub = ap.add_subparsers(dest="kind", required=True)
    for kind in ("controller", "kalman"):
        p = sub.add_parser(kind, help=f"tune the {kind}")
        pop, gen = DEFAULT_BUDGET[kind]
        p.add_argument("--pop", type=int, default=pop, help=f"population size (default {pop})")
        p.add_argument("--gen", type=int, default=gen, help=f"generations (default {gen})")
        p.add_argument("--seed", type=int, default=0, help="algorithm seed (default 0)")
        p.add_argument("--out", type=Path, default=Path(f"results/tune-{kind}"),
                       help=f"output folder (default results/tune-{kind})")
        p.add_argument("--resume", action="store_true",
                       help="continue from OUT/checkpoint.pkl if it exists")
        p.add_argument("--dt", type=float, default=1e-3, help="control period [s] (env's dt)")
        p.add_argument("--method", choices=DISCRETISATIONS, default="tustin",
                       help="controller discretisation")
        p.add_argument("--log-every", type=int, default=10, help="progress line every N gens")
        p.add_argument("--validate", action="store_true",
                       help="validate the result on the nonlinear env afterwards")
        p.add_argument("--quiet", action="store_true", help="no progress lines")
    c = sub.choices["controller"]
    c.add_argument("--requirements", choices=tuple(REQUIREMENT_PRESETS), default="spec",
                   help="constraint set: 'spec' (all section 6 bounds, default) or "
                        "'no-inner-bandwidth' (inner 50-100 Hz bound reported, not constrained)")
    c.add_argument("--bandwidth-measure", choices=("crossover", "-3dB"), default="crossover",
                   help="how bandwidths are measured (default loop crossover)")
    c.add_argument("--bandwidth-unit", choices=("Hz", "rad/s"), default="Hz",
                   help="unit of the bandwidth bounds (default Hz, as the spec)")
    c.add_argument("--inner-hold", choices=INNER_HOLDS, default="open",
                   help="how the inner loop is broken for its bandwidth (default open)")
    c.add_argument("--seed-published", action="store_true",
                   help="put the published controller into the initial population")
    k = sub.choices["kalman"]
    k.add_argument("--controller", default="paper",
                   help="controller closing the loop: 'paper' or a JSON file with 'gains'")
    k.add_argument("--noise-scale", type=float, default=1.0,
                   help="multiplier on the env's sensor noise in the stochastic response "
                        "(default 1: the env's noise, which equals the spec's V)")
    v = sub.add_parser("validate", help="nonlinear-env validation of a finished run")
    v.add_argument("--out", type=Path, required=True, help="output folder of a finished run")
    v.add_argument("--seeds", type=int, default=4, help="seeds per front design (controller)")
    return ap


def build_problem(args: argparse.Namespace) -> ControllerProblem | KalmanProblem:
    """The tuning problem described by parsed arguments."""
    if args.kind == "controller":
        req = Requirements(bandwidth_unit=args.bandwidth_unit,
                           bandwidth_measure=args.bandwidth_measure)
        return ControllerProblem(dt=args.dt, method=args.method, requirements=req,
                                 preset=args.requirements, inner_hold=args.inner_hold)
    gains = (PAPER_GAINS if args.controller == "paper"
             else load_controller(args.controller).gains)
    return KalmanProblem(gains=gains, dt=args.dt, method=args.method,
                         noise_scale=args.noise_scale)


def _problem_from_config(out: Path) -> ControllerProblem | KalmanProblem:
    cfg_path = out / "config.json"
    if not cfg_path.is_file():
        raise TuningError(f"{str(cfg_path)!r} not found: run the tuner with --out {out} first")
    cfg = json.loads(cfg_path.read_text())
    pr = cfg["problem"]
    if pr["kind"] == "controller":
        r = pr["requirements"]
        return ControllerProblem(dt=pr["dt"], method=pr["method"], requirements=Requirements(**r),
                                 preset=pr["preset"], inner_hold=pr["inner_hold"],
                                 n_freq=pr["n_freq"])
    return KalmanProblem(gains=ClassicalGains.from_dict(pr["controller_gains"]), dt=pr["dt"],
                         method=pr["method"], noise_scale=pr["noise_scale"],
                         iae_max=pr["iae_max"])


def _validate(problem: Any, out: Path, seeds: int = 4) -> dict[str, Any]:
    t0 = time.perf_counter()
    if isinstance(problem, ControllerProblem):
        res = validate_controller(problem, out, n_seeds=seeds)
        st = res["reldiff_stats"]
        log("validation (nonlinear env, no sensor noise) mean |rel diff| vs linear: "
            + ", ".join(f"{k} {v['mean_abs']:.1%}" for k, v in st.items()))
        for name, h in res["headline"].items():
            log(f"  {name}: linear {_fmt(h['linear'])}")
            log(f"  {name}: env    {_fmt(h['env_noise_free'])}")
            log(f"  {name}: env+noise {_fmt(h['env_with_sensor_noise'])}")
    else:
        res = validate_kalman(problem, out)
        for name in ("selected", "default_W"):
            log(f"  {name}: linear {_fmt(res[name]['linear'])}  env {_fmt(res[name]['env'])}")
    log(f"validation written to {out / 'validation.json'} ({time.perf_counter() - t0:.1f} s)")
    return res


def _fmt(d: dict[str, Any]) -> str:
    return " ".join(f"{k}={v:.4g}" for k, v in d.items() if isinstance(v, float))


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the CLI; returns the summary (tuning) or the validation dict."""
    args = _parser().parse_args(argv)
    if args.kind == "validate":
        problem = _problem_from_config(args.out)
        return _validate(problem, args.out, args.seeds)
    t0 = time.perf_counter()
    problem = build_problem(args)
    initial = (problem.x_from_gains(PAPER_GAINS)
               if args.kind == "controller" and args.seed_published else None)
    args.out.mkdir(parents=True, exist_ok=True)
    every = max(1, int(args.log_every))

    def progress(st: dict[str, Any]) -> None:
        if args.quiet or (st["gen"] % every and st["gen"] not in (1, args.gen)):
            return
        names = (CONTROLLER_OBJECTIVES if args.kind == "controller" else KALMAN_OBJECTIVES)
        best = ("-" if st["best"] is None
                else "(" + ", ".join(f"{n} {v:.4g}" for n, v in zip(names, st["best"],
                                                                   strict=True)) + ")")
        log(f"gen {st['gen']:4d}/{args.gen}  evals {st['n_eval']:6d}  feasible "
            f"{st['n_feasible']:3d}/{args.pop}  min CV {st['cv_min']:.3g}  best per objective "
            f"{best}  "
            f"HV {st['hv_normalised']:.4f}  {st['elapsed_s']:.1f} s")

    log(f"tuning {args.kind}: pop {args.pop}, {args.gen} generations, seed {args.seed}, "
        f"out {args.out}" + (" (resume)" if args.resume else ""))
    res = optimise(problem, args.pop, args.gen, args.seed, checkpoint=args.out / CHECKPOINT,
                   resume=args.resume, progress=progress, initial_x=initial)
    summary = write_outputs(problem, res, args.out,
                            {"pop_size": args.pop, "seed": args.seed,
                             "initial": "published" if initial is not None else None,
                             "argv": list(sys.argv[1:] if argv is None else argv)})
    summary["wall_s_total"] = time.perf_counter() - t0
    log(f"done in {summary['wall_s_total']:.1f} s: {summary['n_feasible_front']}/"
        f"{summary['n_front']} front designs feasible, HV (normalised) "
        f"{summary['hypervolume_normalised']:.4f}")
    log(f"selected {'(feasible)' if summary['selected_feasible'] else '(INFEASIBLE)'}: "
        f"{summary['selected']}  objectives {_fmt(summary['selected_objectives'])}  "
        f"(reference {_fmt(summary['reference_objectives'])})")
    if not summary["selected_feasible"]:
        log("NO FEASIBLE DESIGN under these constraints: the outputs hold the least-infeasible "
            "design pymoo found")
    if args.validate:
        summary["validation"] = _validate(problem, args.out)
    return summary


if __name__ == "__main__":  # pragma: no cover
    try:
        main()
    except TuningError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
