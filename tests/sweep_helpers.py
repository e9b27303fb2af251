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
    wait_for: int = 0           # before failing, wait (<= 60 s) for this many completions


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
        t_end = time.monotonic() + 60
        while sum(completions(calls).values()) < item.wait_for and time.monotonic() < t_end:
            time.sleep(0.05)
        time.sleep(0.5 if item.wait_for else 0.0)  # let those results reach the driver
        raise Interrupted(f"interrupted at chunk {item.tag}")
    out = run_chunk(item.payload) if isinstance(item.payload, EpisodeChunk) else item.payload ** 2
    calls.mkdir(parents=True, exist_ok=True)
    (calls / f"{item.tag}-{uuid.uuid4().hex}").write_text(str(os.getpid()))
    return out
