"""``python -m training.rl {train,ship,goals,figures,sweep} ...`` (see :mod:`training.rl.train`
and, for ``sweep``, :mod:`training.rl.sweep`)."""

import sys

from maglev_gym.subcommands import dispatch, lazy


def _train(argv: list[str]) -> int:
    from training.rl.train import main

    return main(["train", *argv])


COMMANDS = {
    "train": ("train a PPO or SAC policy (residual on a baseline or end-to-end); resumable",
              _train),
    "ship": ("copy a run's best policy into the package with its model card",
             lazy("training.rl.ship")),
    "goals": ("check a policy against the learned-control goals beside its baseline",
              lazy("training.rl.goals")),
    "figures": ("learning curves and a time trace of a run", lazy("training.rl.figures")),
    "sweep": ("seeds x settings of training runs, serial or on Ray, resumable",
              lazy("training.rl.sweep")),
}

if __name__ == "__main__":
    sys.exit(dispatch("python -m training.rl", "Reinforcement-learning policies on the native "
                      "vector env (stable-baselines3).", COMMANDS))
