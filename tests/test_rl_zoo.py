"""rl-zoo3 trains on MaglevEMS-v0 with the shipped hyperparameter files (tiny runs).

Skipped when rl-zoo3 is not installed (``pip install -c constraints.txt -e ".[zoo]"``).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rl_zoo3", reason="rl-zoo3 not installed (the optional [zoo] extra)")

from stable_baselines3 import PPO, SAC  # noqa: E402

from training.rl.pipeline import PipelineConfig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
HYPER = ROOT / "training" / "rl" / "hyperparams"
TINY = {"ppo": ["n_envs:2", "n_steps:64", "batch_size:64", "n_epochs:1"],
        "sac": ["n_envs:2", "learning_starts:64", "buffer_size:2000", "batch_size:64",
                "gradient_steps:1"]}


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_rl_zoo3_trains_with_the_hyperparameter_file(algo, tmp_path):
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", algo, "--env", "MaglevEMS-v0",
           "--gym-packages", "maglev_gym", "--conf-file", str(HYPER / f"{algo}.yml"),
           "-n", "512", "--eval-freq", "-1", "--save-freq", "-1", "--seed", "0",
           "--num-threads", "1", "--device", "cpu", "--vec-env", "dummy",
           "-f", str(tmp_path), "-params", *TINY[algo]]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    zips = list((tmp_path / algo).glob("MaglevEMS-v0_*/MaglevEMS-v0.zip"))
    assert len(zips) == 1, sorted(p.name for p in tmp_path.rglob("*"))
    model = (PPO if algo == "ppo" else SAC).load(zips[0], device="cpu")
    # it trained on the pipeline's features (the residual on paper-ftc, 4 frames), not the
    # raw 3-vector observation
    n = PipelineConfig(residual="paper-ftc", authority=90.0, frame_stack=4).n_features
    assert model.observation_space.shape == (n,) and n > 3
    assert model.num_timesteps >= 512
