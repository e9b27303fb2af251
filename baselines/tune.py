"""Command line for NSGA-II tuning of the classical baseline (docs/model.md §7, §8.1, §8.2).

Usage::

    python -m baselines.tune controller [--pop 70 --gen 300 --seed 0 --out DIR --resume]
                                        [--requirements spec|no-inner-bandwidth|no-noise-bound]
                                        [--u-noise-max 25] [--check-seeds 16] [--no-fallback]
                                        [--bandwidth-measure crossover|-3dB]
                                        [--bandwidth-unit Hz|rad/s] [--inner-hold open|...]
                                        [--dt 1e-3] [--method tustin|zoh]
                                        [--seed-published] [--validate]
    python -m baselines.tune kalman     [--pop 50 --gen 100 --seed 0 --out DIR --resume]
                                        [--controller paper|FILE.json] [--noise-scale 1]
                                        [--validate]
    python -m baselines.tune validate   --out DIR   (nonlinear-env check of a finished run)
    python -m baselines.tune tradeoff   --out DIR [--pop 60 --gen 200 --seed 0]
                                        (inner crossover vs noise voltage front)
    python -m baselines.tune controller-i [--pop 70 --gen 300 --seed 0 --out DIR ...]
                                        (paper-i, the cascade with integral action on the
                                        gap: :mod:`baselines.tuning.integral_problem`)

**Controller, default preset** ``spec``: every Table I bound plus the 25 V rms
noise-voltage bound. The run goes in two stages when it must: NSGA-II under
every bound first (``DIR/all-bounds/``); if no design meets them all (the
inner 50-100 Hz bound and the 25 V bound cannot be met together), that is
logged and written (``fallback`` in ``summary.json`` and ``selected.json``:
the least-infeasible design and the constraints it violates), and NSGA-II runs
again under :data:`~baselines.tuning.controller_problem.PRESET_FALLBACK`'s
preset (``no-inner-bandwidth``: the inner bound reported, not constrained)
into ``DIR``. In either case the selected design is the best-ride feasible
design that passes the nonlinear-env check with sensor noise
(:mod:`baselines.tuning.deploy`; ``--check-seeds 0`` skips it). ``--no-fallback``
keeps the single all-bounds run.

Defaults are the source's budgets (70 x 300 for the controller, 50 x 100 for
the Kalman filter) and the paper's requirements. Progress goes to stderr, one
line per generation (every ``--log-every``); a checkpoint is written after
every generation (``DIR/checkpoint.pkl``, atomic), and ``--resume`` continues a
stopped run from it with the same result as an uninterrupted one. Outputs in
``DIR``: ``pareto.csv``, ``pareto.json``, ``selected.json`` (for the controller
loadable by :func:`baselines.controllers.load_controller`), ``hypervolume.json``,
``history.json``, ``summary.json``, ``config.json``, ``front.png`` and, with
``--validate``, ``validation.json`` (+ ``validation.csv``); for the controller
also ``selection_check.json``. See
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
    CONSTRAINT_NAMES,
    CONTROLLER_OBJECTIVES,
    PRESET_FALLBACK,
    REQUIREMENT_PRESETS,
    ControllerProblem,
    TuningError,
)
from baselines.tuning.integral_problem import add_arguments as add_integral_arguments
from baselines.tuning.integral_problem import run_args as run_integral_args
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
                   help="constraint set: 'spec' (all section 6 bounds and the noise-voltage "
                        "bound, default), 'no-inner-bandwidth' (inner 50-100 Hz bound reported, "
                        "not constrained) or 'no-noise-bound' (noise-voltage bound reported, "
                        "not constrained)")
    c.add_argument("--u-noise-max", type=float, default=25.0,
                   help="bound on the noise-driven control voltage u_noise_rms [V rms] "
                        "(default 25, the source's section VI)")
    c.add_argument("--check-seeds", type=int, default=16,
                   help="seeds per nominal scenario of the nonlinear-env check that the "
                        "selected design must pass (default 16; 0: linear selection only)")
    c.add_argument("--no-fallback", action="store_true",
                   help="no second stage when the preset has no feasible design")
    c.add_argument("--bandwidth-measure", choices=("crossover", "-3dB"), default="crossover",
                   help="how bandwidths are measured (default loop crossover)")
    c.add_argument("--bandwidth-unit", choices=("Hz", "rad/s"), default="Hz",
                   help="unit of the bandwidth bounds (default Hz, as the paper)")
    c.add_argument("--inner-hold", choices=INNER_HOLDS, default="open",
                   help="how the inner loop is broken for its bandwidth (default open)")
    c.add_argument("--seed-published", action="store_true",
                   help="put the published controller into the initial population")
    k = sub.choices["kalman"]
    k.add_argument("--controller", default="paper",
                   help="controller closing the loop: 'paper' or a JSON file with 'gains'")
    k.add_argument("--noise-scale", type=float, default=1.0,
                   help="multiplier on the env's sensor noise in the stochastic response "
                        "(default 1: the env's noise, which equals the paper's V)")
    v = sub.add_parser("validate", help="nonlinear-env validation of a finished run")
    v.add_argument("--out", type=Path, required=True, help="output folder of a finished run")
    v.add_argument("--seeds", type=int, default=4, help="seeds per front design (controller)")
    t = sub.add_parser("tradeoff", help="inner crossover vs noise voltage (two-objective front)")
    t.add_argument("--out", type=Path, default=Path("results/tune-controller"),
                   help="folder (a controller run's: its designs are marked)")
    t.add_argument("--pop", type=int, default=60, help="population size (default 60)")
    t.add_argument("--gen", type=int, default=200, help="generations (default 200)")
    t.add_argument("--seed", type=int, default=0, help="algorithm seed (default 0)")
    ci = sub.add_parser("controller-i", help="tune the cascade with integral action on the gap "
                        "(paper-i; baselines.tuning.integral_problem)")
    add_integral_arguments(ci)
    return ap


def build_problem(args: argparse.Namespace) -> ControllerProblem | KalmanProblem:
    """The tuning problem described by parsed arguments."""
    if args.kind == "controller":
        req = Requirements(bandwidth_unit=args.bandwidth_unit,
                           bandwidth_measure=args.bandwidth_measure,
                           u_noise_max=args.u_noise_max)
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


ALL_BOUNDS = "all-bounds"
"""Subfolder of the first stage (every bound of the preset) of a run with a fallback."""


def _infeasibility_report(problem: ControllerProblem, res: Any, preset: str, fallback: str
                          ) -> dict[str, Any]:
    """Whether the all-bounds run found a feasible design and, if not, its least-infeasible
    design with the constraints it violates (normalised ``G > 0``)."""
    rows = problem.rows(res.X)
    feasible = any(r["feasible"] for r in rows)
    rep: dict[str, Any] = {"requested_preset": preset, "fallback_preset": fallback,
                           "all_bounds_dir": ALL_BOUNDS, "all_bounds_feasible": feasible,
                           "used": not feasible}
    if not feasible:
        r = min(rows, key=lambda r: (r["cv"], r["zddot_rms"]))
        rep["least_infeasible"] = {
            "gains": {k: r[k] for k in ("G_i", "t_i", "G_p", "k", "tau")},
            "cv": r["cv"], "violated": {n: r[f"G_{n}"] for n in CONSTRAINT_NAMES
                                        if n in problem.active_constraints and r[f"G_{n}"] > 0},
            **{k: r[k] for k in ("inner_crossover_hz", "u_noise_rms", "zddot_rms", "i_rms")}}
        rep["note"] = (f"no design meets every bound of preset {preset!r}; the selected design "
                       f"is tuned under {fallback!r} and misses the bounds listed in "
                       "missed_requirements")
    return rep


def _fmt_viol(v: dict[str, float]) -> str:
    return ", ".join(f"{k} (G = {g:.3f})" for k, g in v.items()) or "nothing"


def _tradeoff(args: argparse.Namespace) -> dict[str, Any]:
    from baselines.tuning.tradeoff import tradeoff

    t0 = time.perf_counter()
    res = tradeoff(args.out, args.pop, args.gen, args.seed)
    log(f"trade-off front ({res['n_front']} designs, {time.perf_counter() - t0:.1f} s): largest "
        f"inner crossover within {res['u_noise_max']:g} V: "
        f"{res['max_inner_crossover_hz_within_u_noise_max']} Hz; least u_noise_rms with the "
        f"inner crossover above {res['inner_bw_min']:g} Hz: "
        f"{res['min_u_noise_rms_for_inner_bw_min']} V -> {res['png']}")
    return res


def _fmt(d: dict[str, Any]) -> str:
    return " ".join(f"{k}={v:.4g}" for k, v in d.items() if isinstance(v, float))


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the CLI; returns the summary (tuning) or the validation dict."""
    args = _parser().parse_args(argv)
    if args.kind == "validate":
        problem = _problem_from_config(args.out)
        return _validate(problem, args.out, args.seeds)
    if args.kind == "tradeoff":
        return _tradeoff(args)
    if args.kind == "controller-i":
        return run_integral_args(args, list(sys.argv[1:] if argv is None else argv),
                                 prog="python -m baselines.tune")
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

    extra: dict[str, Any] = {"pop_size": args.pop, "seed": args.seed,
                             "initial": "published" if initial is not None else None,
                             "argv": list(sys.argv[1:] if argv is None else argv)}
    check_seeds = max(0, int(args.check_seeds)) if args.kind == "controller" else 0
    fallback = (PRESET_FALLBACK.get(args.requirements)
                if args.kind == "controller" and not args.no_fallback else None)
    log(f"tuning {args.kind}: pop {args.pop}, {args.gen} generations, seed {args.seed}, "
        f"out {args.out}" + (" (resume)" if args.resume else ""))
    if fallback is None:
        res = optimise(problem, args.pop, args.gen, args.seed, checkpoint=args.out / CHECKPOINT,
                       resume=args.resume, progress=progress, initial_x=initial)
    else:
        stage1 = args.out / ALL_BOUNDS
        log(f"stage 1: every bound of preset {args.requirements!r} ({stage1})")
        res = optimise(problem, args.pop, args.gen, args.seed, checkpoint=stage1 / CHECKPOINT,
                       resume=args.resume, progress=progress, initial_x=initial)
        write_outputs(problem, res, stage1, extra)
        report = _infeasibility_report(problem, res, args.requirements, fallback)
        if report["all_bounds_feasible"]:
            log("stage 1 has feasible designs: no fallback")
        else:
            log(f"NO DESIGN MEETS EVERY BOUND of preset {args.requirements!r}: the least-"
                f"infeasible design violates {_fmt_viol(report['least_infeasible']['violated'])}"
                f" (inner crossover {report['least_infeasible']['inner_crossover_hz']:.1f} Hz, "
                f"u_noise_rms {report['least_infeasible']['u_noise_rms']:.1f} V); "
                f"stage 2: preset {fallback!r} into {args.out}")
            problem = ControllerProblem(dt=problem.config.dt, method=problem.config.method,
                                        requirements=problem.requirements, preset=fallback,
                                        inner_hold=problem.config.inner_hold)
            res = optimise(problem, args.pop, args.gen, args.seed,
                           checkpoint=args.out / CHECKPOINT, resume=args.resume,
                           progress=progress, initial_x=initial)
        extra["fallback"] = report
    summary = write_outputs(problem, res, args.out, extra, check_seeds=check_seeds)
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
    if "selected_passes_nonlinear_check" in summary:
        log("nonlinear-env check with sensor noise (selection_check.json): "
            + ("passed" if summary["selected_passes_nonlinear_check"] else "FAILED")
            + "; requirements the selected design misses (linear): "
            + (", ".join(summary["selected_missed_requirements"]) or "none"))
    if args.validate:
        summary["validation"] = _validate(problem, args.out)
    return summary


if __name__ == "__main__":  # pragma: no cover
    try:
        main()
    except TuningError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
