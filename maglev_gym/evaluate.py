"""``python -m maglev_gym.evaluate``: the scoring CLI (:mod:`maglev_gym.evaluation.evaluate`)."""

from maglev_gym.evaluation.evaluate import main

if __name__ == "__main__":
    main()
