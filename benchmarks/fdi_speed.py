"""Speed of the learned FDI: data generation and inference, each beside its anchor.

``python benchmarks/fdi_speed.py [--model shipped|DIR] [--episodes 256] [--chunks 4]``

* **Data generation**: labelled env-steps/s of :func:`training.fdi.data.generate`
  (``--chunks`` parts of ``--episodes`` 3 s training episodes each, serial: every part
  flown on the native vector env with its columns collected in the compiled step, and
  written to Parquet on a writer thread while the next one flies), beside the anchor:
  the same episodes flown by the same controller through the same loop
  (:func:`maglev_gym.evaluation.rollout.run_vector`) keeping nothing. Goal: >= 1 M
  labelled env-steps/s including the write. Also one part flown and written on one
  thread (``fly_chunk`` then the write), the figure before writing moved off the
  stepping thread.
* **Inference**: ``clf-ftc``'s ``predict()`` per call at one env and per env-step at
  1024 envs, beside ``paper-ftc``'s (the anchor), same observations, same run, best
  of interleaved rounds, in CPU time of this process (torch runs on one thread), so
  that time the other processes of a shared machine take is not counted. Goals: <= 3x
  ``paper-ftc`` at one env, <= 1 us per env-step at 1024 envs. The torch path
  (``compiled=False``) is printed beside for reference.

Each line prints the figure, its anchor and their ratio; the figures go to
``benchmarks/results/fdi_speed.json`` (:mod:`speed_results`, which renders
``docs/speed.md``).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import speed_results as sr


def _gen(episodes: int, chunks: int) -> tuple[float, float, float]:
    from baselines.fdi import paper_ftc
    from maglev_gym.evaluation.rollout import run_vector
    from training.fdi.data import GenerateConfig, fly_chunk, generate, write_parquet
    from training.fdi.episodes import EpisodeConfig, episode_spec

    n_ep = episodes * chunks
    specs = [episode_spec("train", i, EpisodeConfig()) for i in range(n_ep)]
    fly_chunk(specs[:2])  # compile
    t = time.perf_counter()
    steps = 0
    for a in range(0, n_ep, episodes):
        part = specs[a:a + episodes]
        out = run_vector(paper_ftc(dt=1e-3, external_isolation=True),
                         [s.scenario for s in part], [s.env_seed for s in part],
                         lambda *_: None, env_kwargs={"dt": 1e-3})
        steps += sum(o["length"] for o in out)
    anchor = steps / (time.perf_counter() - t)
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        m = generate(Path(d) / "data", GenerateConfig({"train": n_ep}, chunk_size=episodes),
                     progress=False)
        gen = m["generated_steps_this_run"] / (time.perf_counter() - t)
        t = time.perf_counter()
        st, ep = fly_chunk(specs[:episodes])
        write_parquet(st, Path(d) / "s.parquet")
        write_parquet(ep, Path(d) / "e.parquet")
        one = st.num_rows / (time.perf_counter() - t)
    return gen, anchor, one


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="shipped")
    ap.add_argument("--episodes", type=int, default=256, help="episodes per part")
    ap.add_argument("--chunks", type=int, default=4, help="parts generated")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved timing rounds")
    ap.add_argument("--torch-threads", type=int, default=None,
                    help="torch's intra-op threads (default: torch's own, one per core); "
                         "on a busy machine 2 threads can cost several times 1 thread's CPU")
    sr.add_result_arg(ap, "fdi_speed")
    a = ap.parse_args()
    load0 = os.getloadavg()[0]
    import torch

    if a.torch_threads is not None:
        torch.set_num_threads(a.torch_threads)
    from baselines.fdi import paper_ftc
    from training.fdi.inference import SHIPPED
    from training.fdi.policy import ClassifierFTC

    model = SHIPPED if a.model == "shipped" else Path(a.model)
    figs = []
    for n, reps, goal in ((1, 2000, "<= 3x paper-ftc"), (1024, 20, "<= 1 us per env-step")):
        t = sr.best_of({"clf": sr.predict_timer(ClassifierFTC(model), n, reps),
                        "ftc": sr.predict_timer(paper_ftc(), n, reps)}, a.rounds)
        # the torch path apart (its big calls between the others' disturb their caches)
        t |= sr.best_of({"torch": sr.predict_timer(ClassifierFTC(model, compiled=False), n,
                                             max(reps // 4, 5))}, a.rounds)
        clf, ftc, tor = t["clf"] * 1e6, t["ftc"] * 1e6, t["torch"] * 1e6
        met = clf <= 3 * ftc if n == 1 else clf <= 1.0
        unit = "us per call" if n == 1 else "us per env-step"
        print(f"predict() at {n} env(s): clf-ftc {clf:.2f} {unit} (torch path {tor:.2f}), "
              f"paper-ftc {ftc:.2f}; ratio {clf / ftc:.1f}; goal {goal}: "
              f"{'met' if met else 'missed'}")
        figs.append(sr.figure(f"clf-ftc predict(), {n} env(s)", clf, unit, "paper-ftc", ftc,
                              clf / ftc, "cost / anchor's", goal, met))
        figs.append(sr.figure(f"clf-ftc predict(), {n} env(s), torch path", tor, unit,
                              "paper-ftc", ftc, tor / ftc, "cost / anchor's"))
    g, anchor, one = _gen(a.episodes, a.chunks)
    print(f"data generation ({a.chunks} x {a.episodes} episodes): {g:,.0f} labelled "
          f"env-steps/s incl. writing; anchor (same loop, nothing kept) {anchor:,.0f}; "
          f"ratio {g / anchor:.2f}; goal >= 1,000,000: {'met' if g >= 1e6 else 'missed'}")
    print(f"  one part flown then written on one thread: {one:,.0f} env-steps/s")
    figs.append(sr.figure("labelled FDI data incl. Parquet write", g, "env-steps/s",
                          "the same loop keeping nothing", anchor, g / anchor,
                          "speed / anchor's", ">= 1,000,000 env-steps/s", g >= 1e6))
    figs.append(sr.figure("labelled FDI data, one part, write on the stepping thread", one,
                          "env-steps/s", "the same loop keeping nothing", anchor,
                          one / anchor, "speed / anchor's"))
    path = sr.write("fdi_speed", figs, a.result, load0,
                    {"torch_threads": torch.get_num_threads()})
    if path:
        print(f"figures: {path}")


if __name__ == "__main__":
    main()
