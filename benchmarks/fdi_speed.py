"""Speed of the learned FDI: data generation and inference, each beside its anchor.

``python benchmarks/fdi_speed.py [--model shipped|DIR] [--episodes 256]``

* **Data generation**: labelled env-steps/s of :func:`training.fdi.data.fly_chunk`
  plus the Parquet write (one chunk of ``--episodes`` 3 s training episodes on
  the native vector env), beside the anchor: the same episodes flown by the same
  controller through the same loop without collecting or writing anything
  (:func:`maglev_gym.evaluation.rollout_vector`, ``record_signals=False``).
* **Inference**: ``clf-ftc``'s ``predict()`` per call at one env and per env-step at
  1024 envs, beside ``paper-ftc``'s (the anchor), same observations, same run.

Each line prints both figures and their ratio. Timings depend on the machine and
its load; rerun both in one run to compare.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def _gen(episodes: int) -> tuple[float, float]:
    from baselines.fdi import paper_ftc
    from maglev_gym.evaluation.rollout import rollout_vector
    from training.fdi.data import fly_chunk, write_parquet
    from training.fdi.episodes import EpisodeConfig, episode_spec

    specs = [episode_spec("train", i, EpisodeConfig()) for i in range(episodes)]
    fly_chunk(specs[:2])  # compile
    t = time.perf_counter()
    rollout_vector(paper_ftc(dt=1e-3, external_isolation=True), [s.scenario for s in specs],
                   [s.env_seed for s in specs], record_signals=False)
    anchor = time.perf_counter() - t
    t = time.perf_counter()
    steps, eps = fly_chunk(specs)
    with tempfile.TemporaryDirectory() as d:
        write_parquet(steps, Path(d) / "s.parquet")
        write_parquet(eps, Path(d) / "e.parquet")
    gen = time.perf_counter() - t
    n = steps.num_rows
    return n / gen, n / anchor


def _predict_us(policy, n: int, reps: int) -> float:
    obs = np.tile([0.015, 1.0, 10.0], (n, 1))
    policy.reset()
    _, s = policy.predict(obs)
    t = time.perf_counter()
    for _ in range(reps):
        _, s = policy.predict(obs, s)
    return (time.perf_counter() - t) / reps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="shipped")
    ap.add_argument("--episodes", type=int, default=256)
    a = ap.parse_args()
    from baselines.fdi import paper_ftc
    from training.fdi.inference import SHIPPED
    from training.fdi.policy import ClassifierFTC

    model = SHIPPED if a.model == "shipped" else Path(a.model)
    g, anchor = _gen(a.episodes)
    print(f"data generation ({a.episodes} episodes): {g:,.0f} labelled env-steps/s incl. "
          f"writing; anchor (same loop, nothing kept) {anchor:,.0f} steps/s; "
          f"ratio {g / anchor:.2f}")
    for n, reps in ((1, 3000), (1024, 100)):
        clf = _predict_us(ClassifierFTC(model), n, reps)
        ftc = _predict_us(paper_ftc(), n, reps)
        unit = "us per call" if n == 1 else f"us per env-step ({n} envs)"
        print(f"predict() at {n} env(s): clf-ftc {clf / n:.2f} {unit}, paper-ftc "
              f"{ftc / n:.2f}; ratio {clf / ftc:.1f}")


if __name__ == "__main__":
    main()
