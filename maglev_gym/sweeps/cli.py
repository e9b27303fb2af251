"""The sweep options every sweeping CLI shares: ``--backend``, ``--address``, ``--chunk-size``,
``--work-dir``, ``--no-progress`` (evaluate, leaderboard; dataset generation next)."""

from __future__ import annotations

import argparse
from typing import Any

from maglev_gym.sweeps.backends import BACKENDS, Backend, SweepError, make_backend

__all__ = ["DEFAULT_CHUNK_SIZE", "add_sweep_arguments", "check_sweep_arguments",
           "backend_from_args"]

DEFAULT_CHUNK_SIZE = 32
"""Episodes per task: one native vector env of 32 sub-envs. Large enough that Ray's
per-task overhead (a few ms, docs/scaling.md) is under 1 % of a task, small enough that a
1000-episode evaluation gives ~30 tasks to balance over the workers."""


def add_sweep_arguments(parser: argparse.ArgumentParser,
                        default_chunk_size: int = DEFAULT_CHUNK_SIZE) -> None:
    """Add the sweep options to ``parser`` (a group of their own)."""
    g = parser.add_argument_group("sweep (serial or Ray; docs/scaling.md)")
    g.add_argument("--backend", default="serial", choices=BACKENDS,
                   help="where the chunks of episodes run: 'serial' (this process, default) or "
                        "'ray' (a local Ray, or the cluster of --address); same results")
    g.add_argument("--address", default=None, metavar="ADDR",
                   help="Ray cluster to run on ('auto': the one 'ray start' runs on this "
                        "machine; 'HOST:6379'); default: start a local Ray listening on "
                        "127.0.0.1 only. Anyone who can reach a cluster can run code in it")
    g.add_argument("--chunk-size", type=int, default=default_chunk_size, metavar="N",
                   help=f"episodes per task, run together on the native vector env "
                        f"(default {default_chunk_size})")
    g.add_argument("--work-dir", default=None, metavar="DIR",
                   help="write each finished chunk here (atomically); rerunning the same "
                        "command resumes from it")
    g.add_argument("--no-progress", dest="progress", action="store_false",
                   help="no progress bar over chunks on stderr")


def check_sweep_arguments(args: Any, parser: argparse.ArgumentParser) -> None:
    """Bad values are parser errors naming the value and the allowed range."""
    if args.chunk_size < 1:
        parser.error(f"--chunk-size {args.chunk_size}: must be an integer >= 1 "
                     "(episodes per task)")
    if args.address is not None and args.backend != "ray":
        parser.error(f"--address {args.address}: needs --backend ray "
                     f"(got --backend {args.backend})")
    if args.address is not None and not args.address.strip():
        parser.error("--address '': give a cluster address ('auto', 'HOST:6379') or leave it "
                     "out for a local Ray")


def backend_from_args(args: Any, parser: argparse.ArgumentParser) -> Backend:
    """The backend the options name (checked first); Ray missing is a parser error
    with the install command."""
    check_sweep_arguments(args, parser)
    try:
        return make_backend(args.backend, args.address)
    except SweepError as exc:
        parser.error(f"--backend {args.backend}: {exc}")
