"""What a result file records about the code that made it: package versions and git commit."""

from __future__ import annotations

import importlib.metadata
import platform
import subprocess
from pathlib import Path

__all__ = ["package_versions", "git_commit", "code_permalink"]

_PACKAGES = ("maglev-gym", "numpy", "scipy", "numba", "gymnasium", "torch",
             "stable_baselines3")


def package_versions(packages: tuple[str, ...] = _PACKAGES) -> dict[str, str | None]:
    """``{"python": ..., package: version or None when not installed}``."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in packages:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def git_commit() -> str | None:
    """The checkout's ``HEAD`` (``-dirty`` with uncommitted changes); ``None`` outside git."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, capture_output=True, text=True, timeout=10,
                               check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("-dirty" if dirty else "") if head else None


def code_permalink() -> str | None:
    """``<origin URL>/tree/<commit>`` when the checkout has an ``origin`` remote, else
    ``maglev-gym@<commit>``; ``None`` outside git."""
    commit = git_commit()
    if commit is None:
        return None
    try:
        url = subprocess.run(["git", "remote", "get-url", "origin"],
                             cwd=Path(__file__).resolve().parents[1], capture_output=True,
                             text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        url = ""
    if url.startswith("git@") and ":" in url:
        host, path = url[4:].split(":", 1)
        url = f"https://{host}/{path}"
    url = url.removesuffix(".git")
    return f"{url}/tree/{commit}" if url.startswith("http") else f"maglev-gym@{commit}"
