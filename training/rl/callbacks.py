"""Training callbacks: the val-split evaluation (and the best model kept), checkpoints to
resume from, the wall-clock limit, and PPO's actor warm-up.

Every ``eval_freq`` env steps the current network runs behind its pipeline
(:class:`~training.rl.policy.SB3Policy`, the training ``VecNormalize`` statistics of that
moment) through the benchmark's own loop on the first ``episodes`` scenarios of the val
split (:func:`maglev_gym.evaluation.evaluate_split`, one vector run). It logs
``val/survived``, ``val/zddot_rms``, ``val/gap_peak``, ``val/gap_rms``, ``val/u_peak`` to
SB3's logger (CSV, TensorBoard) and appends them to ``evaluations.json``. The best
model, ranked by survival first and ride quality (``zddot_rms``) second, never by
reward, is written as a policy directory (:func:`~training.rl.policy.save_policy_dir`).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from maglev_gym.evaluation import evaluate_split
from maglev_gym.io import read_json_object, write_json
from training.rl.algorithms import Algorithm
from training.rl.pipeline import PipelineConfig
from training.rl.policy import SB3Policy, save_policy_dir

__all__ = ["ValEvalCallback", "ResumeCheckpointCallback", "TimeLimitCallback",
           "ActorWarmupCallback", "score_key", "VAL_KEYS"]

VAL_KEYS = ("survived", "zddot_rms", "gap_peak", "gap_rms", "u_peak")
"""Benchmark metrics logged at each evaluation."""


def score_key(metrics: dict[str, Any]) -> tuple[float, float]:
    """Ranking key (larger is better): survival, then lower ride acceleration (NaN last)."""
    z = metrics.get("zddot_rms")
    z = math.inf if z is None or not math.isfinite(z) else float(z)
    return float(metrics.get("survived") or 0.0), -z


class ValEvalCallback(BaseCallback):
    """Benchmark metrics on the val split every ``eval_freq`` steps; keeps the best model.

    Args:
        config: The policy's pipeline.
        algo: Algorithm name (for the policy directory).
        policy_kwargs: JSON form of the ``policy_kwargs``.
        out: Run directory (``best/`` and ``evaluations.json`` go there).
        eval_freq: Env steps between evaluations (counted over all envs).
        episodes: Val-split episodes per evaluation.
        vecnormalize: The training ``VecNormalize`` (or ``None``).
    """

    def __init__(self, config: PipelineConfig, algo: str, policy_kwargs: dict[str, Any],
                 out: str | Path, eval_freq: int, episodes: int, vecnormalize: Any = None,
                 verbose: int = 0) -> None:
        super().__init__(verbose)
        self.config = config
        self.algo = algo
        self.policy_kwargs = policy_kwargs
        self.out = Path(out)
        self.eval_freq = int(eval_freq)
        self.episodes = int(episodes)
        self.vecnormalize = vecnormalize
        self.history: list[dict[str, Any]] = []
        self.best: tuple[float, float] | None = None
        self._next = 0
        hist = self.out / "evaluations.json"
        if hist.is_file():  # a resumed run keeps its history and its best
            self.history = list(read_json_object(hist, "evaluations", ValueError,
                                                 key="evaluations"))
            if self.history:
                self.best = max(score_key(h["metrics"]) for h in self.history)

    def _on_training_start(self) -> None:
        done = self.num_timesteps
        self._next = (done // self.eval_freq + 1) * self.eval_freq if self.history else done

    def evaluate(self) -> dict[str, Any]:
        """Run the val split with the current network; returns the mean metrics."""
        vn = self.vecnormalize
        net = self.model.policy
        net.set_training_mode(False)
        if vn is not None and vn.norm_obs:
            pol = SB3Policy(net, self.config, vn.obs_rms.mean.copy(), vn.obs_rms.var.copy(),
                            vn.clip_obs, vn.epsilon, name="training")
        else:
            pol = SB3Policy(net, self.config, name="training")
        res, _ = evaluate_split(pol, "val", self.episodes, vector=True, stream=True)
        return {k: res["metrics"][k] for k in VAL_KEYS}

    def _on_step(self) -> bool:
        if self.num_timesteps < self._next:
            return True
        self._next = self.num_timesteps + self.eval_freq
        self.evaluate_and_keep()
        return True

    def final(self, num_timesteps: int) -> None:
        """Evaluate once more after training ended at ``num_timesteps`` (the last update)."""
        self.num_timesteps = int(num_timesteps)
        self.evaluate_and_keep()

    def evaluate_and_keep(self) -> None:
        """Evaluate now, log, record, and write ``best/`` if this is the best so far."""
        t0 = time.perf_counter()
        m = self.evaluate()
        for k, v in m.items():
            self.logger.record(f"val/{k}", v)
        entry = {"timesteps": int(self.num_timesteps), "metrics": m,
                 "eval_s": time.perf_counter() - t0}
        key = score_key(m)
        entry["best"] = self.best is None or key > self.best
        if entry["best"]:
            self.best = key
            save_policy_dir(self.out / "best", self.model, self.config, self.algo,
                            self.policy_kwargs, self.vecnormalize,
                            extra={"timesteps": int(self.num_timesteps), "val": m,
                                   "val_episodes": self.episodes})
        self.history.append(entry)
        write_json({"evaluations": self.history}, self.out / "evaluations.json")
        if self.verbose:
            print(f"[val] {self.num_timesteps} steps: " + ", ".join(
                f"{k} {v:.4g}" for k, v in m.items()) + (" (best)" if entry["best"] else ""))


class ResumeCheckpointCallback(BaseCallback):
    """Every ``freq`` env steps, the model, its ``VecNormalize`` and (off-policy) its replay
    buffer into ``ckpt_dir`` as ``model_<steps>_steps.zip``, ``model_vecnormalize_<steps>
    _steps.pkl`` and ``model_replay_buffer_<steps>_steps.pkl``: what ``--resume`` reads.

    Args:
        model: The SB3 model (also saved by :meth:`save` outside ``learn``).
        vecnormalize: Its training ``VecNormalize``.
        ckpt_dir: The checkpoint folder.
        freq: Env steps between checkpoints (counted over all envs).
        off_policy: Also save the replay buffer.
    """

    def __init__(self, model: Any, vecnormalize: Any, ckpt_dir: Path, freq: int,
                 off_policy: bool) -> None:
        super().__init__()
        self._model, self._vn, self.ckpt_dir = model, vecnormalize, Path(ckpt_dir)
        self.freq, self.off_policy = freq, off_policy
        self._next = (model.num_timesteps // freq + 1) * freq

    def save(self) -> None:
        """Write the checkpoint of ``num_timesteps``."""
        n = self.num_timesteps
        self._model.save(self.ckpt_dir / f"model_{n}_steps.zip")
        self._vn.save(str(self.ckpt_dir / f"model_vecnormalize_{n}_steps.pkl"))
        if self.off_policy:
            self._model.save_replay_buffer(self.ckpt_dir / f"model_replay_buffer_{n}_steps.pkl")

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.freq
            self.save()
        return True


class TimeLimitCallback(BaseCallback):
    """Stops learning once ``max_minutes`` (0: no limit) have passed since ``t_start``
    (:func:`time.perf_counter`), or when ``stop["flag"]`` is set (by a signal handler);
    sets the flag itself when the time is up."""

    def __init__(self, t_start: float, max_minutes: float, stop: dict[str, bool]) -> None:
        super().__init__()
        self.t_start, self.max_minutes, self.stop = t_start, max_minutes, stop

    def _on_step(self) -> bool:
        if self.max_minutes and time.perf_counter() - self.t_start > 60 * self.max_minutes:
            self.stop["flag"] = True
        return not self.stop["flag"]


class ActorWarmupCallback(BaseCallback):
    """Freezes the actor (:attr:`Algorithm.actor_params`: PPO's pi layers, action net and
    log std) until ``warmup_steps`` env steps; no effect for an algorithm without them."""

    def __init__(self, algorithm: Algorithm, warmup_steps: int) -> None:
        super().__init__()
        self.algorithm, self.warmup_steps = algorithm, warmup_steps
        self.frozen = False

    def _params(self) -> list:
        return self.algorithm.actor_params(self.model)

    def _on_training_start(self) -> None:
        self.frozen = self.algorithm.actor_params is not None \
            and self.model.num_timesteps < self.warmup_steps
        for p in self._params() if self.frozen else ():
            p.requires_grad_(False)

    def _on_step(self) -> bool:
        if self.frozen and self.num_timesteps >= self.warmup_steps:
            for p in self._params():
                p.requires_grad_(True)
            self.frozen = False
        return True
