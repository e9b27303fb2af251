""":func:`map_chunks`: a function over chunks on a backend, in chunk order, resumable."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from maglev_gym.sweeps.backends import Backend, SweepError, make_backend
from maglev_gym.sweeps.workdir import WorkDir, fingerprint_of

__all__ = ["map_chunks", "Progress"]


class Progress:
    """A progress bar over chunks on stderr: tqdm where installed (the ``[ray]`` extra),
    else a plain line per tenth of the chunks.

    Args:
        total: Number of chunks.
        initial: Chunks already done (loaded from a work dir).
        desc: Label.
        enabled: ``False``: show nothing.
    """

    def __init__(self, total: int, initial: int = 0, desc: str = "chunks",
                 enabled: bool = True) -> None:
        self.total, self.n, self.desc, self.enabled = total, initial, desc, enabled
        self.bar: Any = None
        self.t0 = time.perf_counter()
        self.next_line = 0
        if not enabled:
            return
        try:
            from tqdm import tqdm
        except ImportError:
            self.line()
            return
        self.bar = tqdm(total=total, initial=initial, desc=desc, unit="chunk", file=sys.stderr,
                        dynamic_ncols=True)

    def line(self) -> None:
        if self.n >= self.next_line or self.n == self.total:
            print(f"{self.desc}: {self.n}/{self.total} chunks "
                  f"({time.perf_counter() - self.t0:.1f} s)", file=sys.stderr, flush=True)
            self.next_line = self.n + max(1, self.total // 10)

    def update(self) -> None:
        """One more chunk done."""
        self.n += 1
        if self.bar is not None:
            self.bar.update(1)
        elif self.enabled:
            self.line()

    def close(self) -> None:
        """End the bar."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def map_chunks(fn: Callable[[Any], Any], chunks: Sequence[Any], *,
               backend: str | Backend = "serial", work_dir: str | Path | None = None,
               fingerprint: str | None = None, what: str = "", progress: bool = True,
               desc: str = "chunks") -> list[Any]:
    """``[fn(c) for c in chunks]``, run on ``backend``, resumable from ``work_dir``.

    The result list is in chunk order whatever order the chunks finished in, and
    holds exactly one result per chunk: a chunk re-run by the backend (its worker
    died) or loaded from the work dir is stored once (a second result for a chunk
    is a :class:`SweepError`, never added).

    Args:
        fn: The chunk function: module-level (or any picklable callable) so a Ray
            worker can load it; a pure function of its chunk, or, where it writes
            files (a dataset's part file), writing them under a name fixed by the
            chunk and atomically, so a re-run overwrites instead of adding.
        chunks: Picklable chunk descriptions (e.g. a dataclass with a policy spec,
            scenarios and seeds).
        backend: ``"serial"``, ``"ray"`` (a local Ray, started and shut down here)
            or a backend instance (:func:`~maglev_gym.sweeps.backends.make_backend`;
            left open: the caller closes it).
        work_dir: Directory where each finished chunk's result is written atomically
            (:class:`~maglev_gym.sweeps.workdir.WorkDir`); chunks found there are not
            run again. ``None``: keep results in memory only.
        fingerprint: Identity of the sweep for the work dir (default:
            :func:`~maglev_gym.sweeps.workdir.fingerprint_of` ``(fn, chunks)``).
        what: Description of the sweep stored in the work dir.
        progress: Show a progress bar over chunks on stderr.
        desc: The bar's label.

    Returns:
        ``fn``'s results, one per chunk, in chunk order.

    Raises:
        SweepError: bad backend, a work dir of another sweep, a chunk answered twice.
        Exception: what ``fn`` raised in a chunk (after the finished chunks were written).
    """
    chunks = list(chunks)
    owned = isinstance(backend, str)
    runner = make_backend(backend) if owned else backend
    if not isinstance(runner, Backend):
        raise SweepError(f"backend {backend!r} is neither a name nor a backend")
    results: dict[int, Any] = {}
    store = None
    if work_dir is not None:
        store = WorkDir(work_dir, fingerprint or fingerprint_of(fn, chunks), len(chunks), what)
        results.update(store.finished())
    todo = [i for i in range(len(chunks)) if i not in results]
    bar = Progress(len(chunks), len(results), desc, enabled=progress and bool(chunks))
    try:
        if todo:
            for j, res in runner.imap_unordered(fn, [chunks[i] for i in todo]):
                i = todo[j]
                if i in results:
                    raise SweepError(f"chunk {i} answered twice by backend {runner.name!r}")
                if store is not None:
                    store.save(i, res)
                results[i] = res
                bar.update()
    finally:
        bar.close()
        if owned:
            runner.close()
    missing = [i for i in range(len(chunks)) if i not in results]
    if missing:
        raise SweepError(f"backend {runner.name!r} returned no result for chunks {missing}")
    return [results[i] for i in range(len(chunks))]
