"""Whether the compiled (numba) kernels are cached yet, to warn before a first run.

The kernels are compiled on first use and cached on disk (``cache=True``: beside the
sources in ``__pycache__``, or under ``NUMBA_CACHE_DIR``). A first evaluation spends
most of its first minute compiling; :func:`compile_notice` says so beforehand.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["kernels_cached", "compile_notice"]

_MARKERS = ("functional.vector_step-*.nbi", "functional.batch_step-*.nbi")


def kernels_cached() -> bool:
    """True when the env's main compiled kernels are in numba's on-disk cache."""
    roots = [Path(__file__).resolve().parent / "__pycache__"]
    if os.environ.get("NUMBA_CACHE_DIR"):
        roots.append(Path(os.environ["NUMBA_CACHE_DIR"]))
    for marker in _MARKERS:
        if not any(next(r.rglob(marker), None) is not None for r in roots if r.is_dir()):
            return False
    return True


def compile_notice() -> str | None:
    """A one-line warning for a first run (``None`` when the kernels are cached)."""
    if kernels_cached():
        return None
    return ("first run: compiling the numba kernels (about 30-90 s, once; they are cached "
            "for later runs), so the progress bar stays at 0 meanwhile")
