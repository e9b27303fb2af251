"""Selection on the nonlinear env with sensor noise: the tuned design must be deployable.

The NSGA-II figures are linear; the design the tuner hands out must meet
every Table I limit on the nonlinear env **with the env's default sensor
noise** and never drive the amplifier into its limit. :func:`deployable_selection`
walks the feasible front in the selection rule's order (least ``zddot_rms``
first, :func:`baselines.tuning.selection.select_controller`) and keeps the first
design that passes :func:`nonlinear_check`.

**The check** (:data:`CHECK_SCENARIOS`, ``n_seeds`` seeds each, the harness'
:func:`maglev_gym.evaluation.rollout_vector`, default sensors):

* ``nominal-rough``: ``zddot_rms`` and ``gap_rms`` (mean over the seeds) below
  their limits;
* ``nominal-gradient``: ``gap_peak``, ``u_peak`` and ``settling_time`` (the
  largest over the seeds; the harness' settling band) below their limits;
* ``nominal-gradient-rough`` (the gradient transition on the rough track, a
  scenario built here: the catalogue has it only with faults): ``u_peak``;
* on all three: every seed survives, ``u_peak < u_peak_max`` (300 V: the
  env's voltage span, so no saturation) and no step at the voltage limit
  (``saturated_steps``, ``|u - u_o| >= u_peak_max``).

The peaks are judged on the worst of the seeds (16 by default, seeds 2000 on:
not the harness' 0..9): with the sensor noise the gradient response's peak
gap scatters by about +-0.2 mm from seed to seed, and designs whose linear
peak sits just under 7.5 mm pass on a few seeds and miss on others.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from baselines.controllers import GAIN_FIELDS, ClassicalGains
from baselines.tuning.controller_problem import ControllerProblem

__all__ = [
    "CHECK_SCENARIOS",
    "DesignBatch",
    "nominal_gradient_rough",
    "nonlinear_check",
    "deployable_selection",
]

CHECK_SCENARIOS: tuple[str, ...] = ("nominal-rough", "nominal-gradient", "nominal-gradient-rough")
"""Scenarios of :func:`nonlinear_check` (the last built by :func:`nominal_gradient_rough`)."""

_LIMITS = {  # scenario -> (metric, Requirements field, aggregate over seeds)
    "nominal-rough": (("zddot_rms", "zddot_rms_max", "mean"), ("gap_rms", "gap_rms_max", "mean")),
    "nominal-gradient": (("gap_peak", "gap_peak_max", "max"), ("u_peak", "u_peak_max", "max"),
                         ("settling_time", "settling_max", "max")),
    "nominal-gradient-rough": (("u_peak", "u_peak_max", "max"),),
}
_REPORTED = ("zddot_rms", "i_rms", "gap_rms", "gap_peak", "u_peak", "settling_time")


class DesignBatch:
    """One policy over a batch of envs, rows ``[d * n_seeds, (d + 1) * n_seeds)`` driven by
    design ``d``'s :class:`~baselines.controllers.ClassicalController` (rows independent)."""

    def __init__(self, controllers: Sequence[Any], n_seeds: int) -> None:
        self.controllers = list(controllers)
        self.n_seeds = int(n_seeds)

    def reset(self) -> None:
        for c in self.controllers:
            c.reset()

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.atleast_2d(np.asarray(observation, dtype=np.float64))
        S = self.n_seeds
        acts, states = [], []
        for d, c in enumerate(self.controllers):
            sl = slice(d * S, (d + 1) * S)
            st = None if state is None else state[sl]
            es = None if episode_start is None else np.asarray(episode_start)[sl]
            a, s = c.predict(obs[sl], state=st, episode_start=es)
            acts.append(a)
            states.append(s)
        return np.concatenate(acts), np.concatenate(states)


def gains_of(row: dict[str, Any]) -> ClassicalGains:
    """:class:`ClassicalGains` of a Pareto row (as :func:`baselines.tuning.outputs.gains_of`;
    not imported from there: outputs imports this module)."""
    return ClassicalGains(**{n: row[n] for n in GAIN_FIELDS})


def nominal_gradient_rough() -> Any:
    """Fault-free scenario with the gradient transition on the rough track (``mode="both"``)."""
    from maglev_gym.scenarios.scenario import EPISODE_DURATION, Scenario

    return Scenario("nominal-gradient-rough", 1, "Fault-free; 5 % gradient transition on the "
                    "rough track (A_r = 1e-7 m) at 15 m/s.", {"mode": "both"}, (),
                    duration=EPISODE_DURATION)


def _scenario(name: str) -> Any:
    return nominal_gradient_rough() if name == "nominal-gradient-rough" else name


def nonlinear_check(problem: ControllerProblem, gain_list: Sequence[ClassicalGains],
                    n_seeds: int = 16, seed0: int = 2000) -> list[dict[str, Any]]:
    """The module docstring's check of each design, all designs in one vector rollout.

    Args:
        problem: Gives the plant, ``dt``, discretisation and the limits.
        gain_list: Designs to check.
        n_seeds: Seeds per design and scenario (the same seeds for every design).
        seed0: First seed.

    Returns:
        One dict per design: ``passed``, ``failed`` (the checks missed),
        ``saturated_steps`` (total over the runs) and per scenario the figures
        (mean and max over the seeds), ``survived`` and each check's
        ``{"value", "limit", "met"}``.
    """
    from baselines.controllers import ClassicalController
    from maglev_gym.evaluation.rollout import rollout_vector

    c = problem.config
    req = problem.requirements
    n_sc = len(CHECK_SCENARIOS)
    per = n_sc * n_seeds  # rows per design: scenario-major, then seed
    ctrls = [ClassicalController(g, problem.params, c.dt, method=c.method) for g in gain_list]
    scen = [_scenario(s) for s in CHECK_SCENARIOS for _ in range(n_seeds)] * len(ctrls)
    seeds = [seed0 + j for _ in CHECK_SCENARIOS for j in range(n_seeds)] * len(ctrls)
    recs = rollout_vector(DesignBatch(ctrls, per), scen, seeds, env_kwargs={"dt": c.dt},
                          record_signals=False)
    out = []
    for d in range(len(ctrls)):
        res: dict[str, Any] = {"scenarios": {}, "failed": [], "saturated_steps": 0}
        for s, name in enumerate(CHECK_SCENARIOS):
            rs = recs[d * per + s * n_seeds: d * per + (s + 1) * n_seeds]
            ms = [r.metrics() for r in rs]
            sat = int(sum(int(np.sum(np.abs(np.asarray(r.voltage) - float(r.u_o))
                                     >= req.u_peak_max)) for r in rs))
            fig = {k: {"mean": float(np.mean([m[k] for m in ms])),
                       "max": float(np.max([m[k] for m in ms]))} for k in _REPORTED}
            checks = {}
            for key, field, agg in _LIMITS[name]:
                v, lim = fig[key][agg], float(getattr(req, field))
                checks[key] = {"value": v, "limit": lim, "met": bool(v < lim), "over_seeds": agg}
            survived = all(m["survived"] for m in ms)
            checks["survived"] = {"value": survived, "limit": True, "met": survived}
            checks["saturated_steps"] = {"value": sat, "limit": 0, "met": sat == 0}
            res["saturated_steps"] += sat
            res["failed"] += [f"{name}:{k}" for k, v in checks.items() if not v["met"]]
            res["scenarios"][name] = {"figures": fig, "checks": checks}
        res["passed"] = not res["failed"]
        out.append(res)
    return out


def deployable_selection(problem: ControllerProblem, rows: Sequence[dict[str, Any]],
                         n_seeds: int = 16, seed0: int = 2000, chunk: int = 6
                         ) -> tuple[int | None, dict[str, Any]]:
    """First design in the selection order (feasible, least ``zddot_rms``) that passes
    :func:`nonlinear_check`; designs are checked ``chunk`` at a time until one passes.

    Returns:
        ``(index into rows or None, record)``; the record lists every design
        checked (row index, linear objectives, check) and the settings.
    """
    t0 = time.perf_counter()
    order = sorted((i for i, r in enumerate(rows) if r["feasible"]),
                   key=lambda i: rows[i]["zddot_rms"])
    checked: list[dict[str, Any]] = []
    chosen = None
    for k in range(0, len(order), chunk):
        idx = order[k:k + chunk]
        res = nonlinear_check(problem, [gains_of(rows[i]) for i in idx], n_seeds, seed0)
        for rank, (i, r) in enumerate(zip(idx, res, strict=True), start=k):
            checked.append({"row": i, "rank": rank, "gains": gains_of(rows[i]).to_dict(),
                            **{q: rows[i][q] for q in ("zddot_rms", "i_rms", "u_noise_rms",
                                                       "inner_crossover_hz")},
                            "check": r})
            if chosen is None and r["passed"]:
                chosen = i
        if chosen is not None:
            break
    record = {"rule": "first Pareto design in order of least linear zddot_rms (the source's "
                      "rule) that meets every Table I limit on the nonlinear env with the env's "
                      "default sensor noise, without saturation",
              "scenarios": list(CHECK_SCENARIOS), "n_seeds": n_seeds, "seed0": seed0,
              "sensor_noise": "env default (SensorSpec())",
              "n_candidates": len(order), "n_checked": len(checked),
              "selected_row": chosen, "passed": chosen is not None, "checked": checked,
              "wall_s": time.perf_counter() - t0}
    return chosen, record
