"""Training runs: ``python -m training.rl train --algo ppo --residual paper-ftc ...``.

cleanrl-style: every option is a field of :class:`Args` with its docstring (the
``--help`` text is read from them). A run directory ``--out`` holds:

* ``config.json``: the arguments, the derived seeds and the package versions;
* ``logs/progress.csv`` and TensorBoard events (SB3's ``configure``);
* ``evaluations.json`` and ``best/``: the val-split benchmark metrics at every
  evaluation and the best policy directory (:mod:`training.rl.callbacks`);
* ``checkpoints/``: SB3 zips and ``VecNormalize`` statistics (and the replay
  buffer for SAC/TD3) every ``--checkpoint-freq`` steps, at the end and when the
  run is stopped (SIGTERM, SIGINT or ``--max-minutes``);
* ``run.json``: the wall time of every part (``--resume`` appends one).

``--resume`` continues from the latest checkpoint: the model, its optimiser, the
normalisation statistics, the step count, the eval history and the best score;
the env episodes in flight at the checkpoint are restarted (the checkpoint's
own files are pickles this run wrote).

Seeding: ``numpy.random.SeedSequence(seed)`` gives the env seed (sub-env ``i``
reset with ``env_seed + i``; the train-split sampler draws from each sub-env's
generator) and the model seed (torch, SB3).
"""

from __future__ import annotations

import dataclasses
import json
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from maglev_gym.errors import MaglevGymError
from maglev_gym.io import read_json_object, write_json
from maglev_gym.provenance import git_commit, package_versions, platform_info
from training.fields import field_docs
from training.rl.algorithms import ALGORITHMS

__all__ = ["Args", "TrainError", "parse_args", "train", "main", "RUN_PACKAGES"]

RUN_PACKAGES = ("maglev-gym", "numpy", "numba", "gymnasium", "torch", "stable_baselines3",
                "scipy")
"""Distributions whose versions a run's ``config.json`` records."""


class TrainError(MaglevGymError, ValueError):
    """A bad training argument (names the value and the allowed range)."""


@dataclass
class Args:
    """Arguments of ``python -m training.rl train``."""

    algo: str = "ppo"
    """Algorithm: ppo, sac or td3."""
    residual: str = "paper-ftc"
    """Baseline the policy corrects (a registered policy name), or 'none' for end-to-end."""
    authority: float = 90.0
    """Voltage span of a residual's correction [V] (end-to-end: the env's 300 V)."""
    timesteps: int = 2_000_000
    """Total env steps (over all envs) of the run, resumed parts included."""
    n_envs: int = 64
    """Number of parallel envs (one native vector env)."""
    seed: int = 0
    """Root seed (numpy SeedSequence) of the env and the model."""
    out: str = "results/rl/run"
    """Run directory."""
    resume: bool = False
    """Continue from the latest checkpoint in --out."""
    frame_stack: int = 4
    """Frames in the feature history."""
    integral_tau: float = 1.0
    """Time constant of the leaky gap-error integral feature [s]."""
    learning_rate: float = 3e-4
    """Adam learning rate."""
    gamma: float = 0.99
    """Discount factor."""
    net_arch: str = "64,64"
    """Hidden layer widths, comma separated (actor and critic)."""
    activation: str = "tanh"
    """Hidden activation: tanh, relu or elu."""
    n_steps: int = 256
    """PPO: steps per env per rollout."""
    batch_size: int = 4096
    """Minibatch size (PPO) / batch size (SAC, TD3)."""
    n_epochs: int = 5
    """PPO: epochs per rollout."""
    gae_lambda: float = 0.95
    """PPO: GAE lambda."""
    clip_range: float = 0.2
    """PPO: clip range."""
    ent_coef: float = 0.0
    """PPO: entropy coefficient."""
    log_std_init: float = -1.0
    """PPO: initial log std of the Gaussian (-1: std 0.37 of the authority)."""
    buffer_size: int = 300_000
    """SAC/TD3: replay buffer size."""
    learning_starts: int = 10_000
    """SAC/TD3: env steps before the first update."""
    gradient_steps: int = 4
    """SAC/TD3: gradient steps per vector step (n_envs transitions)."""
    sac_ent_coef: str = "auto_0.1"
    """SAC: entropy coefficient ('auto_<initial>' learns it, or a number)."""
    tau: float = 0.005
    """SAC/TD3: target network soft-update rate."""
    train_r_factor: str = "0.9,1.3"
    """Training plant: coil-resistance factor range low,high (coil heating)."""
    train_payload: str = "-0.02,0.02"
    """Training plant: payload range low,high as a fraction of the carriage mass."""
    fault_prob: float = 0.8
    """Probability that a training episode has a fault (train split)."""
    termination_penalty: float = 0.0
    """Reward paid (negated) on a terminal step."""
    w_gap: float = 1.0
    """Reward weight of the gap term (the env's default 1)."""
    w_acc: float = 1.0
    """Reward weight of the ride-acceleration term (the env's default 1)."""
    w_current: float = 0.1
    """Reward weight of the current term (the env's default 0.1)."""
    eval_freq: int = 200_000
    """Env steps between val-split evaluations."""
    eval_episodes: int = 20
    """Val-split episodes per evaluation."""
    checkpoint_freq: int = 500_000
    """Env steps between checkpoints."""
    max_minutes: float = 0.0
    """Stop this part after this many minutes (0: no limit); a checkpoint is written."""
    bc_baseline: str = "none"
    """End-to-end only: controller to imitate before RL (behaviour cloning), or 'none'."""
    bc_steps: int = 3000
    """Behaviour cloning: vector steps of baseline data (n_envs samples each)."""
    bc_noise: float = 0.05
    """Behaviour cloning: std of the noise on the baseline's applied action."""
    bc_epochs: int = 20
    """Behaviour cloning: epochs of the MSE fit."""
    actor_warmup: int = 0
    """PPO: env steps at the start during which only the critic learns (the actor is frozen)."""
    threads: int = 1
    """torch threads."""
    progress: bool = True
    """Show a progress bar."""


def _pair(name: str, text: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError as exc:
        raise TrainError(f"--{name.replace('_', '-')} = {text!r} must be 'low,high'") from exc
    return a, b


def check_args(args: Args) -> Args:
    """Validate ``args``.

    Raises:
        TrainError: a value out of its range (named with the range).
    """
    if args.algo not in ALGORITHMS:
        raise TrainError(f"--algo {args.algo!r} unknown; allowed: {list(ALGORITHMS)}")
    for name in ("timesteps", "n_envs", "frame_stack", "n_steps", "batch_size", "n_epochs",
                 "buffer_size", "eval_freq", "eval_episodes", "checkpoint_freq", "threads",
                 "gradient_steps", "bc_steps", "bc_epochs"):
        v = getattr(args, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise TrainError(f"--{name.replace('_', '-')} = {v!r} must be an integer >= 1")
    if args.seed < 0:
        raise TrainError(f"--seed = {args.seed!r} must be an integer >= 0")
    for name, lo, hi in (("gamma", 0.0, 1.0), ("gae_lambda", 0.0, 1.0),
                         ("fault_prob", 0.0, 1.0)):
        v = getattr(args, name)
        if not lo <= v <= hi:
            raise TrainError(f"--{name.replace('_', '-')} = {v!r} must be in [{lo}, {hi}]")
    ent = args.sac_ent_coef
    try:
        ok = float(ent.removeprefix("auto_") if ent.startswith("auto") and ent != "auto"
                   else ent if ent != "auto" else 1.0) > 0
    except ValueError:
        ok = False
    if not ok:
        raise TrainError(f"--sac-ent-coef {ent!r} must be 'auto', 'auto_<x>' or a number > 0")
    if not 0 < args.tau <= 1:
        raise TrainError(f"--tau = {args.tau!r} must be in (0, 1]")
    for name in ("learning_rate", "clip_range", "integral_tau", "authority"):
        if not getattr(args, name) > 0:
            raise TrainError(f"--{name.replace('_', '-')} = {getattr(args, name)!r} must be > 0")
    for name in ("max_minutes", "termination_penalty", "ent_coef", "w_gap", "w_acc",
                 "w_current"):
        if not getattr(args, name) >= 0:
            raise TrainError(f"--{name.replace('_', '-')} = {getattr(args, name)!r} must be "
                             ">= 0")
    if args.activation not in ("tanh", "relu", "elu"):
        raise TrainError(f"--activation {args.activation!r}; allowed: ['tanh', 'relu', 'elu']")
    try:
        widths = [int(w) for w in args.net_arch.split(",")]
    except ValueError as exc:
        raise TrainError(f"--net-arch {args.net_arch!r} must be comma-separated ints") from exc
    if not widths or min(widths) < 1:
        raise TrainError(f"--net-arch {args.net_arch!r}: widths must be >= 1")
    if args.bc_baseline.lower() != "none" and args.residual.lower() != "none":
        raise TrainError(f"--bc-baseline {args.bc_baseline!r} is for end-to-end policies "
                         f"(--residual none), got --residual {args.residual!r}")
    if isinstance(args.actor_warmup, bool) or args.actor_warmup < 0:
        raise TrainError(f"--actor-warmup = {args.actor_warmup!r} must be an integer >= 0")
    if not args.bc_noise >= 0:
        raise TrainError(f"--bc-noise = {args.bc_noise!r} must be >= 0")
    _pair("train_r_factor", args.train_r_factor)
    _pair("train_payload", args.train_payload)
    return args


def parse_args(argv: list[str] | None = None) -> Args:
    """:class:`Args` from the command line (``--field-name value``; bools as flags)."""
    import argparse

    docs = field_docs(Args)
    p = argparse.ArgumentParser(prog="python -m training.rl train",
                                description="Train an SB3 policy on MaglevEMS-v0.")
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        if f.type in ("bool", bool):
            p.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default,
                           help=docs.get(f.name, ""))
        else:
            typ = {"int": int, "float": float, "str": str}[str(f.type)]
            p.add_argument(flag, type=typ, default=f.default,
                           help=f"{docs.get(f.name, '')} (default {f.default})")
    return check_args(Args(**vars(p.parse_args(argv))))


def _seeds(seed: int) -> tuple[int, int, int]:
    """``(env seed, model seed, behaviour-cloning data seed)`` from one SeedSequence."""
    env_seed, model_seed, bc_seed = np.random.SeedSequence(seed).generate_state(3)
    return int(env_seed) % (2**31), int(model_seed) % (2**31), int(bc_seed) % (2**31)


def _policy_kwargs(args: Args) -> dict[str, Any]:
    widths = [int(w) for w in args.net_arch.split(",")]
    if ALGORITHMS[args.algo].actor_critic:
        return {"net_arch": {"pi": widths, "vf": widths}, "activation": args.activation,
                "log_std_init": args.log_std_init}
    return {"net_arch": widths, "activation": args.activation}


def _pipeline_config(args: Args):
    from training.rl.pipeline import PipelineConfig

    residual = None if args.residual.lower() == "none" else args.residual
    return PipelineConfig(residual=residual,
                          authority=args.authority if residual is not None else 300.0,
                          frame_stack=args.frame_stack, integral_tau=args.integral_tau)


def make_raw_env(args: Args, env_seed: int):
    """The raw training VecEnv (native adapter over the train split, plant randomised)."""
    from training.rl.sampler import RandomisedSampler
    from training.rl.vec_env import make_sb3_vec_env

    sampler = RandomisedSampler("train", r_factor=_pair("train_r_factor", args.train_r_factor),
                                payload=_pair("train_payload", args.train_payload),
                                fault_prob=args.fault_prob)
    kw = {"scenario_sampler": sampler,
          "reward": {"termination_penalty": args.termination_penalty, "w_gap": args.w_gap,
                     "w_acc": args.w_acc, "w_current": args.w_current}}
    return make_sb3_vec_env("MaglevEMS-v0", n_envs=args.n_envs, seed=env_seed, env_kwargs=kw,
                            monitor=False)


def make_train_env(args: Args, env_seed: int):
    """The training VecEnv: native adapter -> VecMonitor -> pipeline -> VecNormalize."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from training.rl.wrappers import PipelineVecEnv

    venv = PipelineVecEnv(VecMonitor(make_raw_env(args, env_seed)), _pipeline_config(args))
    return venv, VecNormalize


def _zero_correction(model, algo: str) -> None:
    """Make the network's deterministic output exactly 0 (a residual starts at the baseline)."""
    import torch

    entry = ALGORITHMS[algo]
    with torch.no_grad():
        last = entry.output_layer(model)
        last.weight.zero_()
        last.bias.zero_()
        entry.sync_target(model)


def _latest_checkpoint(ckpt: Path) -> tuple[Path, Path, int] | None:
    best = None
    for z in ckpt.glob("model_*_steps.zip"):
        steps = int(z.stem.split("_")[1])
        if best is None or steps > best[2]:
            best = (z, ckpt / f"model_vecnormalize_{steps}_steps.pkl", steps)
    return best


def train(args: Args) -> dict[str, Any]:
    """Run (or resume) one training part; returns the run summary (also ``run.json``)."""
    import torch
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.logger import configure

    from training.rl.callbacks import (
        ActorWarmupCallback,
        ResumeCheckpointCallback,
        TimeLimitCallback,
        ValEvalCallback,
    )

    check_args(args)
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env_seed, model_seed, bc_seed = _seeds(args.seed)
    t_start = time.perf_counter()
    config = _pipeline_config(args)
    if not args.resume and any((out / f).exists() for f in ("evaluations.json", "run.json",
                                                             "checkpoints", "best")):
        raise TrainError(f"--out {str(out)!r} holds a run already: pass --resume to continue "
                         "it, or choose another directory")
    if args.resume:
        old = read_json_object(out / "config.json", "run config", TrainError, key="args")
        diff = {k: (old[k], v) for k, v in dataclasses.asdict(args).items()
                if k not in ("resume", "timesteps", "max_minutes", "progress", "threads")
                and old.get(k) != v}
        if diff:
            raise TrainError(f"--resume with other arguments than the run's: {diff}")
    write_json({"args": dataclasses.asdict(args), "env_seed": env_seed, "model_seed": model_seed,
                "bc_seed": bc_seed,
                "pipeline": config.to_dict(), "policy_kwargs": _policy_kwargs(args),
                "versions": {**package_versions(RUN_PACKAGES),
                             "platform": platform_info()["system"],
                             "git_commit": git_commit()}}, out / ("config.json" if not args.resume
                                                         else "config_resume.json"))
    venv, VecNormalize = make_train_env(args, env_seed)
    entry = ALGORITHMS[args.algo]
    algo_cls = entry.model_class()
    ckpt_dir = out / "checkpoints"
    latest = _latest_checkpoint(ckpt_dir) if args.resume else None
    if args.resume and latest is None:
        raise TrainError(f"--resume: no checkpoint in {ckpt_dir}")
    from training.rl.policy import policy_kwargs_from_json

    pk = _policy_kwargs(args)
    if latest is not None:
        vn = VecNormalize.load(str(latest[1]), venv)
        model = algo_cls.load(latest[0], env=vn, device="cpu")
        buf = ckpt_dir / f"model_replay_buffer_{latest[2]}_steps.pkl"
        if entry.off_policy and buf.is_file():
            model.load_replay_buffer(buf)
    else:
        vn = VecNormalize(venv, norm_obs=True, norm_reward=True, clip_obs=10.0,
                          gamma=args.gamma)
        common = {"learning_rate": args.learning_rate, "gamma": args.gamma, "seed": model_seed,
                  "device": "cpu", "policy_kwargs": policy_kwargs_from_json(pk), "verbose": 0}
        if not entry.off_policy:
            model = algo_cls("MlpPolicy", vn, n_steps=args.n_steps, batch_size=args.batch_size,
                        n_epochs=args.n_epochs, gae_lambda=args.gae_lambda,
                        clip_range=args.clip_range, ent_coef=args.ent_coef, **common)
        else:
            extra = {"ent_coef": args.sac_ent_coef} if entry.entropy_coef else {}
            model = algo_cls("MlpPolicy", vn, buffer_size=args.buffer_size,
                             learning_starts=args.learning_starts, batch_size=args.batch_size,
                             gradient_steps=args.gradient_steps, train_freq=1, tau=args.tau,
                             **extra, **common)
        if config.residual is not None:
            _zero_correction(model, args.algo)
    bc_losses = None
    if latest is None and args.bc_baseline.lower() != "none":
        from training.rl.bc import collect, fit

        # the data come from envs seeded apart from the training envs
        feats, acts = collect(lambda: make_raw_env(args, (env_seed + 7919) % (2**31)), config,
                              args.bc_baseline, args.bc_steps, args.bc_noise, bc_seed)
        bc_losses = fit(model, args.algo, vn, feats, acts, args.bc_epochs, bc_seed)
        from training.rl.wrappers import FrozenRunningMeanStd

        vn.obs_rms = FrozenRunningMeanStd.freeze(vn.obs_rms)  # the clone's inputs stay put
        print(f"[bc] {len(feats)} samples of {args.bc_baseline}; MSE {bc_losses[0]:.4g} -> "
              f"{bc_losses[-1]:.4g} in {time.perf_counter() - t_start:.0f} s", flush=True)
    model.set_logger(configure(str(out / "logs"), ["csv", "tensorboard"]))
    stop = {"flag": False}

    def _signal(signum, frame):  # stop cleanly: the checkpoint below is written
        stop["flag"] = True

    old_handlers = {s: signal.signal(s, _signal) for s in (signal.SIGTERM, signal.SIGINT)}
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    evalcb = ValEvalCallback(config, args.algo, pk, out, args.eval_freq, args.eval_episodes, vn,
                             verbose=1)
    ckpt = ResumeCheckpointCallback(model, vn, ckpt_dir, args.checkpoint_freq, entry.off_policy)
    start_steps = model.num_timesteps
    remaining = args.timesteps - start_steps
    try:
        if remaining > 0:
            model.learn(remaining, callback=CallbackList([
                evalcb, ckpt, TimeLimitCallback(t_start, args.max_minutes, stop),
                ActorWarmupCallback(entry, args.actor_warmup)]),
                        reset_num_timesteps=latest is None, progress_bar=args.progress)
    finally:
        for s, h in old_handlers.items():
            signal.signal(s, h)
    ckpt.num_timesteps = model.num_timesteps
    finished = model.num_timesteps >= args.timesteps
    if finished:  # the final figures, after the last update
        if remaining <= 0:  # resumed at the end: learn() never set the callback up
            evalcb.init_callback(model)
        evalcb.final(model.num_timesteps)
    ckpt.save()
    wall = time.perf_counter() - t_start
    run_path = out / "run.json"
    parts = (read_json_object(run_path, "run log", TrainError, key="parts")
             if run_path.is_file() and args.resume else [])
    parts.append({"start_timesteps": int(start_steps), "end_timesteps": int(model.num_timesteps),
                  "wall_s": wall, "stopped": bool(stop["flag"]), "command": sys.argv,
                  "bc_mse": bc_losses})
    summary = {"parts": parts, "wall_s_total": float(sum(p["wall_s"] for p in parts)),
               "timesteps": int(model.num_timesteps), "finished": bool(finished),
               "best": evalcb.best and {"survived": evalcb.best[0],
                                        "zddot_rms": -evalcb.best[1]}}
    write_json(summary, run_path)
    vn.close()
    return summary


def main(argv: list[str] | None = None) -> int:
    """CLI entry: ``train`` (this module), ``ship``, ``goals``, ``figures`` (``sweep``, which
    imports this module, is dispatched by ``training.rl.__main__``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "ship":
        from training.rl.ship import main as ship_main

        return ship_main(argv[1:])
    if argv and argv[0] == "goals":
        from training.rl.goals import main as goals_main

        return goals_main(argv[1:])
    if argv and argv[0] == "figures":
        from training.rl.figures import main as figures_main

        return figures_main(argv[1:])
    if not argv or argv[0] not in ("train",):
        print("usage: python -m training.rl {train,ship,goals,figures,sweep} [--help] ...",
              file=sys.stderr)
        return 2
    try:
        summary = train(parse_args(argv[1:]))
    except TrainError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=2, default=str))
    return 0
