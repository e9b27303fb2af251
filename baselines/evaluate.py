"""``python -m baselines.evaluate``: an alias of the benchmark's scoring CLI.

The same CLI as ``python -m maglev_gym.evaluate`` (:mod:`maglev_gym.evaluation.evaluate`);
``--controller`` is accepted as an alias of ``--policy``.
"""

from maglev_gym.evaluation.evaluate import main

if __name__ == "__main__":
    main(prog="python -m baselines.evaluate")
