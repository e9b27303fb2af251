"""The val-split eval callback: benchmark metrics during training, and the best model kept.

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
from training.rl.pipeline import PipelineConfig
from training.rl.policy import SB3Policy, save_policy_dir

__all__ = ["ValEvalCallback", "score_key", "VAL_KEYS"]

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
