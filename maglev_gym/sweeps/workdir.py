"""A sweep's work directory: each finished chunk's result in its own file, written atomically.

Layout::

    DIR/sweep.json              # {"fingerprint", "chunks", "what"}: which sweep this is
    DIR/chunk-000000.pkl        # the result of chunk 0 (pickle), once it finished
    DIR/chunk-000001.pkl        # ...

A file appears only when its chunk has finished (:func:`maglev_gym.io.atomic_path`:
a sweep killed at any moment leaves whole files), so a rerun of the same sweep
loads those results and runs only the missing chunks; a chunk is stored under its
index once, so nothing is counted twice. ``sweep.json`` holds the sweep's
fingerprint (a hash of the function and of every chunk): a directory written by
another sweep (other policies, seeds, chunk size, ...) is refused, never mixed in.
The fingerprint describes the chunks, not the code they run nor the files they read
(a policy file): after changing those, use a new directory.

The result files are pickles, so the output is bit-for-bit the one of an
uninterrupted run (floats, NaN, inf and types exactly as returned). Load a work
directory only from where you would run code from: unpickling runs code.
"""

from __future__ import annotations

import hashlib
import pickle
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from maglev_gym.io import atomic_write_bytes, read_json_object, write_json
from maglev_gym.sweeps.backends import SweepError

__all__ = ["WorkDir", "fingerprint_of"]

_MANIFEST = "sweep.json"


def fingerprint_of(fn: Callable[[Any], Any], chunks: Sequence[Any]) -> str:
    """SHA-256 of the function's qualified name and the ``repr`` of every chunk.

    Chunks are descriptions (dataclasses, tuples, names, numbers) whose ``repr`` is
    deterministic; give :func:`~maglev_gym.sweeps.map_chunks` a ``fingerprint`` of
    your own for ones whose ``repr`` is not (e.g. containing objects shown by id).
    """
    name = f"{getattr(fn, '__module__', '')}.{getattr(fn, '__qualname__', repr(fn))}"
    h = hashlib.sha256(name.encode())
    for c in chunks:
        h.update(b"\0" + repr(c).encode())
    return h.hexdigest()


class WorkDir:
    """The finished chunks of one sweep in ``path`` (module docstring).

    Args:
        path: The directory (created).
        fingerprint: Which sweep (:func:`fingerprint_of`).
        n_chunks: The sweep's number of chunks.
        what: A description stored in ``sweep.json`` for people (e.g. the command).

    Raises:
        SweepError: ``path`` is a file, or holds another sweep.
    """

    def __init__(self, path: str | Path, fingerprint: str, n_chunks: int,
                 what: str = "") -> None:
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise SweepError(f"work dir {str(self.path)!r} is a file, not a directory")
        self.path.mkdir(parents=True, exist_ok=True)
        self.n_chunks = n_chunks
        manifest = self.path / _MANIFEST
        if manifest.exists():
            old = read_json_object(manifest, "sweep manifest", SweepError)
            if old.get("fingerprint") != fingerprint or old.get("chunks") != n_chunks:
                raise SweepError(
                    f"work dir {str(self.path)!r} holds another sweep ({old.get('what', '')!r}, "
                    f"{old.get('chunks')} chunks, fingerprint {str(old.get('fingerprint'))[:12]}) "
                    f"than this one ({what!r}, {n_chunks} chunks, fingerprint "
                    f"{fingerprint[:12]}): give a new --work-dir or delete that one")
        else:
            write_json({"fingerprint": fingerprint, "chunks": n_chunks, "what": what},
                       manifest)

    def file(self, index: int) -> Path:
        """The result file of chunk ``index``."""
        return self.path / f"chunk-{index:06d}.pkl"

    def finished(self) -> dict[int, Any]:
        """``{index: result}`` of the chunks already written."""
        out: dict[int, Any] = {}
        for i in range(self.n_chunks):
            f = self.file(i)
            if f.is_file():
                try:
                    out[i] = pickle.loads(f.read_bytes())
                except (OSError, pickle.UnpicklingError, EOFError) as exc:
                    raise SweepError(f"cannot read chunk result {str(f)!r}: {exc}; delete it "
                                     "to run that chunk again") from exc
        return out

    def save(self, index: int, result: Any) -> Path:
        """Write chunk ``index``'s result atomically; returns its file."""
        if not 0 <= index < self.n_chunks:
            raise SweepError(f"chunk index {index} outside [0, {self.n_chunks - 1}]")
        return atomic_write_bytes(self.file(index),
                                  pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL))
