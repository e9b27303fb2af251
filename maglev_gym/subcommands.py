"""One dispatcher for command lines made of subcommands (``python -m training.fdi ...``).

:func:`dispatch` prints the subcommands with one line each for ``--help`` / ``-h``
(exit status 0) and for a missing or unknown subcommand (status 2, on stderr), and
otherwise runs the chosen one with the remaining arguments. Each subcommand is given
as ``(one-line summary, runner)``; the runner takes the argument list and returns an
exit status (``None`` is 0), so it may import its module lazily.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping, Sequence

__all__ = ["dispatch", "help_text", "lazy"]

Runner = Callable[[list[str]], "int | None"]


def lazy(module: str, name: str = "main") -> Runner:
    """A runner that imports ``module`` only when its subcommand is chosen and calls its
    ``name(argv)`` (so ``--help`` of the dispatcher imports nothing heavy)."""
    def run(argv: list[str]) -> int | None:
        import importlib

        return getattr(importlib.import_module(module), name)(argv)

    return run


def help_text(prog: str, description: str, commands: Mapping[str, tuple[str, Runner]]) -> str:
    """The help page: usage, description, one line per subcommand."""
    width = max(len(c) for c in commands)
    lines = [f"usage: {prog} {{{','.join(commands)}}} [options]", "", description, "",
             "subcommands:"]
    lines += [f"  {name.ljust(width)}  {summary}" for name, (summary, _) in commands.items()]
    lines += ["", f"'{prog} <subcommand> --help' lists its options and their defaults."]
    return "\n".join(lines)


def dispatch(prog: str, description: str, commands: Mapping[str, tuple[str, Runner]],
             argv: Sequence[str] | None = None) -> int:
    """Run the subcommand named by ``argv[0]`` (``sys.argv[1:]`` by default).

    Returns:
        The subcommand's exit status; 0 after ``--help``; 2 for a missing or
        unknown subcommand (the help then goes to stderr, naming the bad value).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-h", "--help"):
        print(help_text(prog, description, commands))
        return 0
    if not argv or argv[0] not in commands:
        what = "a subcommand is required" if not argv else f"unknown subcommand {argv[0]!r}"
        print(f"{prog}: error: {what}; choose from {list(commands)}\n", file=sys.stderr)
        print(help_text(prog, description, commands), file=sys.stderr)
        return 2
    return int(commands[argv[0]][1](argv[1:]) or 0)
