"""``python -m training.rl {train,ship,goals,figures,sweep} ...`` (see :mod:`training.rl.train`
and, for ``sweep``, :mod:`training.rl.sweep`)."""

import sys

if len(sys.argv) > 1 and sys.argv[1] == "sweep":
    from training.rl.sweep import main as sweep_main

    sys.exit(sweep_main(sys.argv[2:]))

from training.rl.train import main  # noqa: E402

sys.exit(main())
