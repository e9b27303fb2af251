"""``python -m maglev_gym.leaderboard``: policies side by side.

See :mod:`maglev_gym.evaluation.leaderboard`.
"""

from maglev_gym.evaluation.leaderboard import main

if __name__ == "__main__":
    main()
