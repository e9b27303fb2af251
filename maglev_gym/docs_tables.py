"""Result tables in ``docs/``: generated blocks filled from committed result files.

A page marks each table of measured figures as a block::

    <!-- generated: NAME (from SOURCE by MODULE:FUNCTION) -->
    ...what FUNCTION renders from SOURCE...
    <!-- end generated: NAME -->

``SOURCE`` is a JSON file relative to the repository root, or a glob (``*``) of them;
``MODULE:FUNCTION`` renders it: it is called with the loaded JSON (a glob: a dict of
relative path to JSON, in path order) and returns Markdown. Renderers live with what they
render (``training.fdi.tables``, ``training.rl.tables``, ...): this module knows no method
and no figure, it only fills blocks. Below every block it writes the line that says where
the figures come from (the file and, for a record, the command that wrote it).

Result files under ``docs/data/`` are **records** written by ``record``, which runs the
project's own command and keeps what it wrote together with the exact command, its
set-up commands, their wall times and the provenance (git commit, package versions,
platform, load average; no date)::

    python -m maglev_gym.docs_tables                      # fill every block of docs/*.md
    python -m maglev_gym.docs_tables --check              # exit 1 where a block differs
    python -m maglev_gym.docs_tables record docs/data/NAME.json [--setup CMD ...] \\
        -- COMMAND ... {out} ...                          # run COMMAND, record its JSON
    python -m maglev_gym.docs_tables rerun docs/data/NAME.json [...]   # the same again

``COMMAND`` writes its JSON to ``{out}`` (a temporary file beside the record).
"""

from __future__ import annotations

import argparse
import glob
import importlib
import json
import os
import re
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from maglev_gym.errors import MaglevGymError
from maglev_gym.io import atomic_write_text, write_json

__all__ = ["DocsTablesError", "ROOT", "DATA", "PAGES", "Block", "blocks", "load_source",
           "render_block", "fill", "fill_pages", "record", "rerun", "records", "main"]

ROOT = Path(__file__).resolve().parents[1]
DATA = "docs/data"
PAGES = ("docs/*.md",)
"""Pages whose blocks the command fills (globs relative to the repository root)."""

RECORD_PACKAGES = ("maglev-gym", "numpy", "scipy", "numba", "gymnasium", "torch",
                   "stable-baselines3", "pyarrow", "ray")

_OPEN = re.compile(r"^<!-- generated: (?P<name>[\w.-]+) \(from (?P<src>\S+) by "
                   r"(?P<fn>[\w.]+:\w+)\) -->\n", re.M)
_ANY_OPEN = re.compile(r"^<!-- generated:", re.M)
_END = "<!-- end generated: {name} -->"


class DocsTablesError(MaglevGymError, ValueError):
    """A malformed block, a missing source or renderer, or a failed record."""


class Block:
    """One generated block of a page: its name, source, renderer and text span."""

    def __init__(self, name: str, source: str, renderer: str, start: int, end: int):
        self.name, self.source, self.renderer = name, source, renderer
        self.start, self.end = start, end  # the body: text[start:end]

    def __repr__(self) -> str:
        return f"Block({self.name!r}, {self.source!r}, {self.renderer!r})"


def blocks(text: str, where: str = "page") -> list[Block]:
    """The generated blocks of ``text`` (markers at the start of a line).

    Raises:
        DocsTablesError: a block without its end marker, or a name used twice.
    """
    out: list[Block] = []
    pos = 0
    while (m := _OPEN.search(text, pos)) is not None:
        end = text.find(_END.format(name=m["name"]), m.end())
        if end < 0:
            raise DocsTablesError(f"{where}: block {m['name']!r} has no "
                                  f"{_END.format(name=m['name'])!r}")
        if any(b.name == m["name"] for b in out):
            raise DocsTablesError(f"{where}: block name {m['name']!r} used twice")
        out.append(Block(m["name"], m["src"], m["fn"], m.end(), end))
        pos = end
    stray = len(_ANY_OPEN.findall(text)) - len(out)
    if stray:
        raise DocsTablesError(f"{where}: {stray} malformed '<!-- generated:' marker(s); the "
                              "form is '<!-- generated: NAME (from SOURCE by MODULE:FUNCTION) "
                              "-->'")
    return out


def load_source(source: str, root: Path = ROOT) -> Any:
    """The JSON of ``source`` (a glob: ``{relative path: JSON}`` in path order).

    Raises:
        DocsTablesError: no such file, or a file that is not JSON.
    """
    def one(p: Path) -> Any:
        try:
            return json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise DocsTablesError(f"source {p}: {exc}") from exc

    if any(c in source for c in "*?["):
        paths = sorted(glob.glob(str(root / source)))
        if not paths:
            raise DocsTablesError(f"source {source!r} matches no file under {root}")
        return {Path(p).relative_to(root).as_posix(): one(Path(p)) for p in paths}
    return one(root / source)


def _renderer(spec: str) -> Callable[[Any], str]:
    mod, _, fn = spec.partition(":")
    try:
        f = getattr(importlib.import_module(mod), fn)
    except (ImportError, AttributeError) as exc:
        raise DocsTablesError(f"renderer {spec!r}: {exc}") from exc
    if not callable(f):
        raise DocsTablesError(f"renderer {spec!r} is not callable")
    return f


def source_line(source: str, data: Any) -> str:
    """The line under a block that says where its figures come from."""
    cmd = data.get("command") if isinstance(data, dict) else None
    tail = f", written by `{cmd}`" if isinstance(cmd, str) else ""
    setup = data.get("setup") if isinstance(data, dict) and tail else None
    if setup:
        tail += " after " + " and ".join(f"`{c}`" for c in setup)
    return f"*Generated from `{source}`{tail}.*"


def render_block(block: Block, root: Path = ROOT) -> str:
    """The body ``block`` should have: its renderer's Markdown and the source line."""
    data = load_source(block.source, root)
    body = _renderer(block.renderer)(data).strip("\n")
    return f"{body}\n\n{source_line(block.source, data)}\n"


def fill(text: str, root: Path = ROOT, where: str = "page") -> str:
    """``text`` with every generated block rendered afresh."""
    out, pos = [], 0
    for b in blocks(text, where):
        out += [text[pos:b.start], render_block(b, root)]
        pos = b.end
    return "".join(out) + text[pos:]


def pages(root: Path = ROOT) -> list[Path]:
    """The pages :data:`PAGES` names."""
    return sorted({Path(p) for g in PAGES for p in glob.glob(str(root / g))})


def fill_pages(root: Path = ROOT, check: bool = False, files: Sequence[Path] = ()) -> list[Path]:
    """Fill the blocks of ``files`` (default: :func:`pages`); returns those that changed
    (with ``check``, the ones that would, and nothing is written)."""
    changed = []
    for p in files or pages(root):
        text = p.read_text(encoding="utf-8")
        new = fill(text, root, str(p))
        if new != text:
            changed.append(p)
            if not check:
                atomic_write_text(p, new)
    return changed


def _provenance(load_before: float) -> dict[str, Any]:
    from maglev_gym.provenance import git_commit, package_versions, platform_info

    return {"git_commit": git_commit(), "versions": package_versions(RECORD_PACKAGES),
            "platform": platform_info(), "load_before": round(load_before, 2),
            "load_after": round(os.getloadavg()[0], 2)}


def _run(cmd: str, root: Path, out: Path | None = None) -> float:
    args = shlex.split(cmd.replace("{out}", shlex.quote(str(out))) if out else cmd)
    if args and args[0] == "python":
        args[0] = sys.executable
    print(f"$ {cmd}", flush=True)
    t0 = time.perf_counter()
    rc = subprocess.run(args, cwd=root).returncode
    if rc != 0:
        raise DocsTablesError(f"{cmd!r} exited with {rc}")
    return time.perf_counter() - t0


def record(path: str | Path, command: str, setup: Sequence[str] = (),
           root: Path = ROOT) -> dict[str, Any]:
    """Run ``setup`` then ``command`` (which writes its JSON to ``{out}``) in ``root`` and
    write the record to ``path`` (atomically; module docstring).

    Raises:
        DocsTablesError: ``command`` has no ``{out}``, a command fails, or writes no JSON.
    """
    if "{out}" not in command:
        raise DocsTablesError(f"the command must write its JSON to '{{out}}': {command!r}")
    path = Path(path)
    target = path if path.is_absolute() else root / path
    target.parent.mkdir(parents=True, exist_ok=True)
    load0 = os.getloadavg()[0]
    setup_s = [round(_run(c, root), 1) for c in setup]
    tmp = target.with_name(f".{target.stem}.{os.getpid()}.out.json")
    try:
        wall = _run(command, root, tmp)
        try:
            result = json.loads(tmp.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise DocsTablesError(f"{command!r} wrote no JSON to {{out}}: {exc}") from exc
    finally:
        tmp.unlink(missing_ok=True)
    try:
        rel = target.resolve().relative_to(root.resolve()).as_posix()
    except ValueError:
        rel = str(target)
    rec = {"name": path.stem, "command": command.replace("{out}", rel),
           "setup": list(setup), "wall_s": {"setup": setup_s, "command": round(wall, 1)},
           "refresh": refresh_command(rel, command, setup),
           "provenance": _provenance(load0), "result": result}
    write_json(rec, target)
    print(f"wrote {rel} ({wall:.0f} s)")
    return rec


def refresh_command(path: str, command: str, setup: Sequence[str] = ()) -> str:
    """The ``record`` command line that writes ``path`` again."""
    parts = ["python -m maglev_gym.docs_tables record", path]
    parts += [f"--setup {shlex.quote(c)}" for c in setup]
    return " ".join(parts) + " -- " + command


def rerun(path: str | Path, root: Path = ROOT) -> dict[str, Any]:
    """Run a record's set-up and command again and rewrite it."""
    old = load_source(str(path), root)
    try:
        cmd = old["refresh"].split(" -- ", 1)[1]
    except (KeyError, TypeError, AttributeError, IndexError) as exc:
        raise DocsTablesError(f"{path} is not a record (no 'refresh' command)") from exc
    return record(path, cmd, old.get("setup") or (), root)


def _join(cmd: Sequence[str]) -> str:
    """``cmd`` as one shell line (one argument: as given), ``{out}`` left unquoted."""
    if len(cmd) == 1:
        return cmd[0]
    return " ".join("{out}" if c == "{out}" else shlex.quote(c) for c in cmd)


def records(recs: dict[str, dict[str, Any]]) -> str:
    """A renderer: every record of a glob, with the command that refreshes it and the wall
    time its commands took when it was written."""
    lines = ["| result file | refresh with | wall time [s] | load average before / after |",
             "| --- | --- | ---: | ---: |"]
    for path, r in recs.items():
        wall = r.get("wall_s") or {}
        total = sum(wall.get("setup") or ()) + (wall.get("command") or 0.0)
        prov = r.get("provenance") or {}
        lines.append(f"| `{path}` | `{r.get('refresh', '-')}` | {total:.0f} | "
                     f"{prov.get('load_before', '-')} / {prov.get('load_after', '-')} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line (module docstring)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["record"]:
        cmd: list[str] = []
        if "--" in argv:
            i = argv.index("--")
            argv, cmd = argv[:i], argv[i + 1:]
        p = argparse.ArgumentParser(prog="python -m maglev_gym.docs_tables record",
                                    description="Run a command that writes JSON to {out} "
                                                "and record it with its provenance.")
        p.add_argument("path", help="the record to write (docs/data/NAME.json)")
        p.add_argument("--setup", action="append", default=[],
                       help="a command to run first (repeatable, in order)")
        a = p.parse_args(argv[1:])
        if not cmd:
            p.error("give the command after '--'")
        record(a.path, _join(cmd), a.setup)
        return 0
    if argv[:1] == ["rerun"]:
        p = argparse.ArgumentParser(prog="python -m maglev_gym.docs_tables rerun",
                                    description="Run the commands of records again.")
        p.add_argument("paths", nargs="+", help="records (docs/data/NAME.json)")
        for path in p.parse_args(argv[1:]).paths:
            rerun(path)
        return 0
    p = argparse.ArgumentParser(
        prog="python -m maglev_gym.docs_tables",
        description="Fill the generated blocks of docs/*.md from their result files "
                    "(subcommands 'record' and 'rerun' write the result files; see the "
                    "module docstring).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--check", action="store_true",
                   help="write nothing; exit 1 if a block differs from what its source gives")
    p.add_argument("files", nargs="*", type=Path, help="pages (default: docs/*.md)")
    a = p.parse_args(argv)
    try:
        changed = fill_pages(ROOT, a.check, a.files)
    except DocsTablesError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for c in changed:
        print(f"{'differs' if a.check else 'wrote'}: {c}")
    if a.check and changed:
        print("run python -m maglev_gym.docs_tables to regenerate", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
