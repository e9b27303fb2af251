"""Chunk functions for the sweep tests, importable by Ray workers (tests/ on their path).

Each ``(tag, payload)`` item's successful run leaves a file ``calls/<tag>-<uuid>`` so a
test counts how often each chunk was *completed*; ``crash`` marks the item whose first
attempt kills its worker process (``os._exit``), detected through a marker file.
"""

from __future__ import annotations

import os
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from maglev_gym.evaluation.chunks import EpisodeChunk, run_chunk

WAIT_S = 600.0
"""The longest a failing item waits for the others (a bound on a hang, not a timing)."""


class Interrupted(RuntimeError):
    """The simulated interruption of a sweep."""


@dataclass(frozen=True)
class Item:
    """A chunk of the tests: an evaluation chunk or a number, and what to do with it."""

    tag: int
    payload: Any
    calls: str                  # folder of the completion files
    crash: bool = False         # kill the worker on the first attempt
    fail: bool = False          # raise (an interruption) instead of running
    wait_for: int = 0           # before failing, wait for this many completions ...
    saved_in: str = ""          # ... or, if given, for this many chunk results saved there


def completions(calls: str | Path) -> dict[int, int]:
    """``{tag: number of completed runs}``."""
    out: dict[int, int] = {}
    for f in Path(calls).glob("*-*"):
        tag = int(f.name.split("-")[0])
        out[tag] = out.get(tag, 0) + 1
    return out


def run_item(item: Item) -> Any:
    """Run the item: ``run_chunk`` for an :class:`EpisodeChunk`, ``payload ** 2`` else."""
    calls = Path(item.calls)
    if item.crash:
        marker = calls.parent / f"crashed-{item.tag}"
        if not marker.exists():
            marker.write_text(str(os.getpid()))
            os._exit(1)  # the worker process dies mid-sweep
    if item.fail:
        # Wait on what the test asserts: the driver's saved results (a worker's completion
        # file exists before its result reaches the driver, however long that takes on a
        # busy machine). The deadline only bounds a hang; the test's counts then fail.
        def done() -> int:
            if item.saved_in:
                return len(list(Path(item.saved_in).glob("chunk-*.pkl")))
            return sum(completions(calls).values())

        t_end = time.monotonic() + WAIT_S
        while done() < item.wait_for and time.monotonic() < t_end:
            time.sleep(0.05)
        raise Interrupted(f"interrupted at chunk {item.tag}")
    out = run_chunk(item.payload) if isinstance(item.payload, EpisodeChunk) else item.payload ** 2
    calls.mkdir(parents=True, exist_ok=True)
    (calls / f"{item.tag}-{uuid.uuid4().hex}").write_text(str(os.getpid()))
    return out
