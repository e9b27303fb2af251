"""``python -m training.fdi SUBCOMMAND``: the FDI's CLI (``--help`` lists them).

* ``generate --out DIR [--train N --val N --test N --chunk-size N --seed S]
  [--backend serial|ray --address ADDR]``: the Parquet dataset
  (:mod:`training.fdi.data`), its chunks serial or on Ray;
* ``train --data DIR --model mlp|tcn|gru --out DIR [...]``: one detector
  (:mod:`training.fdi.train`, every option there);
* ``tune-loop --model DIR --data DIR``: the decision rule's evidence path chosen
  by in-loop survival on the validation split (:mod:`training.fdi.loop_tune`);
* ``tune-noise --model DIR --data DIR``: the noise scaling's reference levels, fitted
  on the training split, their quantile chosen in the loop on val (:mod:`training.fdi.noise`);
* ``evaluate --model PATH|shipped --split test --episodes N --json PATH``: the
  learned detector beside the voting FDI (:mod:`training.fdi.evaluate`);
* ``tune-cusum --data DIR --out JSON``: ``cusum-ftc``'s CUSUM parameters, on the
  validation split only (:mod:`training.fdi.cusum_tune`);
* ``ship --model DIR --eval JSON``: copy a model into the package with its card
  (:mod:`training.fdi.ship`);
* ``minari --data DIR --split SPLIT --dataset-id maglev/<name>-v0``: one split as a
  Minari dataset (:mod:`training.fdi.minari_export`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from maglev_gym.subcommands import lazy
from training.fdi.episodes import DataError, EpisodeConfig


def _generate(argv: Sequence[str]) -> int:
    from training.fdi.data import GenerateConfig, generate

    ap = argparse.ArgumentParser(prog="python -m training.fdi generate",
                                 description="Write the classifier dataset (Parquet).")
    ap.add_argument("--out", required=True, help="output folder (resumed if it exists)")
    ap.add_argument("--train", type=int, default=1024, help="training episodes")
    ap.add_argument("--val", type=int, default=256, help="validation episodes")
    ap.add_argument("--test", type=int, default=512, help="test episodes")
    ap.add_argument("--chunk-size", type=int, default=256, help="episodes per vector run/file")
    ap.add_argument("--seed", type=int, default=0, help="dataset seed, 0-9")
    ap.add_argument("--flyer", default="oracle",
                    help="'oracle' (published FTC, ground-truth isolation) or a detector "
                         "folder (clf-ftc flies, ground truth as fallback: a DAgger round)")
    ap.add_argument("--oracle-delay", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                    help="oracle (fallback) isolation delay range [s] (default 0 0.05)")
    ap.add_argument("--exclude-type", default=None,
                    help="leave this fault type out of every split (a held-out-type study)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    from maglev_gym.sweeps import BACKENDS, SweepError, make_backend

    ap.add_argument("--backend", default="serial", choices=BACKENDS,
                    help="where the chunks run: 'serial' (default) or 'ray' (a local Ray on "
                         "127.0.0.1, or the cluster of --address); the same bytes either way")
    ap.add_argument("--address", default=None, metavar="ADDR",
                    help="Ray cluster address ('auto', 'HOST:6379'); anyone who can reach a "
                         "cluster can run code in it")
    a = ap.parse_args(argv)
    try:
        backend = make_backend(a.backend, a.address)
    except SweepError as exc:
        ap.error(f"--backend {a.backend}: {exc}")
    try:
        ekw = {} if a.oracle_delay is None else {"oracle_delay": tuple(a.oracle_delay)}
        if a.exclude_type is not None:
            from maglev_gym.faults import FAULT_TYPES

            if a.exclude_type not in FAULT_TYPES:
                raise DataError(f"--exclude-type {a.exclude_type!r}; allowed: {FAULT_TYPES}")
            ekw["fault_types"] = tuple(t for t in FAULT_TYPES if t != a.exclude_type)
        cfg = GenerateConfig({"train": a.train, "val": a.val, "test": a.test}, a.chunk_size,
                             EpisodeConfig(seed=a.seed, **ekw), a.flyer)
        m = generate(a.out, cfg, progress=not a.no_progress, backend=backend)
    except DataError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        backend.close()
    rate = m["generated_steps_this_run"] / max(m["wall_s_this_run"], 1e-9)
    print(f"wrote {a.out}: {m['generated_steps_this_run']} steps in {m['wall_s_this_run']:.1f} s "
          f"({rate:,.0f} labelled env-steps/s incl. writing); content hash "
          f"{m['content_hash'][:16]}")
    return 0


COMMANDS = {
    "generate": ("write the labelled episodes as a Parquet dataset (train/val/test splits)",
                 _generate),
    "train": ("train one detector (mlp, tcn or gru) on a dataset, its rule tuned on val",
              lazy("training.fdi.train")),
    "tune-loop": ("choose the rule's evidence path by in-loop survival on the val split",
                  lazy("training.fdi.loop_tune")),
    "tune-noise": ("fit the noise scaling's reference on train, its quantile chosen on val",
                   lazy("training.fdi.noise")),
    "evaluate": ("score a detector beside the voting FDI on stored test episodes",
                 lazy("training.fdi.evaluate")),
    "tune-cusum": ("tune cusum-ftc's CUSUM tests on the validation split (val only)",
                   lazy("training.fdi.cusum_tune")),
    "ship": ("copy a trained detector into the package with its model card",
             lazy("training.fdi.ship")),
    "minari": ("export a split of a dataset as a Minari dataset (offline RL)",
               lazy("training.fdi.minari_export")),
}
"""``{subcommand: (one-line summary, runner)}``."""


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch to a subcommand; returns the exit status (0 after ``--help``)."""
    from maglev_gym.subcommands import dispatch

    return dispatch("python -m training.fdi",
                    "The learned fault detector: dataset, training, evaluation, shipping, "
                    "export.", COMMANDS, argv)


if __name__ == "__main__":
    sys.exit(main())
