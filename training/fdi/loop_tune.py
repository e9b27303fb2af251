"""The decision rule's evidence path chosen by in-loop survival on the **val** split.

``python -m training.fdi tune-loop --model DIR --data DIR[,DIR...] [--episodes 200]``

The offline tuning (:func:`training.fdi.decision.tune_rule`) scores isolations on
stored episodes flown by someone else; what the loop needs of a slow fault is an
isolation before the suspension is lost, which only a closed-loop run shows. This
step keeps the rule's threshold, persistence and fast path, and flies ``clf-ftc`` and
``clf-i-ftc`` (:class:`~training.fdi.policy.ClassifierFTC` on the published and the
integral cascade: the rule is shipped in both; their mean is what is compared) with
each candidate evidence path
``(evidence_offset, evidence_threshold)``, each with and without a second isolation
(``second_isolation``: whether a sensor may be added once one is isolated; a false second
isolation switches the published controller to its fail-safe gap estimate)
(:class:`~training.fdi.decision.DecisionRule`)
over the first ``episodes`` fixed scenarios of the **val** split
(:func:`maglev_gym.evaluation.evaluate.evaluate_split`; never test or ood:
:func:`maglev_gym.scenarios.check_training_split`). A candidate is flown only if it
keeps the offline tuning's criterion, no false alarm over the stored val episodes
of ``data`` (the dataset the detector was trained on,
:func:`training.fdi.decision.tune_rule`'s scoring); a path that fires in the
fault-free time of those episodes is recorded and not flown. Among the flown
candidates with no false alarm in the loop it keeps the one with the highest
survival, then the most correct isolations, then the most conservative (highest
offset, then highest threshold, then a second isolation allowed); the rule
offline-tuned (the first candidate) is kept unless another survives more. The flown
``val`` scenarios have one fault each; the stored val episodes' double faults (and the
``ood`` split's near-simultaneous pairs) show what a first-final rule costs there.
The model folder's ``config.json`` gets the chosen rule and the report
(``loop_tuning``), written atomically.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from maglev_gym.errors import MaglevGymError
from maglev_gym.io import write_json
from maglev_gym.scenarios import check_training_split
from training.fdi.dataset import load_arrays
from training.fdi.decision import score_rule
from training.fdi.inference import load_detector
from training.fdi.models import ModelError

__all__ = ["CONTROLLERS", "fly_loops", "tune_loop", "main"]

CONTROLLERS: dict[str, str] = {"clf-ftc": "paper", "clf-i-ftc": "paper-i"}
"""The policies the detector's rule is shipped in, flown per candidate (their cascades)."""
OFFSETS: tuple[float, ...] = (-2.0, -1.0, 0.0, 1.0)
"""Candidate evidence offsets [logit]."""
THRESHOLDS: tuple[float, ...] = (20.0, 50.0, 100.0)
"""Candidate evidence thresholds [logit * samples]."""


_FIGURES = ("survived", "false_alarms", "isolation_correct")


def fly_loops(bundle: Any, split: str, episodes: int) -> dict[str, Any]:
    """``bundle`` flown in every loop of :data:`CONTROLLERS` over the first ``episodes``
    fixed scenarios of ``split``: ``{"survived", "false_alarms", "isolation_correct"}``
    (the mean over the loops), ``"episodes"`` and ``"per_policy"`` (each loop's)."""
    from maglev_gym.evaluation.evaluate import evaluate_split
    from training.fdi.policy import ClassifierFTC

    per = {}
    for name, ctrl in CONTROLLERS.items():  # the loops the detector ships in
        res, _ = evaluate_split(ClassifierFTC(bundle, controller=ctrl), split, episodes,
                                vector=True)
        per[name] = {k: res["metrics"][k] for k in _FIGURES}
    return {**{k: sum((v[k] or 0.0) for v in per.values()) / len(per) for k in _FIGURES},
            "episodes": episodes, "per_policy": per}


def tune_loop(model: str | Path, data: str | Path, episodes: int = 200, split: str = "val",
              offsets: Sequence[float] = OFFSETS, thresholds: Sequence[float] = THRESHOLDS,
              progress: bool = True, max_data_episodes: int | None = None) -> dict[str, Any]:
    """Choose the evidence path by in-loop survival (module docstring).

    Args:
        model: The detector folder (its ``config.json`` is rewritten).
        data: The dataset folder(s) whose **val** split gates candidates offline.
        episodes: Val episodes flown per candidate.
        split: Must be ``"val"``.
        offsets, thresholds: The evidence-path grid.
        progress: Print a line per candidate.
        max_data_episodes: Stored val episodes per dataset folder (``None``: all).

    Raises:
        HeldOutSplitError: ``split`` is ``ood``; ModelError: ``split`` is not ``val``,
            bad ``episodes``.
    """
    check_training_split(split, "the in-loop rule selection (tune-loop)")
    if split != "val":
        raise ModelError(f"split = {split!r}: the rule is selected on 'val' only")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or not 1 <= episodes <= 5000:
        raise ModelError(f"episodes = {episodes!r} must be an integer in [1, 5000]")
    from training.fdi.train import detector_episodes

    path = Path(model)
    bundle = load_detector(path)
    stored = detector_episodes(bundle, load_arrays(data, split, max_data_episodes))
    base = bundle.rule
    cands = [base] + [replace(base, evidence_offset=float(o), evidence_threshold=float(h))
                      for o in offsets for h in thresholds]
    cands += [replace(r, second_isolation=not base.second_isolation) for r in list(cands)]
    rows = []
    for i, rule in enumerate(cands):
        t0 = time.perf_counter()
        off = score_rule(stored, rule)
        row: dict[str, Any] = {"rule": rule.to_dict(),
                               "offline_false_alarm_events": off["false_alarm_events"],
                               "offline_episodes": len(stored)}
        if i == 0 or off["false_alarm_events"] == 0:
            bundle.rule = rule
            row.update(fly_loops(bundle, split, episodes))
        row["wall_s"] = round(time.perf_counter() - t0, 1)
        rows.append(row)
        if progress:
            print(f"[{i + 1}/{len(cands)}] {row}", file=sys.stderr)
    flown = [r for r in rows if "survived" in r]  # the offline-tuned rule and the clean ones
    ok = [r for r in flown if not (r["false_alarms"] or 0) > 0] or rows[:1]

    def key(r: dict[str, Any]) -> tuple[float, ...]:
        ru = r["rule"]
        h = ru["evidence_threshold"]
        return (-(r["survived"] or 0.0), -(r["isolation_correct"] or 0.0),
                -ru["evidence_offset"] if h is not None else -math.inf,
                -(h if h is not None else math.inf),
                -float(ru.get("second_isolation", True)))

    best = min(ok, key=key)
    if (best["survived"] or 0.0) <= (rows[0]["survived"] or 0.0) and rows[0] in ok:
        best = rows[0]
    cfg_path = path / "config.json"
    cfg = json.loads(cfg_path.read_text())
    cfg["rule"] = best["rule"]
    cfg["loop_tuning"] = {"split": split, "episodes": episodes, "data": str(data),
                          "candidates": rows, "chosen": best}
    write_json(cfg, cfg_path)
    return cfg["loop_tuning"]


def main(argv: Sequence[str] | None = None) -> int:
    """Command line (module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m training.fdi tune-loop",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True, help="detector folder (rewritten in place)")
    ap.add_argument("--data", required=True,
                    help="dataset folder(s), comma-separated, whose val split gates each "
                         "candidate offline (no false alarm)")
    ap.add_argument("--episodes", type=int, default=200, help="val episodes per candidate")
    ap.add_argument("--split", default="val", help="the split flown (val only)")
    ap.add_argument("--no-progress", action="store_true", help="no per-candidate lines")
    a = ap.parse_args(argv)
    try:
        rep = tune_loop(a.model, a.data, a.episodes, a.split, progress=not a.no_progress)
    except MaglevGymError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    c = rep["chosen"]
    print(f"{a.model}: rule {c['rule']}; val in the loop: survived {c['survived']:.3f}, "
          f"false alarms {c['false_alarms']}, over {c['episodes']} episodes")
    return 0
