"""Serial vs Ray for a 1000-episode evaluation, measured in one run on one machine.

The sweep: ``paper-ftc`` on the test split's first 1000 fixed scenarios (episode
``i`` with seed ``i``), each shortened to ``--duration`` seconds (default 1 s,
1000 steps: short episodes, so the per-task overhead shows), in chunks of
``--chunk-size`` episodes on the native vector env
(:func:`maglev_gym.evaluation.chunks.run_jobs`). Timed:

* ``serial``: every chunk in this process, for each chunk size (a vector env of 125
  sub-envs steps faster per episode than one of 8);
* ``ray``: the same chunks as Ray tasks on a local Ray with ``--workers`` CPUs,
  after a warm-up in which every worker process has started and run a chunk (the
  package and numba's cached kernels loaded: the cold start is reported apart), for
  each chunk size;
* serial and Ray alternate, ``--rounds`` times per chunk size, and each keeps its
  best time: on a shared machine both then see the same moments of its load;
* a Ray round trip of no-op tasks (the bare per-task cost).

It checks that every Ray run's per-episode rows equal the serial ones (bit for
bit, JSON) and prints the speed-up over serial at the same chunk size and the per-task overhead
``(workers * t_ray - t_serial) / tasks`` (the CPU time a task costs beyond its
episodes, with perfect balancing). Run::

    python benchmarks/ray_scaling.py [--episodes 1000] [--duration 1.0] [--workers 2]
        [--chunk-size 64 --chunk-size 125] [--rounds 2] [--json results/ray_scaling.json]

The best chunk size's speed-up (goal >= 1.7x on 2 workers) also goes to
``benchmarks/results/ray_scaling.json`` (:mod:`speed_results`).

Needs the ``[ray]`` extra. Figures depend on what else runs on the machine; the
load average before and after is printed with them.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from typing import Any

import speed_results as sr

from maglev_gym.evaluation.chunks import Job, run_jobs
from maglev_gym.io import dumps_json, write_json
from maglev_gym.scenarios import Scenario, fixed_split
from maglev_gym.sweeps import RayBackend, map_chunks


def _noop(x: int) -> int:
    return x


def _warm(job: Job) -> int:
    """A Ray task that runs ``job``'s episodes, then holds its worker a moment so that
    the other warm-up tasks go to the other workers; returns the worker's process id."""
    run_jobs([job], mode="vector", chunk_size=None, progress=False)
    time.sleep(0.5)
    return os.getpid()


def _warm_workers(backend: Any, workers: int, duration: float) -> int:
    """Run warm-up tasks until ``workers`` distinct processes have run one (at most 5
    sweeps); returns how many did."""
    pids: set[int] = set()
    for _ in range(5):
        pids |= set(map_chunks(_warm, _jobs(1, duration) * (2 * workers), backend=backend,
                               progress=False))
        if len(pids) >= workers:
            break
    return len(pids)


def _jobs(episodes: int, duration: float) -> list[Job]:
    scs = tuple(Scenario.from_dict(dict(sc.to_dict(), duration=duration))
                for sc in fixed_split("test", episodes))
    return [Job("paper-ftc", scs, tuple(range(episodes)))]


def _timed(jobs: list[Job], chunk: int, backend: Any) -> tuple[float, str]:
    t0 = time.perf_counter()
    (out,) = run_jobs(jobs, mode="vector", chunk_size=chunk, backend=backend, progress=False)
    return time.perf_counter() - t0, dumps_json(out.rows)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the benchmark (module docstring); returns the figures."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--duration", type=float, default=1.0, help="episode length [s]")
    p.add_argument("--workers", type=int, default=2, help="CPUs of the local Ray")
    p.add_argument("--chunk-size", type=int, action="append", dest="chunks",
                   help="episodes per task (repeatable; default 64, 125)")
    p.add_argument("--rounds", type=int, default=2,
                   help="alternating serial / Ray runs per chunk size (best kept)")
    p.add_argument("--noop-tasks", type=int, default=200)
    p.add_argument("--json", default=None)
    sr.add_result_arg(p, "ray_scaling")
    args = p.parse_args(argv)
    chunks = args.chunks or [64, 125]
    jobs = _jobs(args.episodes, args.duration)
    load0 = os.getloadavg()
    steps = args.episodes * round(args.duration / 1e-3)
    print(f"{args.episodes} episodes of {args.duration:g} s (paper-ftc, test split), "
          f"{os.cpu_count()} CPUs, load average {load0[0]:.2f}, {platform.processor() or ''}")
    _timed(_jobs(4, args.duration), 4, "serial")  # warm up this process (numba, policy)
    rows: list[dict[str, Any]] = []
    ref = ""
    with RayBackend(num_cpus=args.workers) as backend:
        t0 = time.perf_counter()
        backend.connect()
        t_init = time.perf_counter() - t0
        t0 = time.perf_counter()
        warmed = _warm_workers(backend, args.workers, args.duration)
        t_warm = time.perf_counter() - t0
        print(f"ray cold start: init {t_init:.2f} s, {warmed} workers started and warm "
              f"(import, load kernels, one chunk each) {t_warm:.2f} s")
        t0 = time.perf_counter()
        map_chunks(_noop, list(range(args.noop_tasks)), backend=backend, progress=False)
        t_noop = time.perf_counter() - t0
        noop = args.workers * t_noop / args.noop_tasks
        print(f"no-op task round trip: {1e3 * t_noop / args.noop_tasks:.2f} ms per task "
              f"({args.noop_tasks} tasks), {1e3 * noop:.2f} ms CPU per task on "
              f"{args.workers} workers")
        for c in chunks:
            t_serial = t_ray = float("inf")
            same = True
            for _ in range(max(1, args.rounds)):
                ts, got = _timed(jobs, c, "serial")  # the vector env's speed depends on
                if ref and got != ref:  # its size: serial per chunk size
                    raise SystemExit(f"serial result with chunk {c} differs from chunk "
                                     f"{chunks[0]}")
                ref = got
                tr, got_ray = _timed(jobs, c, backend)
                same = same and got_ray == ref
                t_serial, t_ray = min(t_serial, ts), min(t_ray, tr)
            n_tasks = -(-args.episodes // c)
            over = (args.workers * t_ray - t_serial) / n_tasks
            rows.append({"chunk_size": c, "tasks": n_tasks, "serial_s": t_serial, "ray_s": t_ray,
                         "speedup": t_serial / t_ray, "overhead_per_task_ms": 1e3 * over,
                         "identical_to_serial": same})
            print(f"chunk {c:4d} ({n_tasks:4d} tasks): serial {t_serial:.2f} s "
                  f"({steps / t_serial:,.0f} env-steps/s), ray {t_ray:.2f} s, speed-up "
                  f"{t_serial / t_ray:.2f}x on {args.workers} workers, overhead "
                  f"{1e3 * over:+.1f} ms per task, identical to serial: {same}")
            if not same:
                raise SystemExit("Ray result differs from serial")
    load1 = os.getloadavg()
    print(f"load average after: {load1[0]:.2f}")
    out = {"episodes": args.episodes, "duration": args.duration, "workers": args.workers,
           "rounds": args.rounds, "cpus": os.cpu_count(), "ray_init_s": t_init,
           "ray_warmup_s": t_warm, "noop_ms_per_task": 1e3 * t_noop / args.noop_tasks,
           "runs": rows, "load_before": load0[0], "load_after": load1[0]}
    if args.json:
        write_json(out, args.json)
    best = max(rows, key=lambda r: r["speedup"])
    goal = 1.7 if args.workers == 2 else None
    fig = sr.figure(f"evaluation sweep on Ray, {args.workers} workers, best chunk size "
                    f"({best['chunk_size']} episodes)", best["ray_s"], "s", "serial, same chunks",
                    best["serial_s"], best["speedup"], "speed-up over anchor",
                    ">= 1.7x" if goal else "", best["speedup"] >= goal if goal else None)
    path = sr.write("ray_scaling", [fig], args.result, load0[0],
                    {"identical_to_serial": all(r["identical_to_serial"] for r in rows)})
    if path:
        print(f"figures: {path}")
    return out


if __name__ == "__main__":
    main()
