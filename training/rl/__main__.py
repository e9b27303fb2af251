"""``python -m training.rl {train,ship,goals,figures,sweep} ...`` (see :mod:`training.rl.train`).

``sweep`` is dispatched here, not by :func:`training.rl.train.main`: :mod:`training.rl.sweep`
imports :mod:`training.rl.train`, and the two must not import each other.
"""

import sys

if sys.argv[1:2] == ["sweep"]:
    from training.rl.sweep import main as sweep_main

    sys.exit(sweep_main(sys.argv[2:]))

from training.rl.train import main  # noqa: E402

sys.exit(main())
