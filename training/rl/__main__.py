"""``python -m training.rl train ...`` (see :mod:`training.rl.train`)."""

import sys

from training.rl.train import main

sys.exit(main())
