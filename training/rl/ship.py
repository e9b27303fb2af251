"""Ship a trained run's best policy with its model card: ``python -m training.rl ship``.

``python -m training.rl ship --run results/rl/ppo-residual --name ppo-residual`` copies
the run's ``best/`` policy directory into ``training/rl/models/<name>/`` and writes
``card.json`` and ``card.md`` there: the training command, seed, package versions and
wall time (from the run's ``config.json`` and ``run.json``), the val and test split
figures (:func:`~maglev_gym.evaluation.evaluate_split`, the harness's loop,
episode ``i`` with seed ``i``) and a few reference episodes (:data:`REFERENCE`) whose
figures the test suite reproduces from the shipped files.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path
from typing import Any

from maglev_gym.evaluation import evaluate_split, rollout
from maglev_gym.io import atomic_write_text, read_json_object, write_json
from training.rl.policy import load_policy_dir
from training.rl.registration import MODELS_DIR

__all__ = ["REFERENCE", "CARD_KEYS", "reference_figures", "trained_by", "ship", "main"]

REFERENCE = (("nominal-rough", 0), ("nominal-gradient", 0), ("bias-gap", 1))
"""(scenario, seed) of the episodes a card records exactly (and the tests reproduce)."""
CARD_KEYS = ("survived", "zddot_rms", "gap_rms", "gap_peak", "u_peak")
"""Figures a card gives per split."""
FILES = ("policy.pth", "model.json", "pipeline.json", "normalize.json", "model.zip")


def reference_figures(policy: Any) -> list[dict[str, Any]]:
    """:data:`CARD_KEYS` of each :data:`REFERENCE` episode (single-env rollouts)."""
    out = []
    for sc, seed in REFERENCE:
        m = rollout(policy, sc, seed, record_signals=False).metrics()
        out.append({"scenario": sc, "seed": seed, **{k: m[k] for k in CARD_KEYS}})
    return out


def _command(args: dict[str, Any]) -> str:
    parts = ["python -m training.rl train"]
    for k, v in args.items():
        if k in ("resume", "progress"):
            continue
        parts.append(f"--{k.replace('_', '-')} {v}")
    return " ".join(parts)


def _fmt(v: Any, key: str) -> str:
    if v is None:
        return "-"
    scale = 1e3 if key in ("gap_rms", "gap_peak") else 1.0
    return f"{v * scale:.4g}"


def trained_by(meta: dict[str, Any], cfg: dict[str, Any]) -> str:
    """What produced a policy directory's weights (the card's ``trained_by``, the
    leaderboard's "trained by" column): the RL algorithm and the env steps of the kept
    network, or the behaviour cloning when no RL update was kept. Name a shipped model
    after it."""
    algo = str(meta["algo"]).upper()
    steps = int(meta.get("timesteps") or 0)
    bc = cfg["args"].get("bc_baseline", "none")
    residual = cfg["pipeline"].get("residual")
    if steps <= int(cfg["args"]["n_envs"]):  # the network before any RL update
        if bc != "none":
            return f"behaviour cloning of {bc} (no {algo} update kept)"
        return f"untrained {algo} network" + (f" (residual on {residual})" if residual else "")
    text = f"{algo}, {steps:,} env steps"
    if bc != "none":
        text += f", from a behaviour clone of {bc}"
    return text + (f" (residual on {residual})" if residual else "")


def ship(run: str | Path, name: str, episodes: int = 20, dest: Path | None = None
         ) -> dict[str, Any]:
    """Copy ``run/best`` to ``dest/name`` (default the package's models) and write its card."""
    run = Path(run)
    src = run / "best"
    cfg = read_json_object(run / "config.json", "run config")
    log = read_json_object(run / "run.json", "run log")
    out = (dest or MODELS_DIR) / name
    out.mkdir(parents=True, exist_ok=True)
    for f in FILES:
        if (src / f).is_file():
            shutil.copyfile(src / f, out / f)
    pol = load_policy_dir(out)
    figs = {}
    for split in ("val", "test"):
        res, _ = evaluate_split(pol, split, episodes, vector=True, stream=True)
        figs[split] = {"episodes": episodes,
                       **{k: res["metrics"][k] for k in CARD_KEYS},
                       **{f"{k}_ci95": res["ci95"].get(k) for k in CARD_KEYS}}
    meta = read_json_object(out / "model.json", "model description")
    card = {"name": name, "algo": meta["algo"], "pipeline": cfg["pipeline"],
            "policy_kwargs": cfg["policy_kwargs"], "command": _command(cfg["args"]),
            "seed": cfg["args"]["seed"], "env_seed": cfg["env_seed"],
            "model_seed": cfg["model_seed"], "versions": cfg["versions"],
            "train_wall_s": log["wall_s_total"], "train_parts": len(log["parts"]),
            "timesteps_trained": log["timesteps"], "best_at_timesteps": meta.get("timesteps"),
            "selection": "val split, survival first, then zddot_rms",
            "val": figs["val"], "test": figs["test"],
            "reference_episodes": reference_figures(load_policy_dir(out))}
    notes = []
    if any(p.get("stopped") for p in log["parts"]):
        notes.append("The run was stopped before --timesteps (SIGTERM/SIGINT or --max-minutes); "
                     "the best val model up to then ships.")
    if (meta.get("timesteps") or 0) <= int(cfg["args"]["n_envs"]):
        notes.append("The best val model is the network before any RL update"
                     + (f": the behaviour clone of {cfg['args']['bc_baseline']}; RL fine-tuning "
                        "did not beat it on val within the budget."
                        if cfg["args"].get("bc_baseline", "none") != "none" else
                        " (for a residual: the baseline itself)."))
    card["notes"] = notes
    card["trained_by"] = trained_by(meta, cfg)
    write_json(card, out / "card.json")
    rows = "\n".join(f"| {s} | " + " | ".join(_fmt(figs[s][k], k) for k in CARD_KEYS) + " |"
                     for s in ("val", "test"))
    md = f"""# `{name}` ({meta['algo'].upper()}, {'residual on ' + str(cfg['pipeline']['residual'])
                                             if cfg['pipeline']['residual'] else 'end-to-end'})

Trained by: {card['trained_by']}.

The run (seed {cfg['args']['seed']}; env seed {cfg['env_seed']}, model seed
{cfg['model_seed']} from `numpy.random.SeedSequence`):

```bash
{card['command']}
```

Training: {log['timesteps']:,} env steps in {log['wall_s_total'] / 60:.1f} min wall time
({len(log['parts'])} part(s)) on this machine's 2 CPU cores (torch threads
{cfg['args']['threads']}); best val model at {meta.get('timesteps'):,} steps.
Versions: torch {cfg['versions'].get('torch')}, stable-baselines3
{cfg['versions'].get('stable_baselines3')}, gymnasium {cfg['versions'].get('gymnasium')},
numpy {cfg['versions'].get('numpy')}, commit {(cfg['versions'].get('git_commit') or '?')[:10]}.

Figures ({episodes} episodes of each split, episode `i` seed `i`, the harness's metrics,
RMS after 0.5 s; gap in mm):

| split | survived | zddot_rms [m/s²] | gap_rms [mm] | gap_peak [mm] | u_peak [V] |
| --- | ---: | ---: | ---: | ---: | ---: |
{rows}

{chr(10).join("Note: " + n for n in notes)}

Reproduce: `python -m training.rl ship --run <run dir> --name {name}`; load with
`make_policy("{name}")` (weights only: `policy.pth` via `torch.load(weights_only=True)`,
`normalize.json` as arrays). `model.zip` is the SB3 zip (a pickle) for SB3 users.
"""
    atomic_write_text(out / "card.md", md)
    return card


def main(argv: list[str] | None = None) -> int:
    """CLI: ``ship --run DIR --name NAME [--episodes 20]``."""
    p = argparse.ArgumentParser(prog="python -m training.rl ship")
    p.add_argument("--run", required=True, help="training run directory (with best/)")
    p.add_argument("--name", required=True, help="registered name of the shipped model")
    p.add_argument("--episodes", type=int, default=20, help="val/test episodes for the card")
    a = p.parse_args(argv)
    card = ship(a.run, a.name, a.episodes)
    print({s: {k: card[s][k] for k in CARD_KEYS} for s in ("val", "test")})
    return 0
