"""Speed of ``cusum-ftc``'s ``predict()`` beside ``paper-ftc``'s (the anchor), same run.

``python benchmarks/cusum_speed.py [--rounds 5]``

Per call at one env and per env-step at 1024 envs, the same observations for both,
best of interleaved rounds, in CPU time of this process (time other processes of a
shared machine take is not counted). ``cusum-ftc`` is ``paper-ftc``'s FDI (with
``external_isolation``) plus one compiled CUSUM step (:mod:`baselines.fdi.cusum`), so
the ratio shows what the sequential tests add. The figures go to
``benchmarks/results/cusum_speed.json`` (:mod:`speed_results`).
"""

from __future__ import annotations

import argparse
import os

import speed_results as sr


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5, help="interleaved timing rounds")
    sr.add_result_arg(ap, "cusum_speed")
    a = ap.parse_args()
    load0 = os.getloadavg()[0]
    from baselines.fdi import paper_ftc
    from baselines.fdi.cusum import CusumFTC

    figs = []
    for n, reps in ((1, 2000), (1024, 20)):
        t = sr.best_of({"cusum": sr.predict_timer(CusumFTC(), n, reps),
                        "ftc": sr.predict_timer(paper_ftc(), n, reps)}, a.rounds)
        c, f = t["cusum"] * 1e6, t["ftc"] * 1e6
        unit = "us per call" if n == 1 else "us per env-step"
        print(f"predict() at {n} env(s): cusum-ftc {c:.2f} {unit}, paper-ftc {f:.2f}; "
              f"ratio {c / f:.2f}")
        figs.append(sr.figure(f"cusum-ftc predict(), {n} env(s)", c, unit, "paper-ftc", f,
                              c / f, "cost / anchor's"))
    path = sr.write("cusum_speed", figs, a.result, load0)
    if path:
        print(f"figures: {path}")


if __name__ == "__main__":
    main()
