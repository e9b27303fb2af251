"""SB3 throughput through the native adapter against its anchor, measured in one run.

* **collection**: ``model.predict(obs)`` + ``venv.step(action)`` of an untrained PPO
  ``MlpPolicy`` (64x64), env-steps/s;
* **PPO end-to-end**: ``PPO.learn`` fps (rollouts and updates; ``n_steps = 16384 //
  n_envs``, ``batch_size = 4096``, ``n_epochs = 4``, the same for every env);

each for ``training.make_sb3_vec_env`` (one native vector env, same-step autoreset) and
for SB3's ``make_vec_env`` (``DummyVecEnv`` of single ``gym.make`` envs, the anchor) at
equal ``n_envs``, plus ``CartPole-v1`` through ``make_vec_env`` at 64 envs. Ratios are
adapter / anchor. Run::

    python benchmarks/sb3_throughput.py [--envs 64 256 1024] [--seconds 3] [--json PATH]

torch runs on ``--threads`` threads (default 1); the env kernels are single-threaded.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

from training import make_sb3_vec_env


def _model(venv, n: int) -> PPO:
    return PPO("MlpPolicy", venv, n_steps=max(1, 16384 // n), batch_size=4096, n_epochs=4,
               seed=0, device="cpu", verbose=0)


def collection_rate(venv, n: int, seconds: float) -> float:
    """Env-steps/s of predict + step."""
    model = _model(venv, n)
    obs = venv.reset()
    for _ in range(20):  # warm up
        a, _ = model.predict(obs, deterministic=False)
        obs, *_ = venv.step(a)
    calls, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(10):
            a, _ = model.predict(obs, deterministic=False)
            obs, *_ = venv.step(a)
        calls += 10
    return calls * n / (time.perf_counter() - t0)


def ppo_rate(venv, n: int, seconds: float) -> float:
    """PPO.learn fps over whole rollouts (at least two) lasting about ``seconds``."""
    model = _model(venv, n)
    per = model.n_steps * n
    model.learn(per)  # warm up
    t0 = time.perf_counter()
    model.learn(per, reset_num_timesteps=False)
    one = time.perf_counter() - t0
    k = max(2, int(seconds / max(one, 1e-6)))
    t0 = time.perf_counter()
    model.learn(k * per, reset_num_timesteps=False)
    return k * per / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--envs", type=int, nargs="+", default=[64, 256, 1024])
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    rows = []
    for n in a.envs:
        row = {"n_envs": n}
        for name, make in (("adapter", lambda n=n: make_sb3_vec_env("MaglevEMS-v0", n_envs=n,
                                                                     seed=0)),
                           ("dummy", lambda n=n: make_vec_env("MaglevEMS-v0", n_envs=n,
                                                               seed=0))):
            row[f"{name}_collect"] = collection_rate(make(), n, a.seconds)
            row[f"{name}_ppo"] = ppo_rate(make(), n, a.seconds)
        row["collect_ratio"] = row["adapter_collect"] / row["dummy_collect"]
        row["ppo_ratio"] = row["adapter_ppo"] / row["dummy_ppo"]
        rows.append(row)
        print(f"n_envs {n:5d}: collect {row['adapter_collect']:9.0f} vs {row['dummy_collect']:8.0f}"
              f" steps/s (x{row['collect_ratio']:.1f}); PPO {row['adapter_ppo']:8.0f} vs "
              f"{row['dummy_ppo']:7.0f} fps (x{row['ppo_ratio']:.1f})", flush=True)
    cp = make_vec_env("CartPole-v1", n_envs=64, seed=0)
    cart = {"collect": collection_rate(cp, 64, a.seconds),
            "ppo": ppo_rate(make_vec_env("CartPole-v1", n_envs=64, seed=0), 64, a.seconds)}
    print(f"CartPole-v1 make_vec_env 64 envs: collect {cart['collect']:.0f} steps/s, "
          f"PPO {cart['ppo']:.0f} fps")
    out = {"rows": rows, "cartpole_64": cart, "seconds": a.seconds, "threads": a.threads,
           "machine": platform.platform(), "processor": platform.processor(),
           "numpy": np.__version__, "torch": torch.__version__}
    if a.json:
        from maglev_gym.io import write_json

        write_json(out, a.json)
    return out


if __name__ == "__main__":
    main()
