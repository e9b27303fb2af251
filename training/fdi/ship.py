"""Ship a trained detector: ``python -m training.fdi ship --model DIR --eval JSON``.

Copies the model folder's ``model.pt`` and ``config.json`` into the package
(:data:`training.fdi.inference.SHIPPED`) and writes its model card
(``card.json``, ``card.md``): the training command and seed, package versions,
training wall time, the val-tuned decision rule, the test figures of the
evaluation JSON (learned beside voting) and a **reproduce** block: ``clf-ftc``
in the loop on a few catalogue scenarios and seeds (first alarm sample,
isolated sensor, survival), which ``tests/test_training_fdi.py`` reruns and
compares exactly.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from maglev_gym.io import read_json_object
from training.fdi.inference import SHIPPED, load_detector, write_card
from training.fdi.models import ModelError

__all__ = ["REPRODUCE_SCENARIOS", "reproduce", "ship", "main"]

REPRODUCE_SCENARIOS: tuple[str, ...] = ("bias-flux", "drift-gap", "noise-flux",
                                        "dropout-current", "nominal-rough")
"""Catalogue scenarios of the card's reproduce block (seeds 0 and 1 each)."""


def reproduce(model: str | Path = SHIPPED, seeds: Sequence[int] = (0, 1)) -> dict[str, Any]:
    """``clf-ftc`` with ``model`` on :data:`REPRODUCE_SCENARIOS`: per scenario and seed
    ``[first alarm sample or -1, isolated sensor, survived]``."""
    from maglev_gym.evaluation.rollout import rollout_vector
    from training.fdi.policy import ClassifierFTC

    out: dict[str, Any] = {}
    for sc in REPRODUCE_SCENARIOS:
        recs = rollout_vector(ClassifierFTC(model), sc, list(seeds))
        out[sc] = [[int(np.argmax(r.alarm)) if r.alarm.any() else -1, int(r.isolated[-1]),
                    bool(r.truncated and not r.terminated)] for r in recs]
    return out


def _fmt(v: Any, ms: bool = False) -> str:
    if v is None or (isinstance(v, float) and v != v):
        return "n/a"
    return f"{v * 1e3:.0f} ms" if ms else f"{v:.3f}"


def ship(model: str | Path, eval_json: str | Path, out: str | Path = SHIPPED,
         loop_json: str | Path | None = None) -> dict[str, Any]:
    """Copy ``model`` into ``out`` and write its card (module docstring).

    Raises:
        ModelError: ``model`` does not load.
    """
    model = Path(model)
    b = load_detector(model)
    ev = read_json_object(eval_json, "evaluation", ModelError)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for f in ("model.pt", "config.json"):
        shutil.copyfile(model / f, out / f)
    cfg = b.config
    args = cfg.get("args", {})
    cmd = ("python -m training.fdi train " + " ".join(
        f"--{k.replace('_', '-')} {v}" for k, v in args.items()
        if k not in ("extra", "out") and v is not None and not isinstance(v, bool)))
    learned = next(k for k in ev["methods"] if k != "voting")
    figs = {m: {k: ev["methods"][m][k] for k in (
        "detection_rate", "correct_diagnosis_rate", "correct_diagnosis_rate_final",
        "correct_type_rate", "false_alarm_events", "fault_free_hours",
        "false_alarms_per_hour_upper95", "detection_delay_median", "detection_delay_p90")}
        for m in ("voting", learned)}
    card = {"name": "clf-ftc", "kind": b.kind, "hyperparameters": b.hp,
            "rule": b.rule.to_dict(), "train_command": cmd, "seed": args.get("seed"),
            "versions": cfg.get("versions"), "train_wall_s": cfg.get("train_wall_s"),
            "tune_wall_s": cfg.get("tune_wall_s"), "dataset": args.get("data"),
            "dataset_manifest": cfg.get("dataset_manifest"), "val": cfg["tuning"]["val"],
            "test_split": {"split": ev["split"], "episodes": ev["episodes"], "figures": figs},
            "reproduce": reproduce(out)}
    lt = cfg.get("loop_tuning")
    if lt:
        data = f"--data {lt['data']} " if lt.get("data") else ""
        card["loop_tuning"] = {"command": f"python -m training.fdi tune-loop --model <model> "
                                          f"{data}--episodes {lt['episodes']}",
                               "chosen": lt["chosen"]}
    nt = cfg.get("noise_tuning")
    nr = cfg.get("noise_reference")
    if nt:
        card["noise_tuning"] = {"command": f"python -m training.fdi tune-noise --model <model> "
                                           f"--data {nt['data']} --episodes {nt['episodes']}",
                                "chosen": nt["chosen"],
                                "reference": nr}
    if loop_json is not None:
        card["loop"] = read_json_object(loop_json, "loop figures", ModelError)
    lines = [f"# Model card: clf-ftc ({b.kind})", "",
             "The learned isolation of `clf-ftc` (`training/fdi/`). Trained with:", "",
             f"    {cmd}", "",
             *([f"then its rule's evidence path chosen in the loop on val: "
                f"`{card['loop_tuning']['command']}`", ""] if lt else []),
             *([f"then its noise scaling's reference fitted on train, its quantile chosen "
                f"in the loop on val: `{card['noise_tuning']['command']}` (quantile "
                f"{nt['chosen']}; none: no scaling)", ""] if nt else []),
             f"Training {card['train_wall_s']:.0f} s on 2 CPU cores, seed {card['seed']}; "
             f"decision rule tuned on val: {b.rule.to_dict()}. `clf-ftc` (paper-ftc's "
             "cascade) and `clf-i-ftc` (paper-i-ftc's) fly the same detector.", "",
             f"## Offline, {ev['split']} split ({ev['episodes']} episodes), beside voting", "",
             "| method | detection | first diagnosis | final | type | false alarms (h) | "
             "FA/h 95 % ub | delay median | p90 |", "|---|---|---|---|---|---|---|---|---|"]
    for m, f in figs.items():
        lines.append(f"| {m} | {_fmt(f['detection_rate'])} | "
                     f"{_fmt(f['correct_diagnosis_rate'])} | "
                     f"{_fmt(f['correct_diagnosis_rate_final'])} | "
                     f"{_fmt(f['correct_type_rate'])} | {f['false_alarm_events']} "
                     f"({f['fault_free_hours']:.2f}) | "
                     f"{_fmt(f['false_alarms_per_hour_upper95'])} | "
                     f"{_fmt(f['detection_delay_median'], True)} | "
                     f"{_fmt(f['detection_delay_p90'], True)} |")
    lines += ["", "Versions: " + ", ".join(f"{k} {v}" for k, v in
                                          (card["versions"] or {}).items()), ""]
    write_card(out, card, "\n".join(lines) + "\n")
    return card


def main(argv: Sequence[str] | None = None) -> int:
    """Command line (module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m training.fdi ship")
    ap.add_argument("--model", required=True, help="trained model folder")
    ap.add_argument("--eval", required=True, help="its `evaluate --json` output")
    ap.add_argument("--loop", default=None, help="optional in-the-loop figures JSON")
    ap.add_argument("--out", default=str(SHIPPED), help="destination (the package's)")
    a = ap.parse_args(argv)
    try:
        card = ship(a.model, a.eval, a.out, a.loop)
    except ModelError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"shipped {a.model} -> {a.out}: {card['kind']}, rule {card['rule']}")
    return 0
