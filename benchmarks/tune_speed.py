"""Vectorised tuner evaluation against a naive per-individual evaluation, in one run.

* controller: one generation (``--pop`` designs drawn in the tuner's bounds)
  through :meth:`ControllerProblem.evaluate` (the whole population at once:
  batched Lyapunov, frequency responses and time simulation) against
  :func:`baselines.analysis.analyse` (python-control: ``stability_margins``,
  ``dlyap``, ...) one design at a time on ``--sample`` of them, scaled to a
  generation;
* Kalman: one generation through :meth:`KalmanProblem.evaluate` against, per
  individual, ``control.dlqe`` (the gain of :class:`~baselines.kalman.SteadyStateKalman`),
  ``control.forced_response`` of the estimation-error system and
  ``control.dlyap``.

Run::

    python benchmarks/tune_speed.py [--pop 70 --kalman-pop 50 --sample 5 --json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
import warnings

import numpy as np

from baselines import analysis as an
from baselines.controllers import ClassicalGains
from baselines.tuning.controller_problem import ControllerProblem
from baselines.tuning.kalman_problem import KalmanProblem


def _best_of(f, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_controller(pop: int, sample: int, seed: int) -> dict:
    pr = ControllerProblem()
    rng = np.random.default_rng(seed)
    x = rng.uniform(pr.xl, pr.xu, (pop, 5))
    pr.evaluate(x)  # warm-up (numba)
    vec = _best_of(lambda: pr.evaluate(x), 3)
    gains = pr.gains_from_x(x)
    # naive: stable designs only (analyse() on an unstable loop is meaningless)
    stable = np.flatnonzero(an.poles_batch(gains)[1])[:sample]
    an.analyse(ClassicalGains.from_array(gains[stable[0]]))  # warm-up
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for j in stable:
            an.analyse(ClassicalGains.from_array(gains[j]))
    per = (time.perf_counter() - t0) / len(stable)
    return {"pop": pop, "vectorised_s_per_gen": vec, "naive_s_per_individual": per,
            "naive_sample": int(len(stable)), "naive_s_per_gen": per * pop,
            "speedup": per * pop / vec}


def _naive_kalman(kp: KalmanProblem, W: np.ndarray) -> tuple[float, float]:
    import control

    _, P, _ = control.dlqe(kp.Ad, np.eye(3), kp.C, np.diag(W) * kp.dt, kp.V)
    K = P @ kp.C.T @ np.linalg.inv(kp.C @ P @ kp.C.T + kp.V)
    IKC = np.eye(3) - K @ kp.C
    F, G = IKC @ kp.Ad, IKC @ kp.Bztd
    sys = control.ss(F, G[:, None], np.eye(3)[2:3], np.zeros((1, 1)), kp.dt)
    r = control.forced_response(sys, kp.t, kp.w_det[None, :])
    err = np.ravel(r.outputs)
    det = np.abs(err).sum() / kp.det_denominator
    P = control.dlyap(F, (kp.q / kp.dt) * np.outer(G, G) + K @ kp.V_true @ K.T)
    return det, float(np.sqrt(P[2, 2]) / kp.gap_std)


def bench_kalman(pop: int, sample: int, seed: int) -> dict:
    kp = KalmanProblem()
    rng = np.random.default_rng(seed)
    x = rng.uniform(kp.xl, kp.xu, (pop, 3))
    kp.evaluate(x)
    vec = _best_of(lambda: kp.evaluate(x), 3)
    W = kp.W_from_x(x)
    _naive_kalman(kp, W[0])
    t0 = time.perf_counter()
    for j in range(sample):
        _naive_kalman(kp, W[j])
    per = (time.perf_counter() - t0) / sample
    ref = kp.figures(x[:sample])
    chk = np.array([_naive_kalman(kp, W[j]) for j in range(sample)])
    agree = float(np.max(np.abs(chk - np.stack([ref["det_iae"], ref["sto_iae"]], 1))
                         / np.abs(chk)))
    return {"pop": pop, "vectorised_s_per_gen": vec, "naive_s_per_individual": per,
            "naive_sample": sample, "naive_s_per_gen": per * pop,
            "speedup": per * pop / vec, "max_rel_diff_naive_vs_vectorised": agree}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pop", type=int, default=70)
    ap.add_argument("--kalman-pop", type=int, default=50)
    ap.add_argument("--sample", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    res = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                       "platform": platform.platform()},
           "controller": bench_controller(a.pop, a.sample, a.seed),
           "kalman": bench_kalman(a.kalman_pop, a.sample, a.seed)}
    for k in ("controller", "kalman"):
        r = res[k]
        print(f"{k:10s} pop {r['pop']}: vectorised {r['vectorised_s_per_gen'] * 1e3:8.1f} ms/gen"
              f"  naive {r['naive_s_per_individual'] * 1e3:8.1f} ms/individual "
              f"(= {r['naive_s_per_gen']:.2f} s/gen, sample {r['naive_sample']})"
              f"  ratio {r['speedup']:.0f}x")
    if a.json:
        from maglev_gym.io import write_json

        write_json(res, a.json)
    else:
        print(json.dumps(res["machine"]))


if __name__ == "__main__":
    main()
