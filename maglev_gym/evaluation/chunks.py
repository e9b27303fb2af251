"""Evaluation in chunks of episodes, on any sweep backend, identical to one run.

A :class:`Job` is what becomes one result entry: a policy spec and its episodes
(one scenario and seed each). :func:`run_jobs` cuts every job into chunks of at
most ``chunk_size`` consecutive episodes (:class:`EpisodeChunk`; a chunk never
mixes jobs; ``None``: a job per chunk), runs :func:`run_chunk` over them with
:func:`maglev_gym.sweeps.map_chunks` (serial or Ray, resumable from a work dir),
and joins each job's chunks back in episode order.

The join is exact: sub-env ``i`` of a vector run reset with ``seeds[i]`` and
``scenarios[i]`` reproduces the single env (:mod:`~maglev_gym.evaluation.rollout`),
the per-episode rows are concatenated in order, and the classification counts are
integers merged in order (their summary is sorted), so the result entries equal
those of one unchunked run of the same mode, bit for bit in the JSON, for every
backend and chunk size.

:func:`run_episodes` is the one place that turns a rollout mode (``single``: one
env per episode; ``vector``; ``stream``: vector without traces) into per-episode
rows and counts; :func:`result_entry` builds the entry of the evaluate JSON schema.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from maglev_gym.evaluation.classification import ClassificationCounts, count_records
from maglev_gym.evaluation.interfaces import Policy
from maglev_gym.evaluation.metrics import METRIC_KEYS, TRANSIENT, aggregate, confidence_intervals
from maglev_gym.evaluation.registry import make_policy
from maglev_gym.evaluation.rollout import (
    EpisodeRecord,
    RolloutError,
    rollout,
    rollout_stream,
    rollout_vector,
)
from maglev_gym.scenarios import Scenario
from maglev_gym.sweeps import Backend, map_chunks

__all__ = ["MODES", "EpisodeChunk", "ChunkResult", "Job", "JobOutcome", "run_episodes",
           "run_chunk", "run_jobs", "result_entry", "mode_of"]

MODES = ("single", "vector", "stream")
"""Rollout modes: one env per episode, the native vector env, vector without traces."""


def mode_of(vector: bool, stream: bool) -> str:
    """The mode of the ``vector``/``stream`` flags (``stream`` wins)."""
    return "stream" if stream else "vector" if vector else "single"


def run_episodes(policy: Policy, scenarios: Any, seeds: list[int], *, mode: str,
                 transient: float | None, env_kwargs: dict[str, Any] | None
                 ) -> tuple[list[dict[str, Any]], ClassificationCounts | None,
                            list[EpisodeRecord]]:
    """Per-episode rows, classification counts and (unless streaming) the records.

    Args:
        policy: The policy.
        scenarios: A scenario (name or :class:`Scenario`) for every seed, or a list
            with one per seed.
        seeds: Reset seeds.
        mode: One of :data:`MODES`.
        transient: RMS transient [s] (``None``: the default).
        env_kwargs: Extra env keyword arguments.

    Returns:
        ``(rows {"seed", "scenario", metrics..., "termination_reason"}, counts or None
        without a detector, records (empty when streaming))``.

    Raises:
        RolloutError: unknown mode (and what the rollouts raise).
    """
    if mode == "stream":
        sums, counts = rollout_stream(policy, scenarios, seeds, env_kwargs,
                                      transient=transient)
        rows = [{"seed": e.seed, "scenario": e.scenario, **e.metrics,
                 "termination_reason": e.termination_reason} for e in sums]
        return rows, counts, []
    if mode == "vector":
        records = rollout_vector(policy, scenarios, seeds, env_kwargs)
    elif mode == "single":
        scs = scenarios if isinstance(scenarios, list) else [scenarios] * len(seeds)
        records = [rollout(policy, sc, s, env_kwargs) for sc, s in zip(scs, seeds, strict=True)]
    else:
        raise RolloutError(f"mode {mode!r}: must be one of {list(MODES)}")
    rows = [{"seed": s, "scenario": rec.scenario, **rec.metrics(transient=transient),
             "termination_reason": rec.termination_reason}
            for s, rec in zip(seeds, records, strict=True)]
    return rows, count_records(records), records


def result_entry(rows: list[dict[str, Any]], seeds: Sequence[int], transient: float | None,
                 classification: dict[str, Any] | None, **meta: Any) -> dict[str, Any]:
    """One entry of the evaluate JSON schema (:mod:`~maglev_gym.evaluation.evaluate`)."""
    metric_rows = [{k: r[k] for k in METRIC_KEYS} for r in rows]
    return {**meta, "seeds": list(seeds),
            "transient": TRANSIENT if transient is None else transient,
            "metrics": aggregate(metric_rows), "ci95": confidence_intervals(metric_rows),
            "classification": classification, "per_seed": rows}


@dataclass(frozen=True)
class EpisodeChunk:
    """Consecutive episodes of one job, run together in one task.

    Attributes:
        spec: Policy spec (the policy is made in the task: :func:`make_policy`).
        scenarios: One :class:`Scenario` per episode.
        seeds: One reset seed per episode.
        mode: One of :data:`MODES`.
        transient: RMS transient [s] or ``None``.
        env_kwargs: Extra env keyword arguments, or ``None``.
        episode_counts: Also return each episode's own classification counts (the
            leaderboard's per-episode step rates; not in ``stream`` mode).
    """

    spec: str
    scenarios: tuple[Scenario, ...]
    seeds: tuple[int, ...]
    mode: str = "vector"
    transient: float | None = None
    env_kwargs: dict[str, Any] | None = None
    episode_counts: bool = False


@dataclass
class ChunkResult:
    """What a chunk sends back: no traces, only rows and counts.

    Attributes:
        rows: Per-episode rows (:func:`run_episodes`).
        counts: The chunk's pooled classification counts (``None``: no detector).
        episode_counts: Per-episode counts (``None`` each where the episode has no
            detector output), when the chunk asked for them.
    """

    rows: list[dict[str, Any]]
    counts: ClassificationCounts | None
    episode_counts: list[ClassificationCounts | None] | None = None


@functools.lru_cache(maxsize=16)
def _policy(spec: str) -> Policy:
    """One policy per spec and process (a worker runs many chunks of the same policy);
    the rollouts reset it at every run, as the serial CLI reuses one policy per spec."""
    return make_policy(spec)


def _one_count(rec: EpisodeRecord) -> ClassificationCounts | None:
    if rec.alarm is None or rec.fault_active is None:
        return None
    one = ClassificationCounts(rec.sensor_names)
    one.add_record(rec)
    return one


def run_chunk(chunk: EpisodeChunk) -> ChunkResult:
    """Run a chunk's episodes together (its mode) and score them: the task body."""
    if chunk.episode_counts and chunk.mode == "stream":
        raise RolloutError("episode_counts needs the records: mode 'vector' or 'single'")
    rows, counts, records = run_episodes(_policy(chunk.spec), list(chunk.scenarios),
                                         list(chunk.seeds), mode=chunk.mode,
                                         transient=chunk.transient,
                                         env_kwargs=chunk.env_kwargs)
    per = [_one_count(r) for r in records] if chunk.episode_counts else None
    return ChunkResult(rows, counts, per)


@dataclass(frozen=True)
class Job:
    """A policy on a list of episodes: one result entry.

    Attributes:
        spec: Policy spec.
        scenarios: One :class:`Scenario` per episode.
        seeds: One seed per episode.
        meta: Anything the caller wants back with the outcome (labels, names).
    """

    spec: str
    scenarios: tuple[Scenario, ...]
    seeds: tuple[int, ...]
    meta: dict[str, Any] = field(default_factory=dict, compare=False)


@dataclass
class JobOutcome:
    """A job's chunks joined: rows in episode order, counts merged in order.

    Attributes:
        job: The job.
        rows: Per-episode rows.
        counts: Pooled classification counts (``None``: no detector).
        episode_counts: Per-episode counts, when asked for.
    """

    job: Job
    rows: list[dict[str, Any]]
    counts: ClassificationCounts | None
    episode_counts: list[ClassificationCounts | None] | None


def _join(job: Job, parts: list[ChunkResult]) -> JobOutcome:
    rows = [r for p in parts for r in p.rows]
    counts: ClassificationCounts | None = None
    if all(p.counts is not None for p in parts):
        counts = ClassificationCounts(parts[0].counts.sensor_names)
        for p in parts:
            counts.merge(p.counts)
    per = None
    if all(p.episode_counts is not None for p in parts):
        per = [c for p in parts for c in p.episode_counts]
    return JobOutcome(job, rows, counts, per)


def run_jobs(jobs: Sequence[Job], *, mode: str = "vector", chunk_size: int | None = None,
             transient: float | None = None, env_kwargs: dict[str, Any] | None = None,
             episode_counts: bool = False, backend: str | Backend = "serial",
             work_dir: str | Path | None = None, progress: bool = True,
             what: str = "") -> list[JobOutcome]:
    """Run every job's episodes in chunks on ``backend``; one outcome per job, in order.

    Args:
        jobs: The jobs (each with at least one episode).
        mode: One of :data:`MODES` (Ray runs best with ``vector``/``stream``).
        chunk_size: Episodes per chunk (integer >= 1); ``None``: each job in one chunk.
        transient: RMS transient [s] (``None``: the default).
        env_kwargs: Extra env keyword arguments.
        episode_counts: Also return per-episode classification counts.
        backend: ``"serial"``, ``"ray"`` or a backend instance.
        work_dir: Resume directory (:func:`maglev_gym.sweeps.map_chunks`).
        progress: Progress bar over chunks.
        what: Description stored in the work dir.

    Raises:
        RolloutError: bad mode, chunk size, or a job without episodes.
        maglev_gym.sweeps.SweepError: bad backend or work dir.
    """
    if mode not in MODES:
        raise RolloutError(f"mode {mode!r}: must be one of {list(MODES)}")
    if chunk_size is not None and (isinstance(chunk_size, bool)
                                   or not isinstance(chunk_size, int) or chunk_size < 1):
        raise RolloutError(f"chunk_size = {chunk_size!r}: must be None or an integer >= 1")
    chunks: list[EpisodeChunk] = []
    owner: list[int] = []
    for j, job in enumerate(jobs):
        n = len(job.seeds)
        if n == 0 or len(job.scenarios) != n:
            raise RolloutError(f"job {j} ({job.spec!r}) has {n} seeds and "
                               f"{len(job.scenarios)} scenarios: need one each, >= 1")
        size = n if chunk_size is None else chunk_size
        for a in range(0, n, size):
            chunks.append(EpisodeChunk(job.spec, tuple(job.scenarios[a:a + size]),
                                       tuple(int(s) for s in job.seeds[a:a + size]),
                                       mode, transient, env_kwargs, episode_counts))
            owner.append(j)
    results = map_chunks(run_chunk, chunks, backend=backend, work_dir=work_dir,
                         what=what, progress=progress, desc="episode chunks")
    parts: list[list[ChunkResult]] = [[] for _ in jobs]
    for j, res in zip(owner, results, strict=True):
        parts[j].append(res)
    return [_join(job, p) for job, p in zip(jobs, parts, strict=True)]
