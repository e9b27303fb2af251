"""Seed and hyperparameter sweeps of ``training.rl train`` runs, serial or on Ray.

``python -m training.rl sweep --out DIR --seeds 0,1,2 [--grid KEY=V1,V2 ...] [--set KEY=V ...]
[--backend serial|ray --address ADDR] [--no-progress]``

Each **trial** is one :func:`training.rl.train.train` run: one point of the grid (the
cartesian product of the ``--grid`` values) and one seed, in its own folder
``DIR/<key=value,...>/seed-<s>`` (``DIR/base/seed-<s>`` without a grid). The trials
are the chunks of :func:`maglev_gym.sweeps.map_chunks`: one task each (a training run
is already a batch of episodes on the native vector env), run in this process or as
Ray tasks (``--backend ray``: a local Ray on 127.0.0.1 with token authentication,
or the cluster of ``--address``).

**Resumable.** A trial whose folder holds a finished run (``run.json`` with
``"finished": true``) is not run again; one with a checkpoint continues with
``--resume``; the others start afresh. So an interrupted sweep, rerun with the same
command, picks up where it stopped, with nothing lost or counted twice: the trials
write only into their own folders, atomically (the training run's own rule).

**Results.** ``DIR/sweep.json`` (atomically): per trial its settings, seed, folder and
run summary (timesteps, wall time, the best val figures); per grid point the mean and
standard deviation over seeds of the best val survival and ride quality. Trials are
listed in grid-then-seed order whatever the backend, and each is a deterministic
function of its settings and seed, so the file does not depend on the backend.

Ray Tune is not used: the grid and the seeds are fixed up front, which plain tasks
serve with the same backend layer as the evaluation; a scheduler-driven search
(ASHA, PBT) would be Tune's job.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from maglev_gym.errors import MaglevGymError
from maglev_gym.io import read_json_object, write_json

__all__ = ["Trial", "trials_of", "run_trial", "sweep", "main", "SweepArgsError"]


class SweepArgsError(MaglevGymError, ValueError):
    """Bad sweep arguments (the message names the value and what is allowed)."""


@dataclass(frozen=True)
class Trial:
    """One training run of the sweep: ``training.rl`` arguments (as a sorted tuple of pairs)."""

    point: tuple[tuple[str, Any], ...]
    seed: int
    args: tuple[tuple[str, Any], ...]

    @property
    def out(self) -> str:
        return dict(self.args)["out"]


def _parse_value(field: dataclasses.Field, text: str) -> Any:
    typ = {"int": int, "float": float, "str": str, "bool": lambda s: s.lower() in
           ("1", "true", "yes")}.get(str(field.type), str)
    try:
        return typ(text)
    except ValueError as exc:
        raise SweepArgsError(f"{field.name}={text!r}: not a {field.type}") from exc


def _fields() -> dict[str, dataclasses.Field]:
    from training.rl.train import Args

    return {f.name: f for f in dataclasses.fields(Args)}


def trials_of(out: str | Path, seeds: Sequence[int], grid: dict[str, list[str]],
              fixed: dict[str, str]) -> list[Trial]:
    """The sweep's trials in grid-then-seed order (module docstring).

    Raises:
        SweepArgsError: an unknown training argument, a bad value, ``out``/``seed``/
            ``resume`` set by hand, or no seeds.
    """
    fields = _fields()
    for key in (*grid, *fixed):
        if key not in fields:
            raise SweepArgsError(f"unknown training argument {key!r}; allowed: "
                                 f"{sorted(fields)}")
        if key in ("out", "seed", "resume"):
            raise SweepArgsError(f"{key!r} is set by the sweep for each trial")
    if not seeds:
        raise SweepArgsError("seeds: give at least one seed")
    base = {k: _parse_value(fields[k], v) for k, v in fixed.items()}
    base.setdefault("progress", False)
    keys = sorted(grid)
    out = Path(out)
    trials = []
    for values in itertools.product(*(grid[k] for k in keys)):
        point = tuple((k, _parse_value(fields[k], v)) for k, v in zip(keys, values,
                                                                       strict=True))
        name = ",".join(f"{k}={v}" for k, v in point) or "base"
        for s in seeds:
            args = {**base, **dict(point), "seed": int(s),
                    "out": str(out / name / f"seed-{int(s)}")}
            trials.append(Trial(point, int(s), tuple(sorted(args.items()))))
    return trials


def run_trial(trial: Trial) -> dict[str, Any]:
    """Run (resume, or skip when finished) one trial; its summary (module level: Ray runs it)."""
    from training.rl.train import Args, train

    args = dict(trial.args)
    out = Path(args["out"])
    run = out / "run.json"
    if run.is_file():
        done = read_json_object(run, "run log", SweepArgsError)
        if done.get("finished"):
            return {"point": dict(trial.point), "seed": trial.seed, "out": str(out),
                    "summary": _stable(done), "skipped": True}
    resume = (out / "checkpoints").is_dir() and any((out / "checkpoints").iterdir())
    summary = train(Args(**args, resume=resume))
    return {"point": dict(trial.point), "seed": trial.seed, "out": str(out),
            "summary": _stable(summary), "skipped": False}


def _stable(summary: dict[str, Any]) -> dict[str, Any]:
    """The backend-independent part of a run summary (no wall times or commands)."""
    return {"timesteps": summary.get("timesteps"), "finished": summary.get("finished"),
            "best": summary.get("best")}


def _aggregate(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        groups.setdefault(",".join(f"{k}={v}" for k, v in r["point"].items()) or "base",
                          []).append(r)
    out = []
    for name, rs in groups.items():
        row: dict[str, Any] = {"point": name, "seeds": [r["seed"] for r in rs]}
        for key in ("survived", "zddot_rms"):
            vals = [r["summary"]["best"][key] for r in rs if r["summary"].get("best")]
            n = len(vals)
            mean = sum(vals) / n if n else math.nan
            sd = math.sqrt(sum((v - mean) ** 2 for v in vals) / (n - 1)) if n > 1 else math.nan
            row[f"best_{key}_mean"], row[f"best_{key}_sd"] = mean, sd
        out.append(row)
    return out


def sweep(out: str | Path, trials: list[Trial], backend: Any = "serial",
          progress: bool = True) -> dict[str, Any]:
    """Run ``trials`` on ``backend`` and write ``out/sweep.json`` (module docstring)."""
    from maglev_gym.sweeps import map_chunks

    results = map_chunks(run_trial, trials, backend=backend, progress=progress,
                         desc="training runs")
    res = {"trials": results, "by_point": _aggregate(results)}
    Path(out).mkdir(parents=True, exist_ok=True)
    write_json({"trials": [{k: v for k, v in r.items() if k != "skipped"} for r in results],
                "by_point": res["by_point"]}, Path(out) / "sweep.json")
    return res


def _pairs(items: Sequence[str], what: str) -> dict[str, str]:
    out = {}
    for it in items:
        key, sep, val = it.partition("=")
        if not sep or not key.strip():
            raise SweepArgsError(f"{what} {it!r}: expected KEY=VALUE")
        out[key.strip().replace("-", "_")] = val
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Command line (module docstring)."""
    from maglev_gym.sweeps import BACKENDS, SweepError, make_backend

    ap = argparse.ArgumentParser(prog="python -m training.rl sweep",
                                 description="Seed / hyperparameter sweep of training runs.")
    ap.add_argument("--out", required=True, help="sweep folder (one sub-folder per trial)")
    ap.add_argument("--seeds", default="0", help="comma-separated seeds (default 0)")
    ap.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                    help="a training argument and its values (repeat: cartesian product)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a training argument for every trial (e.g. algo=ppo)")
    ap.add_argument("--backend", default="serial", choices=BACKENDS)
    ap.add_argument("--address", default=None, metavar="ADDR",
                    help="Ray cluster address; anyone who can reach it can run code in it")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    try:
        seeds = [int(s) for s in a.seeds.split(",") if s.strip()]
    except ValueError:
        ap.error(f"--seeds {a.seeds!r}: expected comma-separated integers")
    try:
        grid = {k: [v for v in vals.split(",") if v] for k, vals in
                _pairs(a.grid, "--grid").items()}
        trials = trials_of(a.out, seeds, grid, _pairs(a.set, "--set"))
        backend = make_backend(a.backend, a.address)
    except (SweepArgsError, SweepError) as exc:
        ap.error(str(exc))
    try:
        res = sweep(a.out, trials, backend, progress=not a.no_progress)
    finally:
        backend.close()
    for row in res["by_point"]:
        print(f"{row['point']}: seeds {row['seeds']}: best val survival "
              f"{row['best_survived_mean']:.3f} (sd {row['best_survived_sd']:.3f}), ride "
              f"{row['best_zddot_rms_mean']:.3f} m/s^2")
    return 0


if __name__ == "__main__":
    sys.exit(main())
