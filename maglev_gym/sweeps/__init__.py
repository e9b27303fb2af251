"""Sweeps over chunks of episodes, serial or on Ray, with identical results.

One call, :func:`map_chunks` ``(fn, chunks, backend=..., work_dir=...)``, runs a
function over a list of chunk descriptions and returns its results **in chunk
order**. Whatever the backend (:mod:`~maglev_gym.sweeps.backends`: ``"serial"`` in
this process, ``"ray"`` as Ray tasks on a local Ray or a cluster), the result list
is the same, so anything assembled from it (a metrics JSON) is bit for bit the
serial one. A chunk is a *batch of episodes* run inside one task on the native
vector env, never one task per episode.

* **Faults.** A Ray task whose worker dies is re-run (``max_retries``, default 3);
  each chunk's result is stored once, by index: nothing is counted twice or lost.
* **Resume.** With ``work_dir`` each finished chunk's result is written atomically
  to its own file (:mod:`~maglev_gym.sweeps.workdir`); a rerun of the same sweep
  loads them and runs only the rest. A work dir of another sweep is refused.
* **Progress.** A bar over chunks on stderr (tqdm with the ``[ray]`` extra, else
  plain lines); Ray's dashboard where ``ray[default]`` is installed.
* **Ray** is imported only when the ``ray`` backend runs (``pip install -e
  ".[ray]"``). A Ray the tools start listens on 127.0.0.1 only, with token
  authentication (:func:`~maglev_gym.sweeps.backends.start_local_ray`).
* **CLIs**: :func:`~maglev_gym.sweeps.cli.add_sweep_arguments` gives ``--backend``,
  ``--address``, ``--chunk-size``, ``--work-dir``, ``--no-progress``;
  :func:`~maglev_gym.sweeps.cli.backend_from_args` checks them and makes the backend.

The evaluation harness plugs in through
:func:`maglev_gym.evaluation.chunks.run_jobs` (``python -m maglev_gym.evaluate``
and ``python -m maglev_gym.leaderboard``).

**Writing a plug-in** (e.g. classifier dataset generation: a chunk = a list of
episode specs -> one Parquet part file)::

    from dataclasses import dataclass
    from maglev_gym.io import atomic_path
    from maglev_gym.sweeps import map_chunks

    @dataclass(frozen=True)
    class PartSpec:                        # picklable, deterministic repr
        index: int
        scenarios: tuple                   # Scenario objects, one per episode
        seeds: tuple[int, ...]             # from numpy.random.SeedSequence, fixed up front
        out_dir: str

    def write_part(part: PartSpec) -> dict:           # module level: Ray can load it
        recs = rollout_vector(make_policy("paper-ftc"), list(part.scenarios),
                              list(part.seeds))        # one vector env per chunk
        path = f"{part.out_dir}/part-{part.index:05d}.parquet"   # name fixed by the chunk
        with atomic_path(path) as tmp:                 # a retried task overwrites it
            table_of(recs).to_parquet(tmp)
        return {"path": path, "rows": ..., "episodes": len(part.seeds)}

    parts = [PartSpec(i, scs[a:a + 64], seeds[a:a + 64], "data/fdi")
             for i, a in enumerate(range(0, len(seeds), 64))]
    manifest = map_chunks(write_part, parts, backend=args.backend_obj,
                          work_dir="data/fdi/.sweep")  # resumable; in part order

Rules for ``fn``: module level (or another picklable callable); depends on its
chunk only (draw seeds and scenarios before chunking, so the chunking never changes
which seeds an episode gets); returns a small picklable result; writes any file
atomically under a name fixed by the chunk. An RL seed sweep is the same pattern
with a chunk = one ``(algorithm, settings, seed, out_dir)`` training run (one task
each, ``task_options={"num_cpus": k}`` on :class:`RayBackend` for multi-threaded
training); Ray Tune is left for the scheduler-driven hyperparameter search.
"""

from maglev_gym.sweeps.backends import (
    BACKENDS,
    RAY_INSTALL_HINT,
    Backend,
    RayBackend,
    SerialBackend,
    SweepError,
    make_backend,
    start_local_ray,
)
from maglev_gym.sweeps.mapping import map_chunks
from maglev_gym.sweeps.workdir import WorkDir, fingerprint_of

__all__ = ["BACKENDS", "RAY_INSTALL_HINT", "Backend", "RayBackend", "SerialBackend",
           "SweepError", "make_backend", "start_local_ray", "map_chunks", "WorkDir",
           "fingerprint_of"]
