"""Where a result came from: package versions, git commit, platform, date.

Every file that records its provenance (a dataset's manifest, a trained model's
config, a training run's config, the baseline report) takes it from here, so
all of them say the same thing the same way. Anything that cannot be found
(a package not installed, no git checkout) is :data:`MISSING` (JSON ``null``).
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
from collections.abc import Iterable
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["MISSING", "DEFAULT_PACKAGES", "package_versions", "git_commit", "platform_info",
           "provenance", "code_permalink"]

MISSING = None
"""What a field holds when its value cannot be found (JSON ``null``)."""

DEFAULT_PACKAGES: tuple[str, ...] = ("maglev-gym", "numpy", "scipy", "numba", "gymnasium")
"""Distributions every record lists."""

_REPO = Path(__file__).resolve().parents[1]


def package_versions(packages: Iterable[str] = DEFAULT_PACKAGES) -> dict[str, str | None]:
    """``{"python": version, distribution: version or MISSING, ...}`` in ``packages`` order."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for dist in packages:
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = MISSING
    return out


def git_commit(path: str | Path = _REPO) -> str | None:
    """The checkout's ``HEAD`` (``-dirty`` with uncommitted changes to tracked files), or
    :data:`MISSING` outside a git checkout or without git."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=path, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=path, capture_output=True, text=True, timeout=10,
                               check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return MISSING
    return head + ("-dirty" if dirty else "")


def platform_info() -> dict[str, Any]:
    """``system`` (:func:`platform.platform`), ``machine`` and ``cpu_count``."""
    return {"system": platform.platform(), "machine": platform.machine(),
            "cpu_count": os.cpu_count()}


def provenance(packages: Iterable[str] = DEFAULT_PACKAGES) -> dict[str, Any]:
    """The ``date`` (UTC, seconds), ``git_commit``, package ``versions`` and ``platform``."""
    return {"date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "git_commit": git_commit(), "versions": package_versions(packages),
            "platform": platform_info()}


def code_permalink(path: str | Path = _REPO) -> str | None:
    """``<origin URL>/tree/<commit>`` when the checkout has an ``origin`` remote, else
    ``maglev-gym@<commit>``; :data:`MISSING` outside a git checkout."""
    commit = git_commit(path)
    if commit is MISSING:
        return MISSING
    try:
        url = subprocess.run(["git", "remote", "get-url", "origin"], cwd=path,
                             capture_output=True, text=True, timeout=10,
                             check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        url = ""
    if url.startswith("git@") and ":" in url:
        host, rest = url[4:].split(":", 1)
        url = f"https://{host}/{rest}"
    url = url.removesuffix(".git")
    return f"{url}/tree/{commit}" if url.startswith("http") else f"maglev-gym@{commit}"
