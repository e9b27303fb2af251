"""Speed of the learned FDI: data generation and inference, each beside its anchor.

``python benchmarks/fdi_speed.py [--model shipped|DIR] [--episodes 256] [--chunks 4]
[--data-only | --inference-only] [--profile] [--blocks 16,32,64,128,256]``

* **Data generation**: labelled env-steps/s of :func:`training.fdi.data.generate`
  (``--chunks`` parts of ``--episodes`` 3 s training episodes each, serial), from the
  start of ``generate`` to its manifest: every part flown by the fused loop
  (:mod:`training.fdi.fused`: the oracle-isolated FTC, the env's step and the column
  writes of a block of episodes in one compiled call), its columns compacted in place,
  its tables built, written to Parquet (zstd) and hashed on a writer thread while the
  next part flies; the next part's episodes are drawn and its vector env built and
  reset on a third thread meanwhile. Beside it,
  the anchor: the same episodes flown by the same controller through the benchmark's
  own loop (:func:`maglev_gym.evaluation.rollout.run_vector`) keeping nothing. Goal:
  >= 1 M labelled env-steps/s including the write. Also one part flown then written
  on one thread (nothing overlapped), and the same part through the reference data
  loop (``fly_chunk(..., loop="reference")``: ``run_vector`` with one compiled
  collection call per sample, what every part took before the fused loop) then
  written. ``--blocks`` prints the fused loop's CPU time per env-step (one part, no
  write) for each number of episodes per compiled call (:data:`training.fdi.fused.BLOCK`
  is chosen from it). ``--stages`` runs ``generate`` once more with a CPU timer around
  each stage (drawing the episodes, starting the vector env, the compiled loop, the
  compaction, the tables, the Parquet write and hash) and prints each stage's CPU
  time per env-step and the thread it ran on: where the time goes.
* **Inference**: ``clf-ftc``'s ``predict()`` per call at one env and per env-step at
  1024 envs, beside ``paper-ftc``'s (the anchor), same observations, same run, best
  of interleaved rounds, in CPU time of this process (torch runs on one thread), so
  that time the other processes of a shared machine take is not counted. Goals: <= 3x
  ``paper-ftc`` at one env, <= 1 us per env-step at 1024 envs. The torch path
  (``compiled=False``) is printed beside for reference. ``--data-only`` skips them.
  ``--profile`` prints what one ``predict()`` at 1024 envs spends in each stage of the
  compiled detector's batched path (:meth:`training.fdi.compiled.CompiledMLPDetector.step`)
  and in the cascade (controller and FDI) before it, in the same CPU time, best of rounds.

Each line prints the figure, its anchor and their ratio (the data figures in wall
time, with the process's CPU time beside: on a shared machine other processes take
the cores the writer and drawing threads would use); the figures go to
``benchmarks/results/fdi_speed.json`` (:mod:`speed_results`, which renders
``docs/speed.md``).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import speed_results as sr


def _gen(episodes: int, chunks: int) -> dict[str, tuple[float, float]]:
    """``{name: (labelled env-steps/s wall, CPU seconds of the process)}`` of the data
    figures (module docstring) and of the anchor."""
    from baselines.fdi import paper_ftc
    from maglev_gym.evaluation.rollout import run_vector
    from training.fdi.data import GenerateConfig, fly_chunk, generate, write_parquet
    from training.fdi.episodes import EpisodeConfig, episode_spec

    n_ep = episodes * chunks
    specs = [episode_spec("train", i, EpisodeConfig()) for i in range(n_ep)]
    fly_chunk(specs[:2])  # compile
    fly_chunk(specs[:2], loop="reference")
    out: dict[str, tuple[float, float]] = {}

    def timed(name: str, fn: Any) -> None:
        t, c = time.perf_counter(), time.process_time()
        steps = fn()
        out[name] = (steps / (time.perf_counter() - t), time.process_time() - c)

    def anchor() -> int:
        steps = 0
        for a in range(0, n_ep, episodes):
            part = specs[a:a + episodes]
            res = run_vector(paper_ftc(dt=1e-3, external_isolation=True),
                             [s.scenario for s in part], [s.env_seed for s in part],
                             lambda *_: None, env_kwargs={"dt": 1e-3})
            steps += sum(o["length"] for o in res)
        return steps

    timed("anchor", anchor)
    with tempfile.TemporaryDirectory() as d:
        cfg = GenerateConfig({"train": n_ep}, chunk_size=episodes)
        timed("generate", lambda: generate(Path(d) / "data", cfg, progress=False)[
            "generated_steps_this_run"])
        for name, loop in (("one part", "fused"), ("one part, reference loop", "reference")):
            def one(loop: str = loop) -> int:
                st, ep = fly_chunk(specs[:episodes], loop=loop)
                write_parquet(st, Path(d) / "s.parquet")
                write_parquet(ep, Path(d) / "e.parquet")
                return st.num_rows

            timed(name, one)
    return out


def _stages(episodes: int, chunks: int) -> None:
    """One more ``generate`` run with a CPU timer (of the calling thread) around each of
    its stages; prints each stage's CPU time per env-step and the thread it ran on."""
    import collections
    import threading

    from training.fdi import data, fused

    spent: dict[tuple[str, str], float] = collections.defaultdict(float)
    stages = ((data, "_part_specs", "draw the episodes"),
              (fused, "start_oracle", "build and reset the vector env"),
              (fused, "_fly_block", "compiled loop (controller, oracle, env, columns)"),
              (fused, "compact_padded", "compact the columns"),
              (data, "_tables", "build the Arrow tables"),
              (data, "write_parquet", "Parquet encode, compress, hash and write"))
    saved = [(mod, name, getattr(mod, name)) for mod, name, _ in stages]

    def timed(fn: Any, what: str) -> Any:
        def call(*args: Any, **kwargs: Any) -> Any:
            c = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[(what, threading.current_thread().name.split("_")[0])] += (
                    time.thread_time() - c)
        return call

    try:
        for mod, name, what in stages:
            setattr(mod, name, timed(getattr(mod, name), what))
        with tempfile.TemporaryDirectory() as d:
            cfg = data.GenerateConfig({"train": episodes * chunks}, chunk_size=episodes)
            t, c = time.perf_counter(), time.process_time()
            n = data.generate(Path(d) / "data", cfg, progress=False)["generated_steps_this_run"]
            wall, cpu = time.perf_counter() - t, time.process_time() - c
    finally:
        for mod, name, fn in saved:
            setattr(mod, name, fn)
    print(f"  stages of one generate run ({n:,} env-steps, {n / wall:,.0f} env-steps/s wall, "
          f"{cpu / n * 1e9:.0f} ns CPU per env-step in all), CPU ns per env-step:")
    for (what, thread), sec in sorted(spent.items(), key=lambda kv: -kv[1]):
        print(f"    {sec / n * 1e9:6.0f}  {what} [{thread}]")


def _blocks(episodes: int, blocks: list[int]) -> None:
    """The fused loop's CPU time per env-step for each block size (one part, no write)."""
    from training.fdi import fused
    from training.fdi.data import ColumnBuffers, fly_chunk
    from training.fdi.episodes import EpisodeConfig, episode_spec

    specs = [episode_spec("train", i, EpisodeConfig()) for i in range(episodes)]
    buf = ColumnBuffers()
    fly_chunk(specs, buffers=buf)  # compile, and touch both sets of buffers
    fly_chunk(specs, buffers=buf)
    default = fused.BLOCK
    try:
        for b in blocks:
            fused.BLOCK = b
            c = time.thread_time()
            st, _ = fly_chunk(specs, buffers=buf)
            ns = (time.thread_time() - c) / st.num_rows * 1e9
            print(f"  fused loop, {b} episodes per compiled call: {ns:.0f} ns CPU per "
                  f"env-step ({episodes} episodes, nothing written)")
    finally:
        fused.BLOCK = default


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="shipped")
    ap.add_argument("--episodes", type=int, default=256, help="episodes per part")
    ap.add_argument("--chunks", type=int, default=4, help="parts generated")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved timing rounds")
    ap.add_argument("--torch-threads", type=int, default=None,
                    help="torch's intra-op threads (default: torch's own, one per core); "
                         "on a busy machine 2 threads can cost several times 1 thread's CPU")
    ap.add_argument("--data-only", action="store_true",
                    help="the data-generation figures alone (written only with --result)")
    ap.add_argument("--inference-only", action="store_true",
                    help="the inference figures alone (written only with --result)")
    ap.add_argument("--profile", action="store_true",
                    help="print the inference's per-stage CPU time at 1024 envs")
    ap.add_argument("--stages", action="store_true",
                    help="one more generate run with each stage's CPU time per env-step "
                         "printed (printed, not written)")
    ap.add_argument("--blocks", default="",
                    help="comma-separated episodes per compiled call to time the fused loop "
                         "at (printed, not written), e.g. 16,32,64,128,256")
    sr.add_result_arg(ap, "fdi_speed")
    ap.set_defaults(result=None)
    a = ap.parse_args()
    if a.data_only and a.inference_only:
        ap.error("--data-only and --inference-only exclude each other")
    if a.result is None:
        a.result = "" if a.data_only or a.inference_only else str(sr.RESULTS / "fdi_speed.json")
    load0 = os.getloadavg()[0]
    figs = [] if a.data_only else _inference(a)
    if a.profile and not a.data_only:
        _profile(a)
    if a.inference_only:
        path = sr.write("fdi_speed", figs, a.result, load0, {"torch_threads": _torch_threads()})
        if path:
            print(f"figures: {path}")
        return
    d = _gen(a.episodes, a.chunks)
    (g, g_cpu), (anchor, a_cpu) = d["generate"], d["anchor"]
    met = g >= 1e6
    print(f"data generation ({a.chunks} x {a.episodes} episodes): {g:,.0f} labelled "
          f"env-steps/s incl. writing ({g_cpu:.2f} s CPU); anchor (same loop, nothing kept) "
          f"{anchor:,.0f} ({a_cpu:.2f} s CPU); ratio {g / anchor:.2f}; goal >= 1,000,000: "
          f"{'met' if met else 'missed'}")
    figs.append(sr.figure("labelled FDI data incl. Parquet write", g, "env-steps/s",
                          "the same loop keeping nothing", anchor, g / anchor,
                          "speed / anchor's", ">= 1,000,000 env-steps/s", met))
    for name, what in (("one part", "one part, fused loop, write on the stepping thread"),
                       ("one part, reference loop",
                        "one part, reference loop, write on the stepping thread")):
        v, cpu = d[name]
        print(f"  {what}: {v:,.0f} env-steps/s ({cpu:.2f} s CPU); ratio {v / anchor:.2f}")
        figs.append(sr.figure(f"labelled FDI data, {what}", v, "env-steps/s",
                              "the same loop keeping nothing", anchor, v / anchor,
                              "speed / anchor's"))
    if a.stages:
        _stages(a.episodes, a.chunks)
    if a.blocks:
        _blocks(a.episodes, [int(b) for b in a.blocks.split(",")])
    extra = {} if a.data_only else {"torch_threads": _torch_threads()}
    path = sr.write("fdi_speed", figs, a.result, load0, extra)
    if path:
        print(f"figures: {path}")


def _torch_threads() -> int:
    import torch

    return torch.get_num_threads()


def _inference(a: argparse.Namespace) -> list[dict[str, Any]]:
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
    return figs


def _profile(a: argparse.Namespace, n: int = 1024, reps: int = 20) -> None:
    """Per-stage CPU time of ``clf-ftc``'s ``predict()`` at ``n`` envs (module docstring)."""
    import numpy as np

    from training.fdi.features import SENSORS
    from training.fdi.inference import SHIPPED
    from training.fdi.policy import ClassifierFTC

    pol = ClassifierFTC(SHIPPED if a.model == "shipped" else Path(a.model))
    cd = pol.compiled
    if cd is None or n < cd.BATCH:
        print("profile: the model has no compiled batched path")
        return
    obs = np.tile([0.015, 1.0, 10.0], (n, 1))
    pol.reset()
    _, st = pol.predict(obs)
    _, st = pol.predict(obs, st)
    nc = pol.ctrl.n_states
    start = np.zeros(n, dtype=bool)
    new = st.copy()
    p = np.empty((n, len(SENSORS)), dtype=np.float32)
    stages = {
        "cascade: controller and FDI step": lambda: pol.ctrl.predict(obs, st[:, :nc], start),
        "features, history, normalisation, windows": lambda: cd.batch_inputs(obs, st, start,
                                                                               new),
        "three products (torch addmm, ReLU)": cd.batch_products,
        "softmax numerators (shift, np.exp)": cd.batch_softmax,
        "probabilities, rule, isolation": lambda: cd.batch_rule(st, start, new, p),
    }

    def timer(fn: Any) -> Any:
        def run() -> float:
            t = time.process_time()
            for _ in range(reps):
                fn()
            return (time.process_time() - t) / reps / n

        return run

    t = sr.best_of({"predict": timer(lambda: pol.predict(obs, st)),
                    **{k: timer(f) for k, f in stages.items()}}, max(a.rounds, 9))
    whole = t.pop("predict")
    print(f"profile of clf-ftc predict() at {n} envs (CPU us per env-step, best of rounds): "
          f"{whole * 1e6:.3f} in all")
    for k, v in t.items():
        print(f"  {k:44s} {v * 1e6:6.3f}  ({v / whole:5.1%})")
    rest = whole - sum(t.values())
    name = "the rest (policy glue, state copies)"
    print(f"  {name:44s} {rest * 1e6:6.3f}  ({rest / whole:5.1%})")


if __name__ == "__main__":
    main()
