"""``python -m baselines.report``: the command line of :mod:`baselines.report.cli`."""

from baselines.report.cli import main

if __name__ == "__main__":
    main()
