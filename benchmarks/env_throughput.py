"""Environment throughput against its anchors, measured in one run on one machine.

* single env through ``gym.make`` (steps/s) vs ``CartPole-v1`` through ``gym.make``;
* native vector env at N = 1, 64, 1024 (env-steps/s) vs Gymnasium's
  ``CartPoleVectorEnv`` (``gym.make_vec(..., vectorization_mode="vector_entry_point")``)
  and vs ``SyncVectorEnv`` of our single env.

Actions are drawn once, up front (uniform in [-0.02, 0.02]: the open loop lives
a few hundred steps, so resets are part of the measurement, as in training).
Run::

    python benchmarks/env_throughput.py [--seconds 2] [--rounds 5] [--json results/throughput.json]

Each figure and its anchor are measured in ``--rounds`` interleaved rounds and the best
round of each kept (a shared machine's other load then disturbs both alike); the
figures go to ``benchmarks/results/env_throughput.json`` (:mod:`speed_results`).

Single-threaded: numba kernels run on one core; set ``OMP_NUM_THREADS=1`` if
you compare with other tools. Rates are per second of this process's CPU time, so
that what other processes on a shared machine take is not counted.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import gymnasium as gym
import numpy as np
import speed_results as sr

import maglev_gym  # noqa: F401


def _rate(step, n_per_call: int, seconds: float) -> float:
    for _ in range(50):  # warm up (numba compile, caches)
        step()
    calls, t0 = 0, time.process_time()  # CPU time: other processes' share not counted
    while True:
        for _ in range(100):
            step()
        calls += 100
        dt = time.process_time() - t0
        if dt >= seconds:
            return calls * n_per_call / dt


def single_rate(env_id: str, seconds: float, action_fn) -> float:
    """Steps/s of one ``gym.make(env_id)`` env."""
    return single_meter(env_id, action_fn)(seconds)


def single_meter(env_id: str, action_fn):
    """A function ``seconds -> steps/s`` on one ``gym.make(env_id)`` env (kept between calls)."""
    env = gym.make(env_id)
    env.reset(seed=0)
    acts = [action_fn() for _ in range(1000)]
    k = [0]

    def step():
        _, _, te, tr, _ = env.step(acts[k[0] % 1000])
        k[0] += 1
        if te or tr:
            env.reset()

    return lambda seconds: _rate(step, 1, seconds)


def vector_rate(venv, seconds: float, n: int, continuous: bool) -> float:
    """Env-steps/s of ``venv``."""
    return vector_meter(venv, n, continuous)(seconds)


def vector_meter(venv, n: int, continuous: bool):
    """A function ``seconds -> env-steps/s`` on ``venv`` (reset once)."""
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    if continuous:
        acts = [rng.uniform(-0.02, 0.02, (n, 1)) for _ in range(64)]
    else:
        acts = [rng.integers(0, 2, n) for _ in range(64)]
    k = [0]

    def step():
        venv.step(acts[k[0] & 63])
        k[0] += 1

    return lambda seconds: _rate(step, n, seconds)


def _best(meters: dict, seconds: float, rounds: int) -> dict[str, float]:
    t = sr.best_of({k: (lambda m=m: 1.0 / m(seconds / rounds)) for k, m in meters.items()},
                   rounds)
    return {k: 1.0 / v for k, v in t.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="measuring time per case")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024])
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds per case")
    ap.add_argument("--json", default=None, help="write the results here")
    sr.add_result_arg(ap, "env_throughput")
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    rng = np.random.default_rng(0)
    rows = {}
    figs = []
    best = _best({"ours": single_meter("MaglevEMS-v0",
                                       lambda: rng.uniform(-0.02, 0.02, 1).astype(np.float32)),
                  "cart": single_meter("CartPole-v1", lambda: int(rng.integers(0, 2)))},
                 args.seconds, args.rounds)
    ours, cart = best["ours"], best["cart"]
    rows["single"] = {"maglev": ours, "cartpole": cart}
    print(f"{'case (env-steps/s)':<28}{'MaglevEMS':>14}{'anchor':>14}{'ratio':>9}")
    print(f"{'single env, gym.make':<28}{ours:>14,.0f}{cart:>14,.0f}{ours / cart:>9.2f}"
          f"   (CartPole-v1; our step takes {cart / ours:.2f}x CartPole's, goal <= 1)")
    figs.append(sr.figure("single env step through gym.make", 1e6 / ours, "us per step",
                          "CartPole-v1 through gym.make", 1e6 / cart, cart / ours,
                          "cost / anchor's", "<= 1.0x", cart / ours <= 1.0))
    for n in args.sizes:
        best = _best({"native": vector_meter(gym.make_vec(
            "MaglevEMS-v0", num_envs=n, vectorization_mode="vector_entry_point"), n, True),
            "cp": vector_meter(gym.make_vec(
                "CartPole-v1", num_envs=n, vectorization_mode="vector_entry_point"), n, False)},
            args.seconds, args.rounds)
        native, cp = best["native"], best["cp"]
        figs.append(sr.figure(f"native vector env, N = {n}", native, "env-steps/s",
                              "CartPoleVectorEnv", cp, native / cp, "speed / anchor's",
                              ">= 1.0x" if n == 1024 else "", native >= cp if n == 1024
                              else None))
        sync = vector_rate(
            gym.make_vec("MaglevEMS-v0", num_envs=n, vectorization_mode="sync"),
            min(args.seconds, 1.0), n, True)
        rows[f"vector_{n}"] = {"maglev_native": native, "cartpole_vector": cp,
                               "maglev_sync": sync}
        print(f"{f'native vector N={n}':<28}{native:>14,.0f}{cp:>14,.0f}{native / cp:>9.2f}"
              "   (CartPoleVectorEnv)")
        print(f"{'':<28}{'':>14}{sync:>14,.0f}{native / sync:>9.1f}"
              "   (SyncVectorEnv of MaglevEMS-v0)")
        if n == 1024:
            print(f"{'':<28}goal at N=1024: >= 5,000,000 env-steps/s "
                  f"({'met' if native >= 5e6 else 'missed'}) and >= 50x SyncVectorEnv "
                  f"({'met' if native >= 50 * sync else 'missed'})")
    # Every sub-env faulty from t = 0, so that the whole run measures the faulty path.
    faulty = gym.make_vec("MaglevEMS-v0", num_envs=1024, vectorization_mode="vector_entry_point",
                          faults=[{"type": "coloured_zero", "sensor": "gap", "onset": 0.0,
                                   "magnitude": 1e-3}])
    rate = vector_rate(faulty, args.seconds, 1024, True)
    rows["vector_1024_faulty"] = {"maglev_native": rate}
    print(f"{'native N=1024, all faulty':<28}{rate:>14,.0f}"
          "   (coloured_zero gap fault in every sub-env, compiled fault path)")
    path = sr.write("env_throughput", figs, args.result, load0)
    if path:
        print(f"figures: {path}")
    meta = {"python": platform.python_version(), "machine": platform.machine(),
            "cpus": os.cpu_count(), "gymnasium": gym.__version__, "seconds": args.seconds}
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        tmp = args.json + ".tmp"
        with open(tmp, "w") as f:
            json.dump({"meta": meta, "rates": rows}, f, indent=2)
        os.replace(tmp, args.json)


if __name__ == "__main__":
    main()
