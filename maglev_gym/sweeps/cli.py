"""The sweep options every sweeping CLI shares: ``--backend``, ``--address``, ``--chunk-size``,
``--work-dir``, ``--no-progress`` (evaluate, leaderboard; dataset generation next)."""

from __future__ import annotations

import argparse
from typing import Any

from maglev_gym.sweeps.backends import BACKENDS, Backend, SweepError, make_backend

__all__ = ["DEFAULT_CHUNK_SIZE", "add_sweep_arguments", "check_sweep_arguments",
           "backend_from_args", "chunk_size_of"]

DEFAULT_CHUNK_SIZE = 64
"""Episodes per Ray task: one native vector env of 64 sub-envs. The vector env steps an
episode faster the more sub-envs it has (1000 one-second episodes, serial: 16 s in
chunks of 8, 6.5 s of 32, 4.1 s of 64, 3.1 s of 125; docs/scaling.md), and Ray's
per-task cost is ~1 ms; 64 keeps most of that speed while a 1000-episode evaluation
still gives 16 tasks to spread over workers. The serial backend, with nothing to
spread, runs each job (a policy on a scenario's seeds, or on a split) in one chunk
unless ``--chunk-size`` is given."""


def chunk_size_of(args: Any) -> int | None:
    """``--chunk-size``, else :data:`DEFAULT_CHUNK_SIZE` on Ray and ``None`` (a job per
    chunk) serially."""
    if args.chunk_size is not None:
        return args.chunk_size
    return DEFAULT_CHUNK_SIZE if args.backend == "ray" else None


def add_sweep_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the sweep options to ``parser`` (a group of their own)."""
    g = parser.add_argument_group("sweep (serial or Ray; docs/scaling.md)")
    g.add_argument("--backend", default="serial", choices=BACKENDS,
                   help="where the chunks of episodes run: 'serial' (this process, default) or "
                        "'ray' (a local Ray, or the cluster of --address); same results")
    g.add_argument("--address", default=None, metavar="ADDR",
                   help="Ray cluster to run on ('auto': the one 'ray start' runs on this "
                        "machine; 'HOST:6379'); default: start a local Ray listening on "
                        "127.0.0.1 only. Anyone who can reach a cluster can run code in it")
    g.add_argument("--chunk-size", type=int, default=None, metavar="N",
                   help=f"episodes per task, run together on the native vector env (default: "
                        f"{DEFAULT_CHUNK_SIZE} with --backend ray; serial: a policy's episodes "
                        "of one scenario or split in one chunk); the results never change")
    g.add_argument("--work-dir", default=None, metavar="DIR",
                   help="write each finished chunk here (atomically); rerunning the same "
                        "command resumes from it")
    g.add_argument("--no-progress", dest="progress", action="store_false",
                   help="no progress bar over chunks on stderr")


def check_sweep_arguments(args: Any, parser: argparse.ArgumentParser) -> None:
    """Bad values are parser errors naming the value and the allowed range."""
    if args.chunk_size is not None and args.chunk_size < 1:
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
