"""The RL policies' goals, measured: ``python -m training.rl goals --policy ppo-residual``.

Every figure comes from the harness (:func:`maglev_gym.evaluation.evaluate`,
vector runs, seeds ``0 .. S-1``, 20 by default), for the policy and its baseline on
the same scenarios and seeds:

* ride quality on ``nominal-rough`` (goal <= 0.30 m/s², and lower than the baseline
  on every seed);
* Table I limits: gap RMS < 5 mm and gap peak < 7.5 mm on ``nominal-gradient``, no
  amplifier saturation (``u_peak`` < 300 V, the action's span) on either nominal
  scenario;
* survival on every catalogue scenario, no lower than the baseline's;
* survival with +10 % payload and coil heating ``R_factor`` 1.3 (each track mode)
  (goal >= 90 %).

Writes ``--out`` (JSON) and prints a markdown summary.
"""

from __future__ import annotations

import argparse
from typing import Any

from maglev_gym.evaluation import evaluate, make_policy, policy_label
from maglev_gym.io import write_json
from maglev_gym.scenarios import Scenario, get_scenario, list_scenarios

__all__ = ["robustness_scenarios", "measure_goals", "main"]

U_SPAN = 300.0


def robustness_scenarios() -> list[Scenario]:
    """Nominal tracks (rough, gradient, both) with +10 % payload and ``R_factor`` 1.3."""
    out = []
    for name, mode in (("nominal-rough", "stochastic"), ("nominal-gradient", "deterministic"),
                       ("nominal-both", "both")):
        out.append(Scenario(f"{name}-payload10-R1.3", 1, "robustness case",
                            {"mode": mode}, (), params={"payload": 100.0, "R_factor": 1.3},
                            duration=5.0))
    return out


def _run(pol: Any, sc: Any, seeds: list[int]) -> dict[str, Any]:
    res, _ = evaluate(pol, sc, seeds, vector=True, stream=True)
    return res


def measure_goals(spec: str, baseline: str = "paper-ftc", seeds: int = 20,
                  log=print) -> dict[str, Any]:
    """Every goal figure for ``spec`` against ``baseline`` (module docstring)."""
    seed_list = list(range(seeds))
    pols = {"policy": make_policy(spec), "baseline": make_policy(baseline)}
    out: dict[str, Any] = {"policy": policy_label(spec), "baseline": baseline, "seeds": seeds}
    nom = {}
    for sc in ("nominal-rough", "nominal-gradient"):
        nom[sc] = {k: _run(p, sc, seed_list) for k, p in pols.items()}
    rough = nom["nominal-rough"]
    z_p = [r["zddot_rms"] for r in rough["policy"]["per_seed"]]
    z_b = [r["zddot_rms"] for r in rough["baseline"]["per_seed"]]
    grad = nom["nominal-gradient"]["policy"]["metrics"]
    grad_seeds = nom["nominal-gradient"]["policy"]["per_seed"]
    out["nominal"] = {sc: {k: v["metrics"] for k, v in d.items()} for sc, d in nom.items()}
    out["ride"] = {
        "zddot_rms": rough["policy"]["metrics"]["zddot_rms"],
        "baseline_zddot_rms": rough["baseline"]["metrics"]["zddot_rms"],
        "goal_le_0.30": rough["policy"]["metrics"]["zddot_rms"] <= 0.30,
        "seeds_lower_than_baseline": sum(a < b for a, b in zip(z_p, z_b, strict=True)),
    }
    u_peak = max(r["u_peak"] for d in nom.values() for r in d["policy"]["per_seed"])
    out["table1"] = {
        "gradient_gap_rms_max": max(r["gap_rms"] for r in grad_seeds),
        "gradient_gap_peak_max": max(r["gap_peak"] for r in grad_seeds),
        "gradient_gap_peak_mean": grad["gap_peak"],
        "u_peak_max": u_peak,
        "all_met": (max(r["gap_rms"] for r in grad_seeds) < 5e-3
                    and max(r["gap_peak"] for r in grad_seeds) < 7.5e-3 and u_peak < U_SPAN),
    }
    log(f"nominal done: ride {out['ride']}, table1 {out['table1']}")
    cat = []
    for name in list_scenarios():
        s = {k: _run(p, get_scenario(name), seed_list)["metrics"]["survived"]
             for k, p in pols.items()}
        cat.append({"scenario": name, **s})
    out["catalogue"] = cat
    out["catalogue_worse"] = [c["scenario"] for c in cat if c["policy"] < c["baseline"]]
    out["catalogue_better"] = [c["scenario"] for c in cat if c["policy"] > c["baseline"]]
    log(f"catalogue done: worse on {out['catalogue_worse']}, better on "
        f"{out['catalogue_better']}")
    rob = []
    for sc in robustness_scenarios():
        rob.append({"scenario": sc.name, **{k: _run(p, sc, seed_list)["metrics"]["survived"]
                                           for k, p in pols.items()}})
    out["robustness"] = rob
    return out


def main(argv: list[str] | None = None) -> int:
    """CLI (module docstring)."""
    p = argparse.ArgumentParser(prog="python -m training.rl goals")
    p.add_argument("--policy", required=True)
    p.add_argument("--baseline", default="paper-ftc")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--out", default=None, help="JSON file")
    a = p.parse_args(argv)
    res = measure_goals(a.policy, a.baseline, a.seeds)
    if a.out:
        write_json(res, a.out)
    r, t = res["ride"], res["table1"]
    print(f"| {res['policy']} vs {res['baseline']} ({a.seeds} seeds) | |\n| --- | --- |")
    print(f"| nominal-rough zddot_rms | {r['zddot_rms']:.3f} (baseline "
          f"{r['baseline_zddot_rms']:.3f}); lower on {r['seeds_lower_than_baseline']}/"
          f"{a.seeds} seeds |")
    print(f"| nominal-gradient gap RMS / peak (max over seeds) | "
          f"{1e3 * t['gradient_gap_rms_max']:.2f} / {1e3 * t['gradient_gap_peak_max']:.2f} mm;"
          f" u_peak max {t['u_peak_max']:.0f} V |")
    print(f"| catalogue survival lower than baseline on | {res['catalogue_worse'] or 'none'} |")
    print(f"| catalogue survival higher than baseline on | {res['catalogue_better'] or 'none'} |")
    for c in res["robustness"]:
        print(f"| {c['scenario']} survival | {c['policy']:.2f} (baseline {c['baseline']:.2f}) |")
    return 0
