"""The one atomic writer and the one JSON encoder of the project.

Every result file (JSON, CSV, Markdown, PNG, checkpoints) is written through
:func:`atomic_path`: the data go to a temporary file in the destination's
folder, are flushed to disk, and only then replace the destination with
``os.replace``. A run killed at any moment leaves either the old file or the
new one, never a torn one, and the temporary file is removed on any failure.

:func:`to_jsonable` is the one encoder: numpy arrays and scalars become
Python values, non-finite floats become ``null`` (an undefined figure stays
undefined, never ``0``), paths become strings, dataclasses dicts, sets sorted
lists. :func:`write_json` writes strict JSON (``allow_nan=False``) with it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "to_jsonable",
    "dumps_json",
    "write_json",
    "read_json_object",
]


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``.

    Args:
        path: Destination file (its folder is created).
        suffix: Extension the temporary file keeps (e.g. ``".png"`` for a
            writer that infers the format from the name).

    Raises:
        Whatever the body raises; the temporary file is removed and ``path``
        is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp{suffix}")
    try:
        yield tmp
        if tmp.exists():
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (:func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def to_jsonable(obj: Any) -> Any:
    """``obj`` as plain JSON values (module docstring); recursive."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, (set, frozenset)):
        return [to_jsonable(v) for v in sorted(obj, key=repr)]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return to_jsonable(dataclasses.asdict(obj))
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise TypeError(f"cannot encode {type(obj).__name__} {obj!r} as JSON")


def dumps_json(data: Any, indent: int | None = 2) -> str:
    """Strict JSON text of ``to_jsonable(data)`` (no ``NaN``/``Infinity`` tokens)."""
    return json.dumps(to_jsonable(data), indent=indent, allow_nan=False)


def write_json(data: Any, path: str | Path) -> Path:
    """Write ``data`` as strict JSON to ``path`` atomically; returns the path."""
    return atomic_write_text(path, dumps_json(data) + "\n")


def read_json_object(path: str | Path, what: str, error: type[Exception] = ValueError,
                     key: str | None = None) -> Any:
    """The JSON object in ``path`` (or its entry ``key``), with typed, named errors.

    Args:
        path: The file.
        what: What the file is, for the messages (e.g. ``"controller file"``).
        error: The exception type to raise (the caller's typed error).
        key: An entry the object must hold; it is returned instead of the object.

    Raises:
        error: unreadable file (including one that is not UTF-8 text, e.g. a zip),
            not valid JSON, not an object, or without ``key``.
    """
    name = str(path)
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"cannot read {what} {name!r}: {exc}") from exc
    except json.JSONDecodeError as exc:
        raise error(f"{what} {name!r} is not valid JSON: {exc}") from exc
    if not isinstance(data, dict) or (key is not None and key not in data):
        need = "an object" + ("" if key is None else f" with {key!r}")
        raise error(f"{what} {name!r} must hold {need}")
    return data if key is None else data[key]
